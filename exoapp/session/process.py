"""A session in a process of its own, for front ends (the operator console).

The control loop must keep its timing whatever the UI does, so the session runs in a
``spawn``ed child process (:class:`SessionProcess`); the UI only ever

* reads telemetry: one row per tick pushed by the loop into a shared-memory ring
  (:class:`exoapp.control.telemetry.SharedRing`, lock-free, never blocks the writer; a UI
  that stalls just skips rows), fields :data:`TELEMETRY_FIELDS`;
* sends operator triggers (``start``/``pause``/``resume``/``skip_rest``/``abort``/``reset``)
  through a queue the loop polls without blocking every few ticks;
* raises the **emergency stop**: a shared flag checked at the start of every tick; the same
  tick latches an ``external`` fault in the safety supervisor and writes the safe command
  (both chambers vented).

Closing the UI (or the terminal) calls :meth:`SessionProcess.stop`: abort, wait, and only
then terminate; the child's loop vents on every path out and its recorder keeps the data.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from exoapp.control.safety import cause_code
from exoapp.session.codes import State
from exoapp.session.flags import SharedFlag, SharedText

__all__ = ["TELEMETRY_FIELDS", "TCOL", "SessionProcess", "SessionSpec", "UiHook",
           "ESTOP_REASON", "run_child", "split_trigger", "trigger_message",
           "calibration_abort"]

#: the fault message of the operator's emergency stop
ESTOP_REASON = "operator emergency stop"

TELEMETRY_FIELDS = (
    "t_s", "state", "set_index", "n_sets", "rep", "reps", "desired_force_N", "force_N",
    "desired_muscle_force_N", "predicted_muscle_force_N", "true_muscle_force_N",
    "knee_angle_rad", "emg_env", "emg_threshold", "lateness_s", "fault_code",
    "rest_remaining_s", "tick_s",
)
TCOL = {n: i for i, n in enumerate(TELEMETRY_FIELDS)}


@dataclass(frozen=True)
class SessionSpec:
    """What the child runs (picklable)."""

    protocol: str
    seed: int = 0
    out_dir: str | None = None
    realtime: bool = True
    backend: str | None = None
    subject_name: str = "S01"
    auto_start: bool = False       # start tracking without waiting for the operator
    rt_priority: int | None = 50   # SCHED_FIFO priority of the loop process (None: off)


def trigger_message(trigger: str, reason: str | None = None,
                    faults_seen: int | None = None) -> str:
    """The inbox message for ``trigger``: ``"trigger[@N][:reason]"``. ``faults_seen``
    (a reset): how many faults the sender had been told of (events' ``faults``), so a
    reset is never taken for a fault latched after the operator pressed it."""
    msg = trigger if faults_seen is None else f"{trigger}@{int(faults_seen)}"
    return msg if reason is None else f"{msg}:{reason}"


def split_trigger(message: str) -> tuple[str, str, int | None]:
    """An inbox message (:func:`trigger_message`) -> (trigger, reason, faults seen or
    None); the reason defaults to "operator" (the front end's stop on a signal names the
    signal)."""
    head, _, reason = str(message).partition(":")
    trig, at, seen = head.partition("@")
    n = int(seen) if at and seen.isascii() and seen.isdigit() else None
    return trig, reason or "operator", n


class UiHook:
    """Wraps the session's tick hook: e-stop flag, operator queue, telemetry. The
    operator console (:mod:`exoapp.tui.link`) extends it (a fault waits for the operator's
    reset instead of ending the session; events out)."""

    def __init__(self, inner, engine, supervisor, ring, inbox, estop, auto_start):
        self.inner, self.e, self.sup = inner, engine, supervisor
        self.ring, self.inbox, self.estop = ring, inbox, estop
        self.k = 0
        self.row = [0.0] * len(TELEMETRY_FIELDS)
        self.t_prev = None
        self.hold = not auto_start     # wait for the operator's "start" after dither

    @property
    def finished(self):
        return self.e.finished

    def before(self, t, s, v):
        if self.estop.is_set() and not self.sup.latched:
            self.sup.trip("external", ESTOP_REASON, s.t_s, s.seq, loop_t_s=t)
        self.k += 1
        if self.k % 5 == 0:
            for _ in range(8):
                try:
                    trig = self.inbox.get_nowait()
                except (queue.Empty, OSError, EOFError, ValueError):
                    break
                trig, reason, seen = split_trigger(trig)
                if trig == "start":
                    self.hold = False
                else:
                    self.e.request(trig, reason, faults_seen=seen)
        if self.hold and self.e.state is State.WAIT_EMG:
            # the operator has not started yet: keep the EMG gate shut (the leg is held)
            self.e.ctx.emg_above_since_s = None
        out = self.inner.before(t, s, v)
        if self.hold and self.e.state is State.WAIT_EMG:
            self.e.ctx.emg_above_since_s = None
        return out

    def vented(self, t, fault):
        self.inner.vented(t, fault)

    def after(self, t, s, cmd, out, timing, fault):
        self.inner.after(t, s, cmd, out, timing, fault)
        e, ctx, r = self.e, self.e.ctx, self.row
        cs = e.current_set()
        r[0], r[1], r[2], r[3] = t, float(int(e.state)), float(ctx.set_index), float(ctx.n_sets)
        r[4], r[5] = float(ctx.rep), float(cs.repetitions)
        r[6], r[7], r[8], r[9] = e.F_des, s.force_N, e.f_des, e.f_pred
        plant = e.plant
        r[10] = plant.muscle_force(e.p.target_muscle) if plant is not None and \
            plant.subject is not None else math.nan
        r[11] = e.knee
        r[12] = e.emg.target_env
        r[13] = cs.threshold_frac_mvc
        r[14] = timing[3]
        r[15] = float(cause_code(fault.cause) if fault is not None else 0)
        r[16] = max(0.0, ctx.rest_until_s - ctx.now_s) if math.isfinite(ctx.rest_until_s) \
            else math.nan
        r[17] = (timing[2] - timing[1])
        self.ring.push(r)


def run_child(spec, ring_name: str, capacity: int, conn, load, make_hook,
              **run_kwargs) -> None:
    """The body of a session child process, shared by :class:`SessionProcess` and the
    console's child: real-time settings (``spec.realtime``: the loop takes the last CPU
    and SCHED_FIFO at ``spec.rt_priority`` where allowed, docs/realtime.md), the
    telemetry ring, ``load()`` -> the protocol, one virtual subject (``spec.seed``,
    ``spec.subject_name``), :func:`~exoapp.session.run.run_session` with the hook
    ``make_hook(inner, engine, supervisor, ring)`` and ``run_kwargs`` (``max_duration_s``
    may be a callable of the protocol); the result (or the error as one line, never a
    traceback on the UI's screen) goes back through ``conn``."""
    import dataclasses
    import os
    import warnings

    from exoapp.control.telemetry import SharedRing
    from exoapp.session.batch import make_subjects
    from exoapp.session.run import run_session

    warnings.simplefilter("ignore")
    if spec.realtime:
        from exoapp.control.runner import apply_realtime_settings

        n = os.cpu_count() or 1
        apply_realtime_settings(n - 1 if n > 1 else None, spec.rt_priority)
    ring = SharedRing(capacity, len(TELEMETRY_FIELDS), name=ring_name)
    result: dict[str, Any] = {"outcome": "error", "directory": None, "faults": []}
    p = None
    try:
        p = load()
        subj = make_subjects(1, spec.seed)[0]
        subj = dataclasses.replace(subj, name=spec.subject_name)
        cap = run_kwargs.pop("max_duration_s", None)
        if callable(cap):
            run_kwargs["max_duration_s"] = cap(p)
        elif cap is not None:
            run_kwargs["max_duration_s"] = cap
        res = run_session(p, subject=subj, seed=spec.seed, out_dir=spec.out_dir,
                          realtime=spec.realtime,
                          wrap_hook=lambda inner, engine, sup: make_hook(inner, engine,
                                                                         sup, ring),
                          **run_kwargs)
        result = dataclasses.asdict(res)
    except Exception as e:  # reported to the UI, never a traceback on its screen
        if p is not None:   # a backend's option error names the protocol's key
            from exoapp.session.protocol import backend_option_error

            e = backend_option_error(e, p)
        result["error"] = f"{type(e).__name__}: {e}"
    finally:
        try:
            conn.send(result)
        except Exception:
            pass
        ring.close()


def calibration_abort(estop, stop_request, orphan: tuple[str, str] | None = None):
    """The in-session stiction test's stop check, asked every tick (its loop reads no
    inbox): the e-stop flag (:data:`ESTOP_REASON`: a fault) or a front end's stop
    (``"abort:<reason>"``: :meth:`SessionProcess.stop` wrote the reason); with ``orphan``
    = (cause, reason), the parent's death too (``"gone:<cause>:<reason>"``,
    :mod:`exoapp.session.unattended`)."""
    ppid = os.getppid()

    def check() -> str | None:
        if estop.is_set():
            return ESTOP_REASON
        r = stop_request.value
        if r:
            return f"abort:{r.decode('utf-8', 'replace')}"
        if orphan is not None and os.getppid() != ppid:
            return f"gone:{orphan[0]}:{orphan[1]}"
        return None
    return check


def _child(spec: SessionSpec, ring_name: str, capacity: int, inbox, estop, stop_request,
           conn) -> None:
    import dataclasses

    from exoapp.session.protocol import load_protocol

    def load():
        p = load_protocol(spec.protocol, check_feasibility=False)
        if spec.backend and spec.backend != p.backend:
            p = dataclasses.replace(p, backend=spec.backend)
        return p

    run_child(spec, ring_name, capacity, conn, load,
              lambda inner, engine, sup, ring: UiHook(inner, engine, sup, ring, inbox, estop,
                                                      spec.auto_start),
              abort_calibration=calibration_abort(estop, stop_request))


class SessionProcess:
    """Run a protocol's session in a child process; see the module doc."""

    def __init__(self, spec: SessionSpec, ring_capacity: int = 16384):
        from exoapp.control.telemetry import SharedRing

        self.spec = spec
        ctx = mp.get_context("spawn")
        self.ring = SharedRing(ring_capacity, len(TELEMETRY_FIELDS))
        self.inbox = ctx.Queue()
        self.estop_flag = SharedFlag(ctx)         # lock-free: read every tick (flags.py)
        self.stop_request = SharedText(ctx)       # a stop's reason (stiction test), b"": none
        self._parent, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, name="exoapp-session", daemon=True,
                                 args=(spec, self.ring.name, ring_capacity, self.inbox,
                                       self.estop_flag, self.stop_request, child))
        self._result: dict | None = None

    def start(self) -> "SessionProcess":
        # the session directories there before this child: a lost result is read back
        # only from one it made (never an older session's)
        self._before = self._session_dirs()
        self._proc.start()
        return self

    def _session_dirs(self) -> set[str]:
        root = Path(self.spec.out_dir) if self.spec.out_dir else None
        try:
            return {d.name for d in root.iterdir()} if root is not None and root.is_dir() \
                else set()
        except OSError:
            return set()

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    @property
    def pid(self) -> int | None:
        """The session (loop) process's pid once started."""
        return self._proc.pid

    def telemetry(self) -> tuple[np.ndarray, int]:
        """Rows since the last call (oldest first) and how many were skipped."""
        return self.ring.read_new()

    def latest(self) -> np.ndarray | None:
        return self.ring.latest()

    def send(self, trigger: str) -> None:
        """An operator trigger (start, pause, resume, skip_rest, abort, reset)."""
        self.inbox.put(trigger)

    def abort(self, reason: str = "operator") -> None:
        """The operator's abort, also during the in-session stiction test (which reads no
        inbox: the abort waited for the test's end, seconds of moving the rod)."""
        self.stop_request.put(reason)
        self.send("abort")

    def estop(self) -> None:
        """Emergency stop: vents within one control tick (shared flag)."""
        self.estop_flag.set()

    def clear_estop(self) -> None:
        self.estop_flag.clear()

    def result(self, timeout: float | None = 0.0) -> dict | None:
        if self._result is None and self._parent.poll(timeout):
            try:
                self._result = self._parent.recv()
            except (EOFError, OSError):     # the child died before or while sending it
                self._result = self._result_from_disk()
        return self._result

    def _result_from_disk(self) -> dict:
        """The outcome the child wrote into its session's manifest (the newest session
        directory under ``spec.out_dir`` that it made), when the result message was lost;
        else "crashed" (nothing recorded)."""
        import json

        lost = {"outcome": "crashed", "directory": None, "faults": [],
                "note": "the session process ended without a result or a recording"}
        root = Path(self.spec.out_dir) if self.spec.out_dir else None
        if root is None or not root.is_dir():
            return lost
        before = getattr(self, "_before", set())
        from exoapp.session.assemble import session_dir_pattern

        mine = session_dir_pattern(self.spec.subject_name, self.spec.seed)
        dirs = sorted((d for d in root.iterdir() if d.name not in before
                       and mine.search(d.name) and (d / "manifest.json").is_file()),
                      key=lambda d: d.stat().st_mtime)
        if not dirs:
            return lost
        try:
            m = json.loads((dirs[-1] / "manifest.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return lost
        if not isinstance(m, dict):
            return lost
        return {"outcome": m.get("outcome") or "crashed", "directory": str(dirs[-1]),
                "faults": list(m.get("faults") or []), "subject": self.spec.subject_name,
                "note": "result message lost; read from the session's manifest"}

    def stop(self, timeout: float = 30.0, reason: str | None = None) -> dict | None:
        """Clean stop: abort (the valves vent at once; ``reason`` on record, default the
        operator's), then wait up to ``timeout`` for the
        child to close its recording and send its result (a lockstep session's writer
        may have seconds of backlog to drain; killing it then would cut the recording and
        the result short)."""
        if self._proc.is_alive():
            why = reason or "operator"
            # read every tick by the stiction test (no inbox there), by the loop from the
            # inbox
            self.stop_request.put(why)
            self.send(f"abort:{why}")
            self._proc.join(timeout)
        if self._proc.is_alive():
            self.estop()
            self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        return self.result(0.5)

    def close(self) -> None:
        self.stop()
        self.ring.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()


def session_directory(result: dict | None) -> Path | None:
    d = (result or {}).get("directory")
    return Path(d) if d else None
