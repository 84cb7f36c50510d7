"""What a session is assembled from, before its loop runs: the backend (with the virtual
subject on the simulator), the EMG envelopes and their MVC level, the safety supervisor,
the session directory and its manifest; and the protocol-derived values the runner, the
console and the previews share (controller gains, expected duration, the simulator's EMG
channels). :func:`exoapp.session.run.run_session` is the one caller that builds a session
from these.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import re
from pathlib import Path

from exoapp.errors import ConfigError

__all__ = ["build_subject", "open_session_backend", "emg_processors", "check_target_emg",
           "no_mvc_error", "session_supervisor",
           "open_recorder", "session_dir_pattern", "slug", "sim_emg_muscles",
           "supervisor_velocity_filter_s", "controller_gains", "calibration_values",
           "calibration_record", "expected_duration_s", "STAMP_FORMAT"]

#: the time at the start of a session (and batch) directory's name
STAMP_FORMAT = "%Y%m%d-%H%M%S"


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


def open_session_backend(p, subject, seed: int, device, posture):
    """(backend, virtual subject or None): the protocol's backend opened with its options;
    on the simulator (or the CAN emulator) with the virtual subject ``subject`` (default
    the protocol's), the EMG channels, the start posture and the loop's period."""
    from exoapp.io.registry import open_backend

    config = dict(p.backend_options)
    emulated = p.backend == "can" and bool(config.get("emulator"))
    if p.backend != "sim" and not emulated:
        backend = open_backend(p.backend, config)
        rig = getattr(backend, "rig", None)
        try:
            check_hardware_device(p, device, getattr(rig, "device_file", None),
                                  getattr(rig, "file", None))
        except BaseException:
            backend.close()
            raise
        return backend, None
    vsubj = build_subject(p, subject)
    plant = dict((config.pop("plant", {}) if p.backend == "sim" else config.get("plant", {}))
                 or {})
    plant.setdefault("emg_muscles", sim_emg_muscles(p))
    plant.setdefault("posture_rad", (posture[0], p.range_rad[0], posture[1]))
    plant.setdefault("control_period_s", 1.0 / float(p.loop_rate_Hz))
    if emulated:
        from exoapp.session.emulated import open_emulated_can

        return open_emulated_can(device, vsubj, plant, seed, p.loop_rate_Hz, config), vsubj
    config.update(device=device, subject=vsubj, seed=int(seed), plant=plant)
    config.setdefault("mechanics", "knee")
    return open_backend(p.backend, config), vsubj


def check_hardware_device(p, device, hw_device: str | None, hw_file) -> None:
    """A hardware file that names the device it drives (``device = "thesis_rig"``) must
    drive the protocol's: the limits, linkage and stroke are the protocol device's, so a
    3000 N limit on a 222 N load cell could never trip (ConfigError naming both files)."""
    if not hw_device:
        return
    from exoapp.model.device import load_device

    try:
        theirs = load_device(hw_device).name
    except ConfigError as e:
        raise ConfigError(f"device {hw_device!r}: {e}", file=hw_file, key="device",
                          value=hw_device) from e
    if theirs != device.name:
        raise ConfigError(f"device '{device.name}' is not the one the backend's hardware file "
                          f"{hw_file} drives ({hw_device!r}, its key 'device'): give this "
                          f"protocol that device, or a hardware file for {device.name}",
                          file=p.source, key="device", value=p.device)


def emg_processors(p, backend, rate_Hz: float) -> dict:
    """An envelope processor per EMG channel of ``backend``, normalised to the MVC level of
    the calibration file, else (simulator) the virtual subject's; hardware without one is
    refused (ConfigError naming the protocol's ``calibration``)."""
    from exoapp.sim.emg import EnvelopeProcessor, mvc_reference_V

    check_target_emg(p, backend.emg_muscles)
    procs = {m: EnvelopeProcessor(rate_Hz) for m in backend.emg_muscles}
    cal = calibration_values(p)
    if cal.get("mvc_V"):
        mvc = float(cal["mvc_V"])
    elif getattr(backend, "plant", None) is not None and backend.plant.subject is not None:
        mvc = mvc_reference_V(backend.plant.subject.emg, rate_Hz)
    else:
        raise no_mvc_error(p)
    for pr in procs.values():
        pr.mvc_V = mvc
    return procs


def check_target_emg(p, channels) -> None:
    """The backend's EMG ``channels`` include the protocol's target muscle (else a
    ConfigError naming ``target_muscle``)."""
    if p.target_muscle not in channels:
        raise ConfigError(f"backend '{p.backend}' has no EMG channel for the target muscle "
                          f"'{p.target_muscle}' (has: {', '.join(channels) or 'none'})",
                          file=p.source, key="target_muscle", value=p.target_muscle)


def no_mvc_error(p) -> ConfigError:
    """Hardware without an MVC level to normalise the EMG by (names ``calibration``)."""
    return ConfigError("no EMG MVC level for hardware: run an MVC trial and put "
                       "[emg] mvc_V in the calibration file", file=p.source,
                       key="calibration", value=p.calibration)


def session_supervisor(p, device):
    """The safety supervisor for protocol ``p`` on ``device`` (session time base)."""
    from exoapp.control.safety import SafetyLimits, SafetySupervisor

    # the pressure limit may equal the supply; the transmitter's noise and resolution must
    # not trip it, so the supervisor allows 1 % of the transmitter's range above it
    p_margin = 0.01 * device.sensors.pressure.range_Pa_gauge
    limits = SafetyLimits.for_running(device, p.loop_rate_Hz, p.limits.sensor_stale_s,
                                      max_force_N=p.limits.max_force_N,
                                      max_pressure_Pa=p.limits.max_pressure_Pa + p_margin,
                                      max_knee_velocity_rad_s=p.limits.max_knee_velocity_rad_s,
                                      velocity_filter_s=supervisor_velocity_filter_s(device),
                                      force_mismatch_s=p.limits.force_mismatch_s,
                                      **({} if p.limits.force_mismatch_N is None else
                                         {"force_mismatch_N": p.limits.force_mismatch_N}))
    return SafetySupervisor(limits, linkage=device.linkage, time_base="session")


def slug(text: str) -> str:
    """``text`` as a piece of a folder name (letters, digits, '_', '.', '-')."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "session"


def session_dir_pattern(subject_name: str, seed: int) -> re.Pattern:
    """What the name of a session directory of this subject and seed ends with
    (``<stamp>_<protocol>_<subject>_s<seed>[_<n>]``, as :func:`open_recorder` names it)."""
    return re.compile(rf"_{re.escape(slug(subject_name))}_s{int(seed)}(_\d+)?$")


def open_recorder(p, base: Path, name: str, seed: int, *, realtime: bool, model, device,
                  body, vsubj, procs: dict, banks, posture, emg_muscles,
                  stamp: str | None = None):
    """(recorder, directory): a new session directory under ``base`` (never an existing
    one) with the manifest of what the session is run with; its name starts with ``stamp``
    (default: now, YYYYmmdd-HHMMSS)."""
    from exoapp.model.device import device_hash
    from exoapp.optimize.bank import digest_of
    from exoapp.session._bank import manifest_record
    from exoapp.session.columns import session_columns
    from exoapp.session.protocol import protocol_to_dict
    from exoapp.session.recorder import Recorder

    stamp = stamp or _dt.datetime.now().strftime(STAMP_FORMAT)
    directory = base / f"{stamp}_{slug(p.name)}_{slug(name)}_s{seed}"
    n = 1
    while directory.exists():
        n += 1
        directory = base / f"{stamp}_{slug(p.name)}_{slug(name)}_s{seed}_{n}"
    manifest = {
        "protocol": protocol_to_dict(p), "target_muscle": p.target_muscle,
        "posture": {"hip_rad": posture[0], "ankle_rad": posture[1]},
        "sets": [{"index": s.index + 1, "profile": s.profile, "mode": s.mode.name.lower(),
                  "label": s.label, "label_given": s.label_given,
                  "repetitions": s.repetitions,
                  "parameters": dict(s.parameters)} for s in p.sets],
        "hashes": {"model": model.digest, "device": device_hash(device),
                   "subject": digest_of(body.to_dict()), "protocol": p.digest},
        "backend": p.backend, "seed": int(seed), "subject": _subject_info(vsubj),
        "emg_mvc_V": {m: pr.mvc_V for m, pr in procs.items()},
        "loop_rate_Hz": float(p.loop_rate_Hz), "realtime": bool(realtime),
        "inverse": manifest_record(p, banks),
    }
    cols = session_columns(model.names, tuple(emg_muscles))
    # lockstep has no real time to keep: it waits for a slow writer, and only a write
    # stuck for 30 s (a hung disk, not a writer starved of the GIL by a busy simulation)
    # is an alarm
    recorder = Recorder(directory, cols, manifest,
                        flush_interval_s=p.recording.flush_interval_s,
                        wait_when_behind=not realtime,
                        stall_timeout_s=None if realtime else 30.0)
    return recorder, directory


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


def calibration_values(p) -> dict:
    """``{"mvc_V": ...}`` from the protocol's calibration file (``{}`` without one)."""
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


def calibration_record(p) -> dict:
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
