"""Deterministic stand-ins for the console's session process, calibration and report.

:class:`FakeSession` has the methods of :class:`exoapp.tui.link.ConsoleSession` the app
uses; tests feed it rows made by :func:`rows` (smooth, seeded-free functions of time), so
snapshots of the session screen are the same on every run.
"""

from __future__ import annotations

import math

import numpy as np

from exoapp.session.codes import State
from exoapp.session.process import TCOL, TELEMETRY_FIELDS

RATE = 500.0


def rows(state: State, t0: float, duration: float, *, set_index: int = 0, n_sets: int = 2,
         rep: int = 0, reps: int = 2, fault_code: int = 0, rest_s: float = math.nan,
         rate: float = RATE) -> np.ndarray:
    """Telemetry rows of a scripted state (fields :data:`TELEMETRY_FIELDS`)."""
    n = int(round(duration * rate))
    t = t0 + np.arange(n) / rate
    a = np.zeros((n, len(TELEMETRY_FIELDS)))
    c = TCOL
    ph = 2 * math.pi * (t - t0) / 6.0
    a[:, c["t_s"]] = t
    a[:, c["state"]] = int(state)
    a[:, c["set_index"]] = set_index
    a[:, c["n_sets"]] = n_sets
    a[:, c["rep"]] = rep
    a[:, c["reps"]] = reps
    knee = -1.1781 - 0.3927 * np.cos(ph)
    a[:, c["knee_angle_rad"]] = knee
    if state is State.TRACK:
        fdes = -450.0 - 500.0 * (knee + 1.5708)
        a[:, c["desired_force_N"]] = fdes
        a[:, c["force_N"]] = fdes + 12.0 * np.sin(7 * ph)
        a[:, c["desired_muscle_force_N"]] = 200.0
        a[:, c["predicted_muscle_force_N"]] = 200.0 + 6.0 * np.sin(7 * ph)
        a[:, c["true_muscle_force_N"]] = 205.0 + 9.0 * np.sin(5 * ph)
        a[:, c["emg_env"]] = 0.18 + 0.04 * np.sin(3 * ph)
    else:
        a[:, c["knee_angle_rad"]] = -1.5708 + 0.002 * np.sin(9 * ph)
        a[:, c["desired_force_N"]] = -420.0 * np.clip((t - t0) / 1.5, 0, 1)
        a[:, c["force_N"]] = a[:, c["desired_force_N"]] + 3.0 * np.sin(11 * ph)
        a[:, c["predicted_muscle_force_N"]] = np.nan
        a[:, c["true_muscle_force_N"]] = 20.0 * np.clip((t - t0) / 1.5, 0, 1)
        a[:, c["emg_env"]] = 0.01 + 0.025 * np.clip((t - t0) / 3.0, 0, 1)
    a[:, c["emg_threshold"]] = 0.05
    a[:, c["lateness_s"]] = 2e-6 + 1e-6 * np.sin(13 * ph)
    a[:, c["fault_code"]] = fault_code
    a[:, c["rest_remaining_s"]] = rest_s
    a[:, c["tick_s"]] = 60e-6
    return a


