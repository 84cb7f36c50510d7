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

Every path out leaves the valves vented (the loop's ``finally``), the recorder closed with
the outcome, and the backend closed.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from exoapp.errors import ConfigError, ExoError

__all__ = ["SessionResult", "run_session", "build_subject", "controller_gains"]


@dataclass(frozen=True)
class SessionResult:
    directory: str | None
    outcome: str                 # completed | aborted | fault | interrupted | calibration_failed
    faults: tuple[dict, ...]
    sim_time_s: float            # session time: the session loop's, after the calibration
    wall_s: float
    subject: str
    calibration_s: float = 0.0   # the stiction test's loop time, before the session time


def build_subject(protocol, base=None):
    """The virtual subject's intent from the protocol: its range and speed; the session
    starts the repetitions (no autostart); brief pauses at the ends (0.3 s / 0.2 s). A
    subject without a body of its own gets the protocol's subject file (anthropometrics,
    passive joint viscosity), the one the controller's leg model is built from."""
    from exoapp.sim.subject import VirtualSubject

    vs = base if base is not None else VirtualSubject()
    if vs.body is None:          # the protocol's subject: the body the controller models
        from exoapp.model.subject import load_subject
        vs = dataclasses.replace(vs, body=load_subject(protocol.subject))
    lo, hi = protocol.range_rad
    intent = dataclasses.replace(vs.intent, start_rad=lo, end_rad=hi,
                                 velocity_rad_s=protocol.knee_velocity_rad_s,
                                 autostart_s=None, dwell_start_s=min(vs.intent.dwell_start_s, 0.3),
                                 dwell_end_s=min(vs.intent.dwell_end_s, 0.2))
    return dataclasses.replace(vs, intent=intent)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "session"


def session_dir_pattern(subject_name: str, seed: int) -> re.Pattern:
    """What the name of a session directory of this subject and seed ends with
    (``<stamp>_<protocol>_<subject>_s<seed>[_<n>]``, as :func:`run_session` names it)."""
    return re.compile(rf"_{re.escape(_slug(subject_name))}_s{int(seed)}(_\d+)?$")


def run_session(protocol, *, subject=None, seed: int = 0, out_dir: str | Path | None = None,
                realtime: bool = False, backend=None, record: bool | None = None,
                progress: Callable[[Any], None] | None = None,
                max_duration_s: float | None = None, on_engine=None,
                wrap_hook=None, abort_calibration=None) -> SessionResult:
    """Run one session (module doc). ``subject`` a VirtualSubject for the simulator;
    ``backend`` an already configured backend (else built from the protocol);
    ``progress(engine)`` is called about twice a second of session time; ``on_engine``
    receives the engine before the loop starts (the UI's handle for operator triggers);
    ``wrap_hook(engine, supervisor) -> hook`` replaces the tick hook with a wrapper (the
    operator console's telemetry and command path); ``abort_calibration()``, asked every
    tick of the in-session stiction test (before the loop and its hook exist), returns a
    reason to stop it (the console's emergency stop)."""
    import time

    from exoapp.control.calibration import (CalibrationError, CalibrationInterrupted,
                                            calibrate_stiction)
    from exoapp.control.controller import load_controller
    from exoapp.control.loop import ControlLoop, LoopConfig
    from exoapp.control.safety import SafetyLimits, SafetySupervisor
    from exoapp.control.signals import LoopTerminated
    from exoapp.io.registry import open_backend
    from exoapp.model.device import device_hash, load_device
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.bank import digest_of
    from exoapp.optimize.inverse import InverseSolver
    from exoapp.session._bank import manifest_record, session_banks
    from exoapp.session.columns import session_columns
    from exoapp.session.engine import SEATED_HIP_RAD, SessionEngine
    from exoapp.session.protocol import protocol_to_dict
    from exoapp.session.recorder import Recorder
    from exoapp.sim.emg import EnvelopeProcessor, mvc_reference_V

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
        config = dict(p.backend_options)
        if p.backend == "sim":
            vsubj = build_subject(p, subject)
            plant = dict(config.pop("plant", {}) or {})
            plant.setdefault("emg_muscles", sim_emg_muscles(p))
            plant.setdefault("posture_rad", (posture[0], p.range_rad[0], posture[1]))
            plant.setdefault("control_period_s", 1.0 / float(p.loop_rate_Hz))
            config.update(device=device, subject=vsubj, seed=int(seed), plant=plant)
            config.setdefault("mechanics", "knee")
        if p.backend == "can" and config.get("emulator"):
            from exoapp.session.emulated import open_emulated_can

            vsubj = build_subject(p, subject)
            plant = dict(config.get("plant", {}) or {})
            plant.setdefault("emg_muscles", sim_emg_muscles(p))
            plant.setdefault("posture_rad", (posture[0], p.range_rad[0], posture[1]))
            plant.setdefault("control_period_s", 1.0 / float(p.loop_rate_Hz))
            backend = open_emulated_can(device, vsubj, plant, seed, p.loop_rate_Hz, config)
        else:
            backend = open_backend(p.backend, config)
    try:    # an opened backend is closed again if the session cannot start
        name = vsubj.name if vsubj is not None else p.backend
        rate = float(p.loop_rate_Hz)
        if p.target_muscle not in backend.emg_muscles:
            has = ", ".join(backend.emg_muscles) or "none"
            raise ConfigError(f"backend '{p.backend}' has no EMG channel for the target "
                              f"muscle '{p.target_muscle}' (has: {has})",
                              file=p.source, key="target_muscle", value=p.target_muscle)
        procs = {m: EnvelopeProcessor(rate) for m in backend.emg_muscles}
        cal = _calibration_values(p)
        if cal.get("mvc_V"):
            for pr in procs.values():
                pr.mvc_V = float(cal["mvc_V"])
        elif getattr(backend, "plant", None) is not None and backend.plant.subject is not None:
            mvc = mvc_reference_V(backend.plant.subject.emg, rate)
            for pr in procs.values():
                pr.mvc_V = mvc
        else:
            raise ConfigError("no EMG MVC level for hardware: run an MVC trial and put "
                              "[emg] mvc_V in the calibration file", file=p.source,
                              key="calibration", value=p.calibration)
        # the pressure limit may equal the supply; the transmitter's noise and resolution must
        # not trip it, so the supervisor allows 1 % of the transmitter's range above it
        p_margin = 0.01 * device.sensors.pressure.range_Pa_gauge
        limits = SafetyLimits.for_device(device, max_force_N=p.limits.max_force_N,
                                         max_pressure_Pa=p.limits.max_pressure_Pa + p_margin,
                                         max_knee_velocity_rad_s=p.limits.max_knee_velocity_rad_s,
                                         velocity_filter_s=supervisor_velocity_filter_s(device))
        supervisor = SafetySupervisor(limits, linkage=device.linkage, time_base="session")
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
    try:
        t_sim = 0.0
        engine_kw = dict(model=model, leg=leg, device=device, inverse=inverse,
                         backend=backend, emg_processor=procs, posture=posture, banks=banks)
        if record if record is not None else p.recording.enabled:
            base = Path(out_dir or p.recording.directory)
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            directory = base / f"{stamp}_{_slug(p.name)}_{_slug(name)}_s{seed}"
            n = 1
            while directory.exists():
                n += 1
                directory = base / f"{stamp}_{_slug(p.name)}_{_slug(name)}_s{seed}_{n}"
            manifest = {
                "protocol": protocol_to_dict(p), "target_muscle": p.target_muscle,
                "posture": {"hip_rad": posture[0], "ankle_rad": posture[1]},
                "sets": [{"index": s.index + 1, "profile": s.profile, "mode": s.mode.name.lower(),
                          "label": s.label, "repetitions": s.repetitions,
                          "parameters": dict(s.parameters)} for s in p.sets],
                "hashes": {"model": model.digest, "device": device_hash(device),
                           "subject": digest_of(body.to_dict()), "protocol": p.digest},
                "backend": p.backend, "seed": int(seed), "subject": _subject_info(vsubj),
                "emg_mvc_V": {m: pr.mvc_V for m, pr in procs.items()},
                "loop_rate_Hz": rate, "realtime": bool(realtime),
                "inverse": manifest_record(p, banks),
            }
            cols = session_columns(model.names, tuple(backend.emg_muscles))
            # lockstep has no real time to keep: it waits for a slow writer, and only a
            # write stuck for 30 s (a hung disk, not a writer starved of the GIL by a busy
            # simulation) is an alarm
            recorder = Recorder(directory, cols, manifest,
                                flush_interval_s=p.recording.flush_interval_s,
                                wait_when_behind=not realtime,
                                stall_timeout_s=None if realtime else 30.0)
        engine = SessionEngine(p, recorder=recorder, **engine_kw)
        engine.supervisor = supervisor
        ctx, machine = engine.ctx, engine.machine
        if ctx.calibration_valid():
            if recorder is not None:    # what was used, even if the file changes later
                recorder.update_manifest(calibration=_calibration_record(p))
            machine.fire("start", reason="calibration file")
        else:
            machine.fire("calibrate", reason="no valid calibration")
            if vsubj is not None and backend.plant.intent is not None:
                backend.plant.intent.relax()
            try:
                res = calibrate_stiction(backend, device, rate_N_s=100.0, teeth=2,
                                         threshold_m=0.006,
                                         max_N=min(400.0, 0.5 * p.limits.max_force_N),
                                         realtime=realtime, abort=abort_calibration,
                                         durations=cal_s)
                ctx.stiction_N = res.stiction_N
                if recorder is not None:
                    recorder.update_manifest(calibration={"stiction_N": res.stiction_N,
                                                          "external_load_N": res.external_load_N,
                                                          "spread_N": res.spread_N,
                                                          "source": "session"})
                machine.fire("calibrated", reason=f"stiction {res.stiction_N:.1f} N")
            except CalibrationError as e:
                why = abort_calibration() if abort_calibration is not None else None
                if isinstance(e, CalibrationInterrupted):   # Ctrl-C etc.: vented, kept
                    machine.fire("abort", reason=f"interrupted during the stiction test "
                                 f"({e})")
                    outcome = "interrupted"
                elif why and why.startswith("abort:"):   # a front end's stop (quit, ...)
                    machine.fire("abort", reason=f"{why[6:]} (during the stiction test)")
                    outcome = "aborted"
                elif why:           # the operator's e-stop: a fault, on record as such
                    engine.ctx.fault_cause = "external"
                    machine.fire("fault", reason=f"external: {why} (during the stiction "
                                 f"test)", cause="external")
                    outcome, faults = "fault", tuple(engine.faults)
                else:
                    machine.fire("calibration_failed", reason=str(e))
                    outcome = "calibration_failed"
                    f = getattr(e, "fault", None)   # the supervisor stopped it: on record
                    if f is not None:
                        faults = ({"t_s": t_sim, "cause": f.cause, "reason": str(f)},)
                return SessionResult(str(directory) if directory else None, outcome,
                                     faults, t_sim, time.perf_counter() - wall0, name,
                                     sum(cal_s))
            except ExoError as e:   # the backend failed during the test: vented, a fault
                engine.ctx.fault_cause = "backend_io"
                machine.fire("fault", reason=f"{e} (during the stiction test)",
                             cause="backend_io")
                outcome = "fault"
                faults = tuple(engine.faults) or ({"cause": "backend_io", "reason": str(e)},)
                return SessionResult(str(directory) if directory else None, outcome,
                                     faults, t_sim, time.perf_counter() - wall0, name,
                                     sum(cal_s))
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
            result = loop.run(duration_s=cap)
        except ExoError as e:   # the backend failed: the loop vented and re-raised
            cause = supervisor.fault.cause if supervisor.fault is not None else "backend_io"
            engine.ctx.fault_cause = cause
            engine.machine.fire("fault", reason=str(e), cause=cause)
            outcome = "fault"
            faults = tuple(engine.faults) or ({"cause": cause, "reason": str(e)},)
            return SessionResult(str(directory) if directory else None, outcome, faults,
                                 t_sim + engine.ctx.now_s, time.perf_counter() - wall0, name,
                                 sum(cal_s))
        sim_t = t_sim + result.duration_s
        if recorder is not None and banks:   # the ticks the rate limit lowered
            recorder.update_manifest(inverse=manifest_record(p, banks, engine.planner))
        if result.stopped_by == "signal":
            outcome = "interrupted"
        elif result.stopped_by == "session":
            outcome = engine.outcome
        elif result.stopped_by == "duration":
            outcome = "timeout"
        else:
            outcome = engine.outcome if engine.outcome != "running" else result.stopped_by
        faults = tuple(engine.faults)
        if supervisor.fault is not None and not faults:
            faults = ({"cause": supervisor.fault.cause, "reason": str(supervisor.fault)},)
        return SessionResult(str(directory) if directory else None, outcome, faults, sim_t,
                             time.perf_counter() - wall0, name, sum(cal_s))
    except (KeyboardInterrupt, LoopTerminated):   # outside a loop: vented (each loop's
        outcome = "interrupted"                     # exit, close())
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


class _ProgressHook:
    def __init__(self, engine, progress, rate):
        self.e, self.cb, self.every, self.k = engine, progress, max(1, int(rate / 2)), 0

    @property
    def finished(self):
        return self.e.finished

    def before(self, t, s, v):
        return self.e.before(t, s, v)

    def after(self, *a):
        self.e.after(*a)
        self.k += 1
        if self.k % self.every == 0:
            self.cb(self.e)


def sim_emg_muscles(p) -> tuple[str, ...]:
    """The simulator's EMG channels: the target muscle, then ``[recording] emg_muscles``
    (hardware records the channels its hardware file wires)."""
    return tuple(dict.fromkeys((p.target_muscle, *p.recording.emg_muscles)))


def supervisor_velocity_filter_s(device) -> float:
    """The supervisor's velocity filter (s): two periods of the position sensor (17 ms
    behind a 120 Hz tracker), at least 10 ms - enough against the sensor's steps and noise,
    short enough that a velocity peak is not read low (at 30 ms a 2.99 rad/s peak read
    2.57)."""
    return max(0.01, 2.0 / device.sensors.position.rate_Hz)


def controller_gains(p, stiction_N: float | None) -> dict:
    """The controller's parameters for protocol ``p``: as resolved from the file, with the
    dither amplitude set to a quarter of the calibrated stiction unless the file sets it
    (``dither_amplitude_N = 0`` turns it off)."""
    gains = dict(p.controller.params)
    if "dither_amplitude_N" in gains and "dither_amplitude_N" not in p.controller.gains \
            and stiction_N:
        gains["dither_amplitude_N"] = 0.25 * float(stiction_N)
    return gains


def _calibration_values(p) -> dict:
    if not p.calibration:
        return {}
    import tomllib

    try:
        data = tomllib.loads(Path(p.calibration).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"cannot read calibration file: {e}", file=p.calibration) from e
    emg = data.get("emg", {}) if isinstance(data.get("emg"), dict) else {}
    v = emg.get("mvc_V")
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                          or not 0.0 < v < math.inf):     # checked at load; changed since?
        raise ConfigError(f"must be a number of volts > 0, got {v!r}", file=p.calibration,
                          key="emg.mvc_V", value=v)
    return {"mvc_V": v}


