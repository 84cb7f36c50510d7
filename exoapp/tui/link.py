"""The operator console's link to its session process. Imports no textual.

:class:`ConsoleSession` is a :class:`exoapp.session.process.SessionProcess` (same ring,
operator queue, per-tick e-stop flag, clean :meth:`stop`) whose child differs in what an
operator at a console needs and the headless child does not give:

* **FAULT does not end the session.** The headless child stops at the first fault
  (``SessionEngine.stop_at_end``); here a fault vents and waits for the operator's
  ``reset`` (FAULT -> IDLE, the interrupted set restarts from its first repetition) and
  ``start`` (IDLE -> DITHER), or for ``abort`` (ends the session, outcome ``fault``).
  DONE and ABORTED still end it.
* **Set-up overrides**: device, controller, backend and a calibration file chosen on the
  set-up screen are applied to the protocol file's table before validation
  (:func:`load_console_protocol`, also used by the set-up screen to show errors in place).
* **Events out**: every state transition (trigger, source, destination, the reason, the
  fault cause) goes to the console through a queue, so it can show *why* a state was
  entered; the loop only appends to an unbounded queue (never blocks). Each carries
  ``faults``, the session's fault count so far; a fault latched while already in FAULT
  is an event of its own (``kind = "fault"``). The console's ``reset`` names the count it
  was told of, and the engine refuses it if a fault came after (the operator resets only
  a fault they were shown, whenever the child reads the operator queue).
* **Orphan guard**: if the console's process dies (killed terminal), the session aborts by
  itself within a second (:mod:`exoapp.session.unattended`): valves vented, data kept,
  outcome ``interrupted``.
* **Lockstep waits at wall speed**: with ``realtime=False`` the loop runs as fast as it
  can, but while the session waits on the operator (the start held in WAIT EMG, PAUSED,
  FAULT, IDLE) the child sleeps so that session time runs no faster than the wall clock.
  Otherwise a held start raced through simulated minutes (the leg held, the EMG recorded)
  and hit the session's time cap within a few minutes of wall time.

See the module doc of :mod:`exoapp.session.process` for the data paths.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import queue
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from exoapp.session.codes import State
from exoapp.session.flags import SharedFlag, SharedText
from exoapp.session.unattended import end_unattended
from exoapp.session.process import (
    ESTOP_REASON,
    TELEMETRY_FIELDS,
    SessionProcess,
    UiHook,
    calibration_abort,
    run_child,
    split_trigger,
    trigger_message,
)

__all__ = ["ConsoleSpec", "ConsoleSession", "load_console_protocol"]


@dataclass(frozen=True)
class ConsoleSpec:
    """What the console's session child runs (picklable). ``None`` = the protocol's own."""

    protocol: str
    subject_name: str = "S01"
    seed: int = 0
    out_dir: str | None = None
    realtime: bool = True
    backend: str | None = None
    device: str | None = None
    controller: str | None = None
    calibration: str | None = None      # calibration file (e.g. from the calibration screen)
    auto_start: bool = False            # True: no operator start needed after the dither
    rt_priority: int | None = 50
    operator_slack_s: float = 1800.0    # added to the session's time cap (pauses, waits)


def load_console_protocol(protocol: str, *, backend: str | None = None,
                          device: str | None = None, controller: str | None = None,
                          calibration: str | None = None, check_feasibility: bool = True):
    """The protocol file ``protocol`` (a path or a shipped name) with the set-up screen's
    overrides applied before validation. Errors are :class:`exoapp.errors.ConfigError`
    naming file, key and value (``err.key`` tells which field is at fault)."""
    from exoapp.session.protocol import load_protocol, protocol_from_dict

    over: dict[str, Any] = {}
    if backend:
        over["backend"] = backend
    if device:
        over["device"] = _path_or_name(device)
    if calibration:
        over["calibration"] = str(Path(calibration).resolve())
    if not over and not controller:
        return load_protocol(protocol, check_feasibility=check_feasibility)
    base = load_protocol(protocol, check_feasibility=False)   # name resolution, first errors
    raw = Path(base.source).read_bytes()
    data = tomllib.loads(raw.decode("utf-8"))
    data.update(over)
    if controller:
        cur = data.get("controller") if isinstance(data.get("controller"), dict) else {}
        if cur.get("name") != controller:           # gains belong to the old plugin
            data["controller"] = {"name": controller}
    digest = hashlib.sha256(raw + repr((sorted(over.items()), controller)).encode()
                            ).hexdigest()[:16]
    return protocol_from_dict(data, source=base.source, digest=digest,
                              check_feasibility=check_feasibility)


def _path_or_name(ref: str) -> str:
    p = Path(ref)
    return str(p.resolve()) if p.is_file() else ref


_OPERATOR_WAITS = (State.PAUSED, State.FAULT, State.IDLE)
CONSOLE_GONE = "the console went away (killed or crashed)"


class _OperatorHook(UiHook):
    """The headless child's tick hook (e-stop flag, operator queue, telemetry row) with
    the console's behaviour (module doc)."""

    def __init__(self, inner, engine, supervisor, ring, inbox, estop, auto_start, outbox,
                 pace_waits: bool = False):
        super().__init__(inner, engine, supervisor, ring, inbox, estop, auto_start)
        engine.stop_at_end = False          # a fault waits for the operator (module doc)
        self.auto_start, self.outbox = auto_start, outbox
        self._sent = 0
        self._faults_told = 0               # faults the console has been told of (events)
        engine.on_refused = self._refused
        self._ppid = os.getppid()
        self.pace_waits = pace_waits        # lockstep: wait on the operator at wall speed
        self._anchor: tuple[float, float] | None = None   # (session t, wall t) of the wait

    def waiting_on_operator(self) -> bool:
        """The session waits for the operator: the start held, paused, faulted, idle."""
        st = self.e.state
        return (st is State.WAIT_EMG and self.hold) or st in _OPERATOR_WAITS

    def _pace(self, t: float) -> None:
        """Lockstep only: while waiting on the operator, sleep so that session time ``t``
        runs no faster than the wall clock (module doc)."""
        if not self.waiting_on_operator():
            self._anchor = None
            return
        now = time.perf_counter()
        if self._anchor is None:
            self._anchor = (t, now)
            return
        ahead = (t - self._anchor[0]) - (now - self._anchor[1])
        if ahead > 0.002:                   # sleep in steps of a few ticks, not per tick
            time.sleep(ahead)

    def before(self, t, s, v):
        if self.estop.is_set() and not self.sup.latched:
            self.sup.trip("external", ESTOP_REASON, s.t_s, s.seq, loop_t_s=t)
        self.k += 1
        if self.k % 5 == 0:
            self._operator()
        if self.k % 250 == 0 and os.getppid() != self._ppid and not self.e.finished:
            # nobody can stop it now: it ends itself, vented (session/unattended.py)
            end_unattended(self.e, "console", CONSOLE_GONE, "the console went away")
        e = self.e
        if self.hold and e.state is State.WAIT_EMG:
            e.ctx.emg_above_since_s = None
        out = self.inner.before(t, s, v)
        if self.hold and e.state is State.WAIT_EMG:
            e.ctx.emg_above_since_s = None
        return out

    def _operator(self) -> None:
        e = self.e
        for _ in range(8):
            try:
                trig = self.inbox.get_nowait()
            except (queue.Empty, OSError, EOFError, ValueError):
                return
            trig, reason, seen = split_trigger(trig)
            if trig == "start":
                self.hold = False
                if e.state is State.IDLE:              # after a fault reset
                    e.request("start", reason)
            elif trig == "abort" and e.state is State.FAULT:   # no abort out of FAULT
                self._end("fault", f"{reason} abort while faulted")
            else:
                if trig == "reset":
                    self.hold = not self.auto_start
                e.request(trig, reason, faults_seen=seen)

    def _refused(self, trigger: str, state: State, reason: str) -> None:
        """The engine refused an operator trigger: the console is told, with the fault
        count and the newest fault (a reset for an older fault: the operator now sees the
        newer one and may reset it; a lost event cannot block the reset for good)."""
        e = self.e
        ev = {"kind": "refused", "trigger": trigger, "state": state.name.lower(),
              "t_s": e.ctx.now_s, "faults": len(e.faults)}
        if e.faults:
            ev.update(cause=e.faults[-1]["cause"], fault_reason=e.faults[-1]["reason"])
        self._faults_told = max(self._faults_told, len(e.faults))
        self._emit(ev)

    def _end(self, outcome: str, reason: str) -> None:
        e = self.e
        if not e.finished:
            e.finished, e.outcome = True, outcome
            self._emit({"kind": "end", "outcome": outcome, "reason": reason,
                        "t_s": e.ctx.now_s})
            if e.recorder is not None:      # on record too (e.g. an abort while faulted)
                e.recorder.event("end", e.ctx.now_s, outcome=outcome, reason=reason)

    def after(self, t, s, cmd, out, timing, fault):
        super().after(t, s, cmd, out, timing, fault)
        e = self.e
        hist = e.machine.history
        while self._sent < len(hist):
            d = hist[self._sent].as_dict()
            self._sent += 1
            d["kind"] = "transition"
            if d["dest"] == "fault":            # each one is one fault on record
                d["cause"] = e.ctx.fault_cause
                self._faults_told = min(self._faults_told + 1, len(e.faults))
            d["faults"] = self._faults_told
            self._emit(d)
        while self._faults_told < len(e.faults):   # latched with no transition (in FAULT)
            f = e.faults[self._faults_told]
            self._faults_told += 1
            self._emit({"kind": "fault", "t_s": f["t_s"], "cause": f["cause"],
                        "reason": f["reason"], "faults": self._faults_told})
        st = e.state
        if st is State.DONE:
            self._end("completed", "all sets done")
        elif st is State.ABORTED:
            why = next((r.reason for r in reversed(hist) if r.dest is State.ABORTED),
                       "operator")
            # an operator's abort, or the session's own when the console went away
            self._end(e.end_as, f"abort: {why}" if e.end_as == "aborted" else why)
        if self.pace_waits:
            self._pace(t)

    def _emit(self, event: dict) -> None:
        try:
            self.outbox.put_nowait(event)
        except Exception:   # a full or closed queue must never stop the loop
            pass


