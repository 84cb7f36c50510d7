"""What the session screen shows, computed from telemetry rows (no textual).

:class:`TelemetryView` keeps the last ``window_s`` seconds of rows (fields
:data:`exoapp.session.process.TELEMETRY_FIELDS`), the transition events, and derives the
numbers the screen prints: state and why, counters, rest countdown, loop health, safety.
The screen only formats what this gives it, so all of it is testable without a terminal.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from exoapp.control.safety import CAUSES
from exoapp.session.codes import State
from exoapp.session.process import TCOL, TELEMETRY_FIELDS

__all__ = ["TelemetryView", "Health", "cause_name", "ended_in_fault", "state_label"]

_REASONS = {
    State.DITHER: "dithering the valves (breaks stiction)",
    State.PAUSED: "paused, valves vented. p: resume",
    State.FAULT: "valves vented. r: reset once the cause is fixed",
    State.IDLE: "fault reset. s: restart the set, a: end the session",
    State.CALIBRATE_STICTION: "stiction test (subject relaxed)",
    State.DONE: "all sets done",
    State.ABORTED: "aborted by the operator (data kept)",
}

_NF = len(TELEMETRY_FIELDS)


def cause_name(code: float) -> str | None:
    """Supervisor fault cause of a telemetry ``fault_code`` (None: no fault)."""
    c = int(code) if math.isfinite(code) else 0
    if c <= 0:
        return None
    return CAUSES[c - 1] if c <= len(CAUSES) else "other"


def ended_in_fault(result: dict | None) -> bool:
    """Whether a session's result is an end in a fault: outcome ``fault``, or
    ``calibration_failed`` with the supervisor's fault on record (the in-session stiction
    test stopped). A fault reset before a completed or aborted end is history."""
    out = (result or {}).get("outcome")
    return out == "fault" or (out == "calibration_failed" and bool(result.get("faults")))


def state_label(state: State | None) -> str:
    return "STARTING" if state is None else state.name.replace("_", " ")


@dataclass(frozen=True)
class Health:
    rate_Hz: float            # measured over the last second of loop time
    nominal_Hz: float
    lateness_p99_ms: float
    lateness_max_ms: float
    tick_p99_ms: float        # compute time of a tick (end - start)
    late_ticks: int           # ticks started more than one period late (deadline missed)
    ui_missed: int            # rows the console did not see (the ring overtook it)


class TelemetryView:
    """Rolling window of telemetry plus the derived read-outs (module doc)."""

    def __init__(self, nominal_Hz: float = 1000.0, window_s: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.nominal_Hz = float(nominal_Hz)
        self.window_s = float(window_s)
        self._clock = clock
        self._paced: list[tuple[float, float]] = []    # (wall clock, newest row's t) pushed
        self._cap = max(1024, int(2 * window_s * nominal_Hz) + 1)
        self._buf = np.full((self._cap, _NF), np.nan)
        self._n = 0
        self.rows_total = 0
        self.ui_missed = 0
        self.late_ticks = 0
        self.events: list[dict] = []
        self.fault_reason: str | None = None     # the newest fault's reason (events)
        self.fault_cause: str | None = None
        self.ended_in_fault = False               # the session ended with a fault on record
        self.faults_seen = 0                      # faults the session's events told of
        self.hold = True                          # the EMG gate waits for the operator

    # ------------------------------------------------------------------ input
    def push(self, rows: np.ndarray, skipped: int = 0) -> None:
        if skipped:
            self.ui_missed += int(skipped)
        n = len(rows)
        if not n:
            return
        rows = np.asarray(rows, float).reshape(n, _NF)
        self.rows_total += n
        period = 1.0 / self.nominal_Hz
        self.late_ticks += int(np.count_nonzero(rows[:, TCOL["lateness_s"]] > period))
        if n >= self._cap:
            self._buf[:] = rows[-self._cap:]
            self._n = self._cap
        else:
            if self._n + n > self._cap:           # drop the oldest, keep a window
                keep = self._cap - n
                self._buf[:keep] = self._buf[self._n - keep:self._n]
                self._n = keep
            self._buf[self._n:self._n + n] = rows
            self._n += n
        t_last = self._buf[self._n - 1, 0]
        now = self._clock()
        self._paced.append((now, float(t_last)))
        while len(self._paced) > 2 and self._paced[1][0] < now - 2.0:
            del self._paced[0]
        first = int(np.searchsorted(self._buf[:self._n, 0], t_last - 1.5 * self.window_s))
        if first > 0 and self._n - first < self._cap // 2:
            self._buf[:self._n - first] = self._buf[first:self._n]
            self._n -= first

    def ended(self, result: dict) -> None:
        """The session's end: a fault on its record (e.g. the supervisor stopped the
        in-session stiction test, before any telemetry) shows as the safety state."""
        faults = result.get("faults") or ()
        # a fault reset before a completed (or aborted) end is history, not the state
        if not ended_in_fault(result):
            return
        if faults and isinstance(faults[-1], dict):
            self.fault_cause = faults[-1].get("cause") or self.fault_cause
            self.fault_reason = faults[-1].get("reason") or self.fault_reason
            self.ended_in_fault = True

    def event(self, ev: dict) -> None:
        self.events.append(ev)
        del self.events[:-200]
        if isinstance(ev.get("faults"), int):
            self.faults_seen = max(self.faults_seen, ev["faults"])
        if ev.get("kind") == "fault":               # latched while already in FAULT
            self.fault_reason = ev.get("reason") or self.fault_reason
            self.fault_cause = ev.get("cause") or self.fault_cause
        elif ev.get("kind") == "refused" and ev.get("fault_reason"):   # the newest fault
            self.fault_reason = ev["fault_reason"]
            self.fault_cause = ev.get("cause") or self.fault_cause
        elif ev.get("kind") == "transition":
            if ev.get("dest") == "fault":
                self.fault_reason = ev.get("reason") or None
                self.fault_cause = ev.get("cause") or None
            elif ev.get("source") == "fault":
                self.fault_reason = self.fault_cause = None
            if ev.get("trigger") == "emg_ok":
                self.hold = False

    # ------------------------------------------------------------------ read-outs
    @property
    def empty(self) -> bool:
        return self._n == 0

    @property
    def rows(self) -> np.ndarray:
        return self._buf[:self._n]

    @property
    def latest(self) -> np.ndarray | None:
        return None if self._n == 0 else self._buf[self._n - 1]

    def value(self, name: str) -> float:
        r = self.latest
        return math.nan if r is None else float(r[TCOL[name]])

    @property
    def state(self) -> State | None:
        r = self.latest
        return None if r is None else State(int(r[TCOL["state"]]))

    def window(self, *names: str) -> tuple[np.ndarray, list[np.ndarray]]:
        """(time relative to the newest row, [columns]) over the last ``window_s``."""
        rows = self.rows
        if not len(rows):
            return np.empty(0), [np.empty(0) for _ in names]
        t = rows[:, 0]
        first = int(np.searchsorted(t, t[-1] - self.window_s))
        t = t[first:] - t[-1]
        return t, [rows[first:, TCOL[n]] for n in names]

    def knee_motion_rad(self, over_s: float = 1.0) -> float:
        """How far the knee moved (max - min, rad) over the last ``over_s`` of telemetry;
        NaN without knee data."""
        rows = self.rows
        if not len(rows):
            return math.nan
        t = rows[:, 0]
        k = rows[int(np.searchsorted(t, t[-1] - over_s)):, TCOL["knee_angle_rad"]]
        k = k[np.isfinite(k)]
        return float(k.max() - k.min()) if k.size else math.nan

    def counters(self) -> dict:
        """Set (1-based), repetition (1-based), their totals and the rest left (s)."""
        r = self.latest
        if r is None:
            return {"set": 0, "sets": 0, "rep": 0, "reps": 0, "rest_s": math.nan}
        st = self.state
        rest = float(r[TCOL["rest_remaining_s"]]) if st is State.REST else math.nan
        return {"set": int(r[TCOL["set_index"]]) + 1, "sets": int(r[TCOL["n_sets"]]),
                "rep": int(r[TCOL["rep"]]) + 1, "reps": int(r[TCOL["reps"]]),
                "rest_s": rest}

    def health(self) -> Health:
        rows = self.rows
        if len(rows) < 2:
            return Health(math.nan, self.nominal_Hz, math.nan, math.nan, math.nan,
                          self.late_ticks, self.ui_missed)
        t = rows[:, 0]
        first = int(np.searchsorted(t, t[-1] - 1.0))
        seg = rows[first:]
        span = seg[-1, 0] - seg[0, 0]
        rate = (len(seg) - 1) / span if span > 0 else math.nan
        late = seg[:, TCOL["lateness_s"]] * 1e3
        tick = seg[:, TCOL["tick_s"]] * 1e3
        return Health(rate, self.nominal_Hz, float(np.percentile(late, 99)),
                      float(np.max(late)), float(np.percentile(tick, 99)),
                      self.late_ticks, self.ui_missed)

    def speed(self) -> float:
        """Session time per wall-clock second over the last ~2 s of pushes (1 in real
        time; lockstep runs as fast as it can); NaN before 0.5 s of them."""
        if len(self._paced) < 2:
            return math.nan
        (w0, t0), (w1, t1) = self._paced[0], self._paced[-1]
        return (t1 - t0) / (w1 - w0) if w1 - w0 >= 0.5 else math.nan

    def emg(self) -> tuple[float, float]:
        """(envelope, threshold) of the target muscle, fractions of MVC."""
        return self.value("emg_env"), self.value("emg_threshold")

    def safety(self) -> tuple[bool, str]:
        """(ok, text): the latched fault and its cause, or that all limits hold."""
        st = self.state
        cause = cause_name(self.value("fault_code"))
        if st is State.FAULT or cause is not None or self.ended_in_fault:
            name = self.fault_cause or cause or "fault"
            why = self.fault_reason or ""
            if why.startswith(f"{name}: "):
                why = why[len(name) + 2:]
            return False, f"FAULT ({name})" + (f"\n{why}" if why else "")
        return True, "OK: all limits hold"

    def reason(self, operator_hold: bool | None = None) -> str:
        """Why the session is in its state, in words, with the key to press next."""
        st = self.state
        hold = self.hold if operator_hold is None else operator_hold
        if st is None:
            return "starting: stiction test, then dither"
        c = self.counters()
        if st is State.WAIT_EMG:
            env, thr = self.emg()
            if hold:
                return "holding the start. s: let the subject start"
            if math.isfinite(env) and math.isfinite(thr) and env >= thr:
                return f"waiting for EMG: {env:.3f} >= {thr:.3f} x MVC, holding"
            return f"waiting for EMG: {env:.3f} < {thr:.3f} x MVC (subject: push)"
        if st is State.TRACK:
            return f"tracking set {c['set']}, repetition {c['rep']} of {c['reps']}"
        if st is State.REST:
            rest = c["rest_s"]
            left = f"{rest:.1f} s left" if math.isfinite(rest) else "resting"
            if not self.more_sets():    # no rest after the last set: the load fades out
                return f"unloading after the last set: {left}, then done"
            return f"rest after set {c['set']}: {left} (n: skip)"
        return _REASONS.get(st, "")

    def more_sets(self) -> bool:
        """A set is left after the current one (a REST then is a rest between sets, not
        the unloading after the last)."""
        c = self.counters()
        return c["set"] < c["sets"]

    def last_reason(self) -> str:
        """The last transition's trigger and the reason it gave."""
        for ev in reversed(self.events):
            if ev.get("kind") == "transition":
                why = ev.get("reason") or ""
                return f"{ev.get('trigger')}: {ev.get('source')} -> {ev.get('dest')}" + \
                    (f" ({why})" if why else "")
        return ""