def _subject_info(vs) -> dict | None:
    if vs is None:
        return None
    pert = vs.perturbations
    return {"name": vs.name, "seed": vs.seed, "true_model": vs.true_model,
            "perturbed": not pert.is_identity, "perturbations": repr(pert),
            "f_max_scale": dict(pert.f_max_scale),
            "moment_arm_scale": dict(pert.moment_arm_scale),
            "velocity_rad_s": vs.intent.velocity_rad_s}


def _calibration_record(p) -> dict:
    """The manifest's ``calibration`` for a session that took it from the protocol's
    calibration file: the stiction used, the file, its hash and its content then."""
    import hashlib
    import tomllib

    rec: dict = {"stiction_N": p.calibration_stiction_N, "source": "file",
                 "file": p.calibration}
    try:
        raw = Path(p.calibration).read_bytes()
        rec["file_sha256"] = hashlib.sha256(raw).hexdigest()[:16]
        rec["file_content"] = tomllib.loads(raw.decode("utf-8"))
    except (OSError, ValueError, TypeError):   # validated at load; gone since: say so
        rec["file_sha256"] = None
    return rec


def expected_duration_s(p) -> float:
    """A rough session time of protocol ``p`` (s): strokes there and back at the
    protocol's speed plus pauses, rests, dither; for duration caps and previews."""
    lo, hi = p.range_rad
    per_rep = 2 * (hi - lo) / max(p.knee_velocity_rad_s, 1e-3) + 3.0
    return sum(s.repetitions * per_rep + s.rest_s + p.dither_s + 5.0 for s in p.sets) + 10.0
