"""Run one session of a protocol on a backend, headless: the glue of the session layer.

:func:`run_session` builds everything from a :class:`~exoapp.session.protocol.Protocol`
(model, subject, device, inverse solver, backend, controller, safety supervisor, recorder),
then runs the session:

1. EMG normalization: the MVC level of the target muscle comes from the calibration file
   (``[emg] mvc_V``); on the simulator, without one, from the virtual subject's EMG model
   (:func:`exoapp.sim.emg.mvc_reference_V`: the envelope an isometric MVC trial of that
   subject gives through the same filter). On hardware without a calibrated MVC level the
   session is refused before any actuation.
2. Stiction: from the calibration file if valid, else the slow saw-tooth breakaway test of
   :func:`exoapp.control.calibration.calibrate_stiction` through the bus (state
   CALIBRATE_STICTION), the subject relaxed.
3. The session loop: :class:`~exoapp.control.loop.ControlLoop` with the
   :class:`~exoapp.session.engine.SessionEngine` as its tick hook, until done, aborted or
   faulted (or a signal: the loop vents on the way out either way).

What it is built from (backend, EMG envelopes, supervisor, recorder and manifest):
:mod:`exoapp.session.assemble`.

Every path out leaves the valves vented (the loop's ``finally``), the recorder closed with
the outcome, and the backend closed.
"""

from __future__ import annotations

import signal
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from exoapp.errors import ExoError
from exoapp.session.assemble import (build_subject, calibration_record, controller_gains,
                                     emg_processors, expected_duration_s, open_recorder,
                                     open_session_backend, session_dir_pattern,
                                     session_supervisor)

__all__ = ["SessionResult", "run_session", "build_subject", "controller_gains",
           "expected_duration_s", "session_dir_pattern"]


@dataclass(frozen=True)
class SessionResult:
    directory: str | None
    outcome: str                 # completed | aborted | fault | interrupted | calibration_failed
    faults: tuple[dict, ...]
    sim_time_s: float            # session time: the session loop's, after the calibration
    wall_s: float
    subject: str
    calibration_s: float = 0.0   # the stiction test's loop time, before the session time