def _console_child(spec: ConsoleSpec, ring_name: str, capacity: int, inbox, outbox, estop,
                   stop_request, conn) -> None:
    """The console's session child: :func:`exoapp.session.process.run_child` with the
    console's protocol overrides, its operator hook and a duration cap."""
    from exoapp.session.assemble import expected_duration_s

    outbox.cancel_join_thread()      # never hang at exit on an unread event
    run_child(spec, ring_name, capacity, conn,
              lambda: load_console_protocol(spec.protocol, backend=spec.backend,
                                            device=spec.device, controller=spec.controller,
                                            calibration=spec.calibration,
                                            check_feasibility=False),
              lambda inner, engine, sup, ring: _OperatorHook(
                  inner, engine, sup, ring, inbox, estop, spec.auto_start, outbox,
                  pace_waits=not spec.realtime),
              max_duration_s=lambda p: (expected_duration_s(p) * 3 + 120.0
                                        + spec.operator_slack_s),
              abort_calibration=calibration_abort(
                  estop, stop_request, orphan=("console", CONSOLE_GONE)))


class ConsoleSession(SessionProcess):
    """:class:`SessionProcess` running the console's child (module doc); adds
    :meth:`events` and :meth:`reset`."""

    def __init__(self, spec: ConsoleSpec, ring_capacity: int = 16384):
        from exoapp.control.telemetry import SharedRing

        # the same attributes SessionProcess.__init__ sets, with the console's child
        self.spec = spec
        ctx = mp.get_context("spawn")
        self.ring = SharedRing(ring_capacity, len(TELEMETRY_FIELDS))
        self.inbox = ctx.Queue()
        self.outbox = ctx.Queue()
        self.estop_flag = SharedFlag(ctx)
        self.stop_request = SharedText(ctx)
        self._parent, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_console_child, name="exoapp-console-session",
                                 daemon=True,
                                 args=(spec, self.ring.name, ring_capacity, self.inbox,
                                       self.outbox, self.estop_flag, self.stop_request,
                                       child))
        self._result: dict | None = None
        self._started = False

    def start(self) -> "ConsoleSession":
        super().start()
        self._started = True          # only now may a poller read "not alive" as "ended"
        return self

    @property
    def started(self) -> bool:
        return self._started

    def events(self, limit: int = 64) -> list[dict]:
        """Transition, fault, refused and end events since the last call (never
        blocks)."""
        out = []
        for _ in range(limit):
            try:
                out.append(self.outbox.get_nowait())
            except (queue.Empty, OSError, EOFError, ValueError):
                break
        return out

    def reset(self, faults_seen: int | None = None) -> None:
        """Operator fault reset: lower the e-stop flag, then ask the engine to reset the
        fault(s) the console had been told of (``faults_seen``, the events' ``faults``;
        None: whatever is latched when the child reads it)."""
        self.clear_estop()
        self.send(trigger_message("reset", faults_seen=faults_seen))

    def stop(self, timeout: float = 30.0, reason: str | None = None) -> dict | None:
        if not self._started:
            return None
        return super().stop(timeout, reason)

    def close(self) -> None:
        super().close()
        for q in (self.inbox, self.outbox):
            try:
                q.close()
                q.cancel_join_thread()
            except Exception:
                pass