class FakeSession:
    """A session process that does what the test says (see the module doc)."""

    def __init__(self, spec=None) -> None:
        self.spec = spec
        self.started = False
        self.sent: list[str] = []
        self.estops = 0
        self.stopped = False
        self._rows: list[np.ndarray] = []
        self._events: list[dict] = []
        self._alive = False
        self._result: dict | None = None

    # the ConsoleSession interface
    def start(self):
        self.started = self._alive = True
        return self

    @property
    def alive(self) -> bool:
        return self._alive

    def telemetry(self):
        if not self._rows:
            return np.empty((0, len(TELEMETRY_FIELDS))), 0
        out = np.concatenate(self._rows)
        self._rows.clear()
        return out, 0

    def events(self, limit: int = 64) -> list[dict]:
        out, self._events = self._events, []
        return out

    def send(self, trigger: str) -> None:
        self.sent.append(trigger)

    def estop(self) -> None:
        self.estops += 1

    def reset(self, faults_seen: int | None = None) -> None:
        self.sent.append("reset")
        self.reset_faults_seen = faults_seen

    def result(self, timeout: float = 0.0):
        return None if self._alive else self._result

    def stop(self, timeout: float = 10.0, reason: str | None = None):
        self.stopped = True
        self.stop_reasons = getattr(self, "stop_reasons", []) + [reason]
        if self._alive:
            self.finish({"outcome": "aborted", "directory": None, "faults": []})
        return self._result

    def close(self) -> None:
        self.stop()

    # test helpers
    def feed(self, block: np.ndarray) -> None:
        self._rows.append(block)

    def transition(self, trigger: str, source: str, dest: str, reason: str = "",
                   t_s: float = 0.0, cause: str | None = None,
                   faults: int | None = None) -> None:
        ev = {"kind": "transition", "trigger": trigger, "source": source, "dest": dest,
              "reason": reason, "t_s": t_s}
        if cause:
            ev["cause"] = cause
        if faults is not None:
            ev["faults"] = faults
        self._events.append(ev)

    def fault(self, reason: str, t_s: float, cause: str, faults: int) -> None:
        """A fault latched while the session was already in FAULT."""
        self._events.append({"kind": "fault", "reason": reason, "t_s": t_s, "cause": cause,
                             "faults": faults})

    def finish(self, result: dict) -> None:
        self._result, self._alive = result, False


STICTION = {"stiction_N": 62.0, "push_breakaway_N": 62.1, "pull_breakaway_N": -61.9,
            "external_load_N": 0.1, "spread_N": 1.5, "teeth": 6}
VALVE = {"tau_s": 0.1, "r2": 0.941, "voltages_V": (7.0, 8.5, 10.0),
         "taus_s": (0.25, 0.14, 0.1), "r2s": (0.95, 0.945, 0.941)}
VISCOUS = {"viscous_N_s_m": 199.2, "intercept_N": 0.07, "r2": 0.9996, "points": 14,
           "speeds_m_s": (0.02, 0.04, 0.08, 0.12)}


class FakeCalibration:
    """A calibration job that finishes at once with fixed numbers."""

    RESULTS = {"stiction": STICTION, "valve": VALVE, "viscous": VISCOUS}

    def __init__(self, kind, device=None, backend="sim", options=None, seed=0) -> None:
        self.kind = kind
        self.cancelled = False

    def start(self):
        return self

    def result(self, timeout: float = 0.0):
        if self.cancelled:
            return {"kind": self.kind, "error": "stopped by the operator (valves vented)"}
        return {"kind": self.kind, "result": dict(self.RESULTS[self.kind])}

    def cancel(self) -> None:
        self.cancelled = True


def fake_summary() -> dict:
    """A report summary shaped like exoapp.session.report.write_report's."""
    sets = [{"index": 1, "profile": "table4_set1", "mode": "direct", "n_reps": 2,
             "force_desired_mean_N": 200.0, "force_achieved_mean_N": 203.4,
             "force_achieved_sd_N": 8.1, "rms_error_N": 9.2, "rms_error_pct": 4.6,
             "emg_mean": 0.181, "emg_sd": 0.021},
            {"index": 2, "profile": "example_eccentric", "mode": "indirect", "n_reps": 2,
             "force_desired_mean_N": 310.0, "force_achieved_mean_N": 296.0,
             "force_achieved_sd_N": 15.3, "rms_error_N": 19.9, "rms_error_pct": 6.4,
             "emg_mean": 0.244, "emg_sd": 0.038}]
    di = [{"profile": "table4_set1", "direct_sets": [1], "indirect_sets": [2],
           "force_sd_direct_N": 8.1, "force_sd_indirect_N": 15.3,
           "force_spread_ratio": 0.529, "emg_spread_ratio": 0.553}]
    s = {"name": "S01", "sets": sets, "direct_indirect": di}
    return {"sessions": [s], "combined": s,
            "figures": ["force_by_set.png", "emg_by_angle.png", "emg_by_set.png",
                        "direct_indirect.png"]}


class SlowCalibration:
    """A calibration job that runs until cancelled (then: stopped by the operator)."""

    def __init__(self, kind: str = "valve", *a):
        self.kind, self.cancelled = kind, False

    def start(self):
        return self

    def result(self, timeout=0.0):
        return {"kind": self.kind, "error": "stopped by the operator (valves vented)"} \
            if self.cancelled else None

    def cancel(self):
        self.cancelled = True