def run_session(protocol, *, subject=None, seed: int = 0, out_dir: str | Path | None = None,
                realtime: bool = False, backend=None, record: bool | None = None,
                progress: Callable[[Any], None] | None = None,
                max_duration_s: float | None = None, on_engine=None,
                wrap_hook=None, abort_calibration=None,
                dir_stamp: str | None = None) -> SessionResult:
    """Run one session (module doc). ``subject`` a VirtualSubject for the simulator;
    ``backend`` an already configured backend (else built from the protocol);
    ``progress(engine)`` is called about twice a second of session time; ``on_engine``
    receives the engine before the loop starts (the UI's handle for operator triggers);
    ``wrap_hook(engine, supervisor) -> hook`` replaces the tick hook with a wrapper (the
    operator console's telemetry and command path); ``abort_calibration()``, asked every
    tick of the in-session stiction test (before the loop and its hook exist), returns a
    reason to stop it: the console's emergency stop (a fault), ``"abort:<reason>"`` (a
    front end's stop: aborted) or ``"gone:<cause>:<reason>"`` (its front end was killed:
    interrupted, :mod:`exoapp.session.unattended`). ``dir_stamp`` (YYYYmmdd-HHMMSS)
    starts the session directory's name instead of the time of the session's start (a
    batch's sessions share the batch's)."""
    from exoapp.control.controller import load_controller
    from exoapp.control.loop import ControlLoop, LoopConfig
    from exoapp.control.signals import LoopTerminated, signal_number
    from exoapp.model.device import load_device
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.bank import digest_of
    from exoapp.optimize.inverse import InverseSolver
    from exoapp.session._bank import manifest_record, session_banks
    from exoapp.session.engine import SEATED_HIP_RAD, SessionEngine

    wall0 = time.perf_counter()
    p = protocol
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(p.model)
    body = load_subject(p.subject)
    leg = LegModel(body)
    device = load_device(p.device)
    inverse = InverseSolver(model, leg, constrained_joints=p.constrained_joints)
    posture = (SEATED_HIP_RAD, 0.0)
    # inverse_method = "bank": every set's bank, built before anything is opened
    banks = session_banks(p, model=model, leg=leg, device=device, inverse=inverse,
                          posture=posture, subject_digest=digest_of(body.to_dict()))
    vsubj = None
    own_backend = backend is None
    if own_backend:
        backend, vsubj = open_session_backend(p, subject, seed, device, posture)
    try:    # an opened backend is closed again if the session cannot start
        name = vsubj.name if vsubj is not None else p.backend
        rate = float(p.loop_rate_Hz)
        procs = emg_processors(p, backend, rate)
        supervisor = session_supervisor(p, device)
    except BaseException:
        if own_backend:
            backend.close()
        raise
    recorder = None
    # "error" until a path below says otherwise: a failure nobody anticipated (a plugin's,
    # a bug) must not close the manifest as an operator's abort
    outcome, faults, sim_t = "error", (), 0.0
    directory = engine = None
    cal_s: list[float] = []      # the stiction test's loop time (not session time)

    def result(outcome_: str, faults_: tuple, sim_t_: float) -> SessionResult:
        return SessionResult(str(directory) if directory else None, outcome_, faults_,
                             sim_t_, time.perf_counter() - wall0, name, sum(cal_s))
    try:
        if record if record is not None else p.recording.enabled:
            recorder, directory = open_recorder(
                p, Path(out_dir or p.recording.directory), name, seed, realtime=realtime,
                model=model, device=device, body=body, vsubj=vsubj, procs=procs,
                banks=banks, posture=posture, emg_muscles=backend.emg_muscles,
                stamp=dir_stamp)
        engine = SessionEngine(p, recorder=recorder, model=model, leg=leg, device=device,
                               inverse=inverse, backend=backend, emg_processor=procs,
                               posture=posture, banks=banks)
        engine.supervisor = supervisor
        ctx, machine = engine.ctx, engine.machine
        if ctx.calibration_valid():
            if recorder is not None:    # what was used, even if the file changes later
                recorder.update_manifest(calibration=calibration_record(p))
            machine.fire("start", reason="calibration file")
        else:
            ended = _stiction_test(p, engine, backend, device, vsubj, realtime,
                                   abort_calibration, cal_s)
            if ended is not None:
                outcome, faults = ended
                return result(outcome, faults, 0.0)
        controller = load_controller(p.controller.name, **controller_gains(p, ctx.stiction_N))
        if on_engine is not None:
            on_engine(engine)
        # the rod velocity (the feedforward's volume term, the knee estimate) comes from a
        # 120 Hz tracker's steps: filtered over 60 ms (the Table 4 tuning)
        cfg = LoopConfig(rate_hz=rate, lockstep=not realtime, stop_on_fault=False,
                         velocity_filter_s=0.06)
        hook = _ProgressHook(engine, progress, rate) if progress else engine
        if wrap_hook is not None:
            hook = wrap_hook(hook, engine, supervisor)
        loop = ControlLoop(backend, controller, {"kind": "constant", "force_N": 0.0},
                           supervisor=supervisor, config=cfg,
                           hook=hook, keep_log=False)   # the recorder keeps the ticks
        cap = max_duration_s or expected_duration_s(p) * 3 + 120.0
        try:
            run = loop.run(duration_s=cap)
        except ExoError as e:   # the backend failed: the loop vented and re-raised
            cause = supervisor.fault.cause if supervisor.fault is not None else "backend_io"
            engine.ctx.fault_cause = cause
            engine.machine.fire("fault", reason=str(e), cause=cause)
            outcome = "fault"
            faults = tuple(engine.faults) or ({"cause": cause, "reason": str(e)},)
            return result(outcome, faults, engine.ctx.now_s)
        sim_t = run.duration_s
        if recorder is not None and banks:   # the ticks the rate limit lowered
            recorder.update_manifest(inverse=manifest_record(p, banks, engine.planner))
        # the signal's own words (in FAULT the supervisor keeps the first fault, not it)
        sig_why = f"signal: {signal.Signals(run.signum).name}: loop stopped, valves vented" \
            if run.stopped_by == "signal" and run.signum else None
        if run.stopped_by == "signal":
            outcome = "interrupted"
            if recorder is not None and sig_why:
                # on record with the events too (they ended at the last transition)
                recorder.event("fault", engine.ctx.now_s, cause="signal", reason=sig_why)
        elif run.stopped_by == "session":
            outcome = engine.outcome
        elif run.stopped_by == "duration":
            outcome = "timeout"
        else:
            outcome = engine.outcome if engine.outcome != "running" else run.stopped_by
        faults = tuple(engine.faults)
        if supervisor.fault is not None and not faults:
            faults = ({"cause": supervisor.fault.cause, "reason": str(supervisor.fault)},)
        elif sig_why and not any(f.get("cause") == "signal" for f in faults):
            # a signal in FAULT (after an e-stop): the signal is on record too
            faults += ({"cause": "signal", "reason": sig_why, "t_s": engine.ctx.now_s},)
        return result(outcome, faults, sim_t)
    except (KeyboardInterrupt, LoopTerminated) as e:   # outside a loop: vented (each
        outcome = "interrupted"                          # loop's exit, close())
        name = signal.Signals(signal_number(e)).name
        why = f"signal: {name}: stopped outside the control loop, valves vented"
        faults = tuple(engine.faults) if engine is not None else ()
        if not any(str(f.get("cause")) == "signal" for f in faults if isinstance(f, dict)):
            faults += ({"cause": "signal", "reason": why},)
            if recorder is not None:
                recorder.event("fault", engine.ctx.now_s if engine is not None else 0.0,
                               cause="signal", reason=why)
        raise
    except BaseException as e:      # on record as what it was, then it goes on
        outcome = "error"
        faults = tuple(engine.faults) if engine is not None else ()
        faults += ({"cause": "error", "reason": f"{type(e).__name__}: {e}"},)
        raise
    finally:
        try:
            if recorder is not None:
                recorder.close(outcome=outcome, faults=list(faults))
        finally:
            if own_backend:
                backend.close()


def _stiction_test(p, engine, backend, device, vsubj, realtime, abort_calibration,
                   cal_s: list) -> tuple[str, tuple] | None:
    """The in-session stiction test (no valid calibration; the subject relaxed). None when
    it calibrated (the machine goes on); else the session's (outcome, faults): interrupted,
    stopped by a front end, the operator's e-stop, failed, or the backend failed (vented
    either way, the recording kept)."""
    from exoapp.control.calibration import (CalibrationError, CalibrationInterrupted,
                                            calibrate_stiction)
    from exoapp.session.stiction_rows import StictionTicks

    ctx, machine, recorder = engine.ctx, engine.machine, engine.recorder
    machine.fire("calibrate", reason="no valid calibration")
    if vsubj is not None and backend.plant.intent is not None:
        backend.plant.intent.relax()
    from exoapp.control.loop import LoopConfig

    # its ticks, recorded once it has ended (stiction_rows.py); its loop runs at the default
    ticks = StictionTicks(engine, LoopConfig().period_s)
    lim = p.limits          # the protocol's sensor and load-cell limits hold here too
    limits = dict(stale_s=lim.sensor_stale_s, force_mismatch_s=lim.force_mismatch_s,
                  **({} if lim.force_mismatch_N is None else
                     {"force_mismatch_N": lim.force_mismatch_N}))
    try:
        try:
            res = calibrate_stiction(backend, device, rate_N_s=100.0, teeth=2,
                                     threshold_m=0.006,
                                     max_N=min(400.0, 0.5 * p.limits.max_force_N),
                                     realtime=realtime, abort=abort_calibration,
                                     durations=cal_s, on_tick=ticks, **limits)
        finally:
            ticks.flush()
        ctx.stiction_N = res.stiction_N
        if recorder is not None:
            recorder.update_manifest(calibration={"stiction_N": res.stiction_N,
                                                  "external_load_N": res.external_load_N,
                                                  "spread_N": res.spread_N,
                                                  "source": "session"})
        machine.fire("calibrated", reason=f"stiction {res.stiction_N:.1f} N")
    except CalibrationError as e:
        why = abort_calibration() if abort_calibration is not None else None
        if why and why.startswith("gone:"):   # its front end was killed (unattended.py)
            cause, _, reason = why[5:].partition(":")
            machine.fire("abort", reason=f"{reason} (during the stiction test)")
            faults = ({"t_s": ctx.now_s, "cause": cause, "reason": reason},)
            f = getattr(e, "fault", None)      # a safety fault before it stays on record
            if f is not None and not f.message.startswith("gone:"):
                faults = ({"t_s": _fault_t(ticks, f), "cause": f.cause, "reason": str(f)},
                          ) + faults
            return "interrupted", faults
        if isinstance(e, CalibrationInterrupted):   # Ctrl-C etc.: vented, kept
            machine.fire("abort", reason=f"interrupted during the stiction test ({e})")
            return "interrupted", ()
        if why and why.startswith("abort:"):   # a front end's stop (quit, ...)
            machine.fire("abort", reason=f"{why[6:]} (during the stiction test)")
            return "aborted", ()
        if why:           # the operator's e-stop: a fault, on record as such
            ctx.fault_cause = "external"
            machine.fire("fault", reason=f"external: {why} (during the stiction test)",
                         cause="external")
            return "fault", tuple(engine.faults)
        machine.fire("calibration_failed", reason=str(e))
        f = getattr(e, "fault", None)   # the supervisor stopped it: on record
        return "calibration_failed", \
            ({"t_s": _fault_t(ticks, f), "cause": f.cause, "reason": str(f)},) \
            if f is not None else ()
    except ExoError as e:   # the backend failed during the test: vented, a fault
        ctx.fault_cause = "backend_io"
        machine.fire("fault", reason=f"{e} (during the stiction test)", cause="backend_io")
        return "fault", tuple(engine.faults) or ({"cause": "backend_io", "reason": str(e)},)
    return None


def _fault_t(ticks, fault) -> float:
    """A stiction-test fault's time on the recording's clock (its rows' times)."""
    t = fault.loop_t_s
    return ticks.session_time(t) if t == t else 0.0


class _ProgressHook:
    def __init__(self, engine, progress, rate):
        self.e, self.cb, self.every, self.k = engine, progress, max(1, int(rate / 2)), 0

    @property
    def finished(self):
        return self.e.finished

    def before(self, t, s, v):
        return self.e.before(t, s, v)

    def vented(self, t, fault):
        self.e.vented(t, fault)

    def after(self, *a):
        self.e.after(*a)
        self.k += 1
        if self.k % self.every == 0:
            self.cb(self.e)
