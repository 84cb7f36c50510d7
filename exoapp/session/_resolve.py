"""Resolution and cross-checks behind :mod:`exoapp.session.protocol`: files and built-in
names, the registries (backends, controllers, profiles), device limits, feasibility.

Each helper takes the protocol's :class:`~exoapp.session._tomlcheck.Reader` and raises its
one-line :class:`~exoapp.errors.ConfigError` (protocol file, dotted key, value); an error
of another loader (a device file, a profile) is carried in the message.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import warnings
from pathlib import Path
from types import MappingProxyType
from typing import Any

from exoapp.errors import ExoError
from exoapp.profile.registry import ENV_VAR as PROFILE_PATH_VAR
from exoapp.session._tomlcheck import REQUIRED, Reader, did_you_mean

_DATA = Path(__file__).resolve().parent.parent / "data"


def bare(e: ExoError) -> str:
    """The message of ``e`` without its own ``key '...'`` prefix (the caller names the
    key in the protocol)."""
    msg = str(e)
    k = getattr(e, "key", None)
    return msg.removeprefix(f"key '{k}': ") if k else msg


def _as_path(base: Path, ref: str) -> Path | None:
    """``ref`` as a file path relative to ``base`` if it looks like one, else None."""
    if ref.endswith((".toml", ".py")) or "/" in ref or "\\" in ref or ".py:" in ref:
        return (base / ref).resolve() if not Path(ref).is_absolute() else Path(ref)
    return None


def _builtin_or_file(r: Reader, key: str, base: Path, ref: str,
                     aliases: dict[str, Path]) -> Path:
    p = _as_path(base, ref)
    if p is None:
        if ref in aliases:
            return aliases[ref]
        raise r.fail(key, f"no built-in {key} of that name (built-in: "
                     f"{', '.join(sorted(aliases))}; or give a .toml file path)", ref)
    if not p.is_file():
        raise r.fail(key, f"file not found: {p}", ref)
    return p


def model(r: Reader, base: Path, ref: str | None):
    """(MuscleModel, name-or-path as run, notes)."""
    from exoapp.model.muscles import DEFAULT_MODEL, ModelWarning, builtin_models, load_model

    ref = ref or DEFAULT_MODEL
    folder = _DATA / "models"
    path = _builtin_or_file(r, "model", base, ref,
                            {n: folder / f"{n}.toml" for n in builtin_models()})
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ModelWarning)
            m = load_model(path)
    except ExoError as e:
        raise r.nested("model", e, ref) from e
    notes = [f"model: {w.message}" for w in caught]
    return m, (ref if _as_path(base, ref) is None else str(path)), notes


def subject(r: Reader, base: Path, ref: str | None):
    from exoapp.model.subject import DEFAULT_SUBJECT_FILE, builtin_subjects, load_subject

    aliases = builtin_subjects()
    path = DEFAULT_SUBJECT_FILE if ref is None else _builtin_or_file(
        r, "subject", base, ref, aliases)
    try:
        return load_subject(path), str(path)
    except ExoError as e:
        raise r.nested("subject", e, ref) from e


def device(r: Reader, base: Path, ref: str | None):
    from exoapp.model.device import DEFAULT_DEVICE_NAME, DEVICES_DIR, load_device

    ref = ref or DEFAULT_DEVICE_NAME
    aliases = {p.stem: p for p in DEVICES_DIR.glob("*.toml")}
    path = _builtin_or_file(r, "device", base, ref, aliases)
    try:
        return load_device(path), str(path)
    except ExoError as e:
        raise r.nested("device", e, ref) from e


def joints(r: Reader, data: dict) -> tuple[str, ...]:
    from exoapp.optimize.static_opt import parse_joints

    given = r.strings(data, "constrained_joints", default=("knee",))
    try:
        js = parse_joints(given)
    except ExoError as e:
        raise r.fail("constrained_joints", str(e), list(given)) from e
    if "knee" not in js:
        raise r.fail("constrained_joints", "must include 'knee' (the actuated joint)",
                     list(given))
    return js


def backend(r: Reader, name: str) -> str:
    try:
        from exoapp.io.registry import available_backends
    except ImportError:  # pragma: no cover - registry not built yet
        return name
    known = available_backends()
    if name not in known and ":" not in name:
        raise r.fail("backend", f"unknown backend ({did_you_mean(name, known)}known: "
                     f"{', '.join(known)})", name)
    return name


def profile_dirs(r: Reader, base: Path, dirs: tuple[str, ...]):
    for i, d in enumerate(dirs):
        p = (base / d).resolve()
        if not p.is_dir():
            raise r.fail(f"profile_dirs[{i}]", f"not a directory: {p}", d)
        yield str(p)


def calibration(r: Reader, base: Path, ref: str | None, dev) -> tuple[str | None, Any]:
    """(path, stiction_N or None) of the calibration file, checked against the device."""
    if ref is None:
        return None, None
    p = (base / ref).resolve()
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise r.fail("calibration", f"cannot read {p}: {e.strerror or e}", ref) from e
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise r.fail("calibration", f"{p} is not valid TOML: {e}", ref) from e
    from exoapp.control.calibration_file import CALIBRATION_KEYS, CALIBRATION_SECTIONS

    cr = Reader(str(p))
    cr.no_unknown(data, CALIBRATION_KEYS)
    measured_on = cr.string(data, "device", default=REQUIRED)
    if measured_on != dev.name:
        raise r.fail("calibration", f"{p} was measured on device '{measured_on}', not "
                     f"'{dev.name}'", ref)
    for sect in CALIBRATION_SECTIONS:
        if sect in data and not isinstance(data[sect], dict):
            raise cr.fail(sect, "must be a table", data[sect])
    if "emg" in data:           # the MVC level a hardware session normalizes the EMG by
        cr.no_unknown(data["emg"], ("mvc_V",), "emg")
        cr.number(data["emg"], "mvc_V", "emg", None, lo=0.0, lo_open=True, unit="V")
    st = data.get("stiction")
    if st is None:
        return str(p), None
    # a [stiction] table holds its result: an empty one is not "no calibration"
    return str(p), cr.number(st, "stiction_N", "stiction", REQUIRED, lo=0.0, unit="N")


#: the fastest force-loop crossover a protocol may ask for, times the loop period: the
#: sampling and the tick's compute delay (about 1.5 periods) cost ``1.5 wc T`` rad of phase,
#: 43 deg at 0.5, on top of the valves' and the chambers' own lag
MAX_CROSSOVER_X_PERIOD = 0.5


def controller(r: Reader, data: dict, device_ref: str, loop_rate_Hz: float | None = None):
    """ControllerSpec: the plugin exists, its gains are its Params fields and stable (the
    PI's root locus, and a crossover the loop rate can sample: MAX_CROSSOVER_X_PERIOD)."""
    from exoapp.control.controller import controller_class
    from exoapp.session.protocol import ControllerSpec

    t = r.table(data, "controller", required=True, allowed=("name", "gains"))
    name = r.string(t, "name", "controller", REQUIRED)
    try:
        cls = controller_class(name)
    except ExoError as e:
        raise r.fail("controller.name", str(e), name) from e
    gains = dict(r.table(t, "gains", "controller"))
    allowed = [n for n in cls.parameter_names() if n != "device"]
    r.no_unknown(gains, allowed, "controller.gains")
    kwargs = dict(gains)
    if "device" in cls.parameter_names():
        kwargs["device"] = device_ref      # automatic gains for the protocol's device
    try:
        params = cls.Params(**kwargs)
        _check_pi_gains(params, device_ref)
    except ExoError as e:
        k = getattr(e, "key", None)
        names = cls.parameter_names()
        k = k if k in names else next((n for n in names if k and n.startswith(f"{k}_")), None)
        key = f"controller.gains.{k}" if k else "controller.gains"
        raise r.fail(key, f"controller '{name}': {bare(e)}", getattr(e, "value", None)) \
            from e
    except (TypeError, ValueError) as e:
        raise r.fail("controller.gains", f"controller '{name}': {e}") from e
    if loop_rate_Hz is not None:
        _check_sampled_crossover(r, params, gains, device_ref, loop_rate_Hz)
    resolved = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)} \
        if dataclasses.is_dataclass(params) else dict(gains)
    return ControllerSpec(name, MappingProxyType(gains), MappingProxyType(resolved))


def _check_pi_gains(params, device_ref) -> None:
    """Run the root-locus check on any plugin with PI gains (kp_V_N, ki_V_Ns)."""
    kp, ki = getattr(params, "kp_V_N", None), getattr(params, "ki_V_Ns", None)
    if kp is None or ki is None:
        return
    from exoapp.control.plant import plant_estimate
    from exoapp.control.stability import check_gains

    # a plugin that gives no lag: the protocol's device's (the spool's, control/plant.py)
    tau = getattr(params, "plant_tau_s", None) or plant_estimate(device_ref).design_tau_s
    check_gains(kp, ki, tau)


def _check_sampled_crossover(r: Reader, params, gains: dict, device_ref: str,
                             rate_Hz: float) -> None:
    """The PI's crossover (Kp times the device's force-rate gain) against the loop rate."""
    kp = getattr(params, "kp_V_N", None)
    if not isinstance(kp, float) or kp <= 0:
        return
    from exoapp.control.plant import plant_estimate

    wc = kp * plant_estimate(device_ref).gain_N_Vs
    limit = MAX_CROSSOVER_X_PERIOD * rate_Hz
    if wc > limit:
        key = "kp_V_N" if "kp_V_N" in gains else "crossover_rad_s"
        raise r.fail(f"controller.gains.{key}", f"the force loop's crossover {wc:.4g} rad/s "
                     f"is too fast for loop_rate_Hz = {rate_Hz:g}: at most "
                     f"{MAX_CROSSOVER_X_PERIOD:g} x the rate, {limit:g} rad/s",
                     gains.get(key, wc))


def profile(r: Reader, key: str, ref: str, dirs: tuple[str, ...], mdl):
    from exoapp.profile.registry import check_profile_dirs, load_profile

    p = _as_path(Path(r.source).parent, ref)
    if p is None:   # looked up by name: a bad EXOAPP_PROFILE_PATH entry is the user's
        check_profile_dirs(dirs)    # environment, not this key (protocol dirs: checked)
    try:
        if p is not None:
            return load_profile(p, muscle_names=mdl.names)
        return _discovery(dirs, mdl).get(ref)
    except ExoError as e:
        raise r.nested(key, e, ref) from e


def _discovery(dirs: tuple[str, ...], mdl):
    """The profiles found by name: the protocol's folders, the environment's and the
    shipped ones (registry.py), cached per search path."""
    from exoapp.profile.registry import discover

    at = (dirs, os.environ.get(PROFILE_PATH_VAR, ""), mdl.names)
    cache = _DISCOVERY.get(at)
    if cache is None:
        cache = _DISCOVERY[at] = discover(dirs, muscle_names=mdl.names)
    return cache


def shadow_warnings(base: Path, sets, dirs: tuple[str, ...], mdl) -> list[str]:
    """One ``warning: ...`` line per profile name a set looks up whose name another profile
    has too (the first one found is used, the others are ignored): which file is used,
    which are shadowed. ``sets``: (SetSpec, its ``profile`` as written) pairs."""
    out: list[str] = []
    seen: set[str] = set()
    for s, ref in sets:
        if not isinstance(ref, str) or _as_path(base, ref) is not None or ref in seen:
            continue
        seen.add(ref)
        disc = _discovery(dirs, mdl)
        others = disc.shadowed(ref)
        if others:
            how = next((e.found_by for e in disc.entries if e.name == ref), "")
            how = {"--profile-dir": "the protocol's profile_dirs"}.get(how, how)
            out.append(f"warning: profile '{ref}' (sets[{s.index}]) is {s.profile_origin}"
                       f"{f' ({how})' if how else ''}; it shadows {', '.join(others)} of the "
                       f"same name (the first found is used)")
    return out


_DISCOVERY: dict = {}


def reset_discovery_cache() -> None:
    """Forget discovered profiles (after profile files changed)."""
    _DISCOVERY.clear()


#: the floor of the default knee velocity limit (rad/s; docs/protocols.md "The velocity limit")
MIN_DEFAULT_KNEE_VELOCITY_RAD_S = 3.0


def default_knee_velocity_limit(fastest_rad_s: float) -> float:
    """The supervisor's knee velocity limit when ``[limits]`` does not set it: twice the
    fastest set, at least :data:`MIN_DEFAULT_KNEE_VELOCITY_RAD_S`. It is a runaway check,
    not a speed check: the unloaded phases move the leg at up to ~1 rad/s, a person
    extends at up to 3 rad/s when a load drops, and the velocity read from a 120 Hz
    tracker scatters by +-0.5 rad/s; twice a slow set (0.7-1.2 rad/s) faulted on those."""
    return max(MIN_DEFAULT_KNEE_VELOCITY_RAD_S, 2.0 * fastest_rad_s)


def limits(r: Reader, data: dict, dev, fastest_rad_s: float):
    from exoapp.session.protocol import LimitsSpec

    t = r.table(data, "limits", allowed=("max_force_N", "max_pressure_Pa",
                                         "max_knee_velocity_rad_s", "sensor_stale_s",
                                         "force_mismatch_N", "force_mismatch_s"))
    dl, sup = dev.limits, dev.supply
    f = r.number(t, "max_force_N", "limits", dl.max_force_N, lo=0.0, lo_open=True, unit="N")
    if f > dl.max_force_N:
        raise r.fail("limits.max_force_N", f"beyond device '{dev.name}' limit "
                     f"{dl.max_force_N:g} N", f)
    p = r.number(t, "max_pressure_Pa", "limits", dl.max_pressure_Pa, lo=0.0, lo_open=True,
                 unit="Pa")
    if p > dl.max_pressure_Pa:
        raise r.fail("limits.max_pressure_Pa", f"beyond device '{dev.name}' limit "
                     f"{dl.max_pressure_Pa:g} Pa (absolute)", p)
    if p < sup.pressure_Pa:
        hint = " (pressures are absolute: add 101325 Pa)" if p + sup.atmosphere_Pa >= \
            sup.pressure_Pa else ""
        raise r.fail("limits.max_pressure_Pa", f"below the supply {sup.pressure_Pa:g} Pa: "
                     f"every chamber fill would trip the supervisor{hint}", p)
    v = r.number(t, "max_knee_velocity_rad_s", "limits", default_knee_velocity_limit(
        fastest_rad_s), lo=0.0, lo_open=True, hi=4 * math.pi, unit="rad/s",
        hint_hi="looks like deg/s: give rad/s (180 deg/s = 3.14 rad/s)")
    if v < fastest_rad_s:
        raise r.fail("limits.max_knee_velocity_rad_s", f"below the fastest set's intended "
                     f"{fastest_rad_s:.4g} rad/s", v)
    from exoapp.control.safety import FORCE_MISMATCH_S, SENSOR_STALE_S, SafetyLimits

    stale = r.number(t, "sensor_stale_s", "limits", SENSOR_STALE_S, lo=0.0, lo_open=True, hi=0.05,
                     unit="s", hint_hi="beyond 50 ms a dead sensor goes unnoticed too "
                                       "long (ms? 5 ms = 0.005 s)")
    # the load cell against the pressures (control/force_check.py): a rig's commissioning
    # may widen the device's bound (its sensors' data sheets), never beyond its force limit
    mis = r.number(t, "force_mismatch_N", "limits",
                   SafetyLimits.for_device(dev).force_mismatch_N, lo=0.0, lo_open=True,
                   hi=dl.max_force_N, unit="N")
    mis_s = r.number(t, "force_mismatch_s", "limits", FORCE_MISMATCH_S, lo=0.001,
                     hi=0.1, unit="s",
                     hint_hi="a dead load cell unseen that long lets the force run away "
                             "(ms? 10 ms = 0.01 s)")
    return LimitsSpec(f, p, v, stale, mis, mis_s)


def recording(r: Reader, data: dict, mdl, muscle: str):
    from exoapp.session.protocol import RecordingSpec

    t = r.table(data, "recording", allowed=("enabled", "directory", "flush_interval_s",
                                            "emg_muscles"))
    emg = r.strings(t, "emg_muscles", "recording", (muscle,))
    for m in emg:
        if m not in mdl.names:
            raise r.fail("recording.emg_muscles", f"'{m}' is not a muscle of model "
                         f"'{mdl.name}'", list(emg))
    return RecordingSpec(
        enabled=r.boolean(t, "enabled", "recording", True),
        directory=r.string(t, "directory", "recording", "sessions"),
        # at most 0.1 s: a kill -9 loses at most the last flush interval (the writer
        # polls every quarter of it)
        flush_interval_s=r.number(t, "flush_interval_s", "recording", 0.1, lo=0.0,
                                  lo_open=True, hi=0.1, unit="s"),
        emg_muscles=tuple(emg))


def feasibility(r: Reader, sets, mdl, subj, dev, lim, joint_set) -> None:
    """Every set's profile (with its parameters) passes check_profile on this model,
    subject and device, the device capped at the protocol's force limit, in the posture
    the session runs in (seated: :data:`exoapp.model.leg.SEATED_HIP_RAD`, ankle 0)."""
    from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD
    from exoapp.profile.check import check_profile

    if lim.max_force_N < dev.limits.max_force_N:
        dev = dataclasses.replace(dev, limits=dataclasses.replace(
            dev.limits, max_force_N=lim.max_force_N))
    done: dict = {}
    for s in sets:
        k = (s.profile, tuple(sorted(s.parameters.items())))
        if k not in done:
            done[k] = check_profile(s.profile_impl, model=mdl, subject=subj, device=dev,
                                    params=dict(s.parameters), constrained_joints=joint_set,
                                    hip_rad=SEATED_HIP_RAD, ankle_rad=SEATED_ANKLE_RAD)
        rep = done[k]
        if not rep.ok:
            # the muscle's f_max, the profile's own error or the device: the summary says
            raise r.fail(f"sets[{s.index}].profile", f"not feasible (model {rep.model}, "
                         f"device '{dev.name}', force limit {lim.max_force_N:g} N): "
                         f"{rep.summary()}", s.profile)


#: what a session sets on the simulator itself, and the protocol key (or option) to use
_SIM_SET_BY_SESSION = {"device": "the protocol's 'device' key",
                       "subject": "the protocol's 'subject' key",
                       "seed": "exoapp run --seed"}
_SIM_PLANT_SET_BY_SESSION = {"seed": "exoapp run --seed",
                             "control_period_s": "the protocol's 'loop_rate_Hz'",
                             "emg_muscles": "[recording] emg_muscles"}


def sim_options(r: Reader, options) -> None:
    """A sim protocol's ``[backend_options]`` checked as the simulator will check them
    (``run`` would refuse them after the protocol had been accepted, the console only
    when its session started); what the session sets itself may not be given (it was
    silently replaced)."""
    from exoapp.errors import ConfigError
    from exoapp.io.sim_backend import SimBackend

    for k, instead in _SIM_SET_BY_SESSION.items():
        if k in options:
            raise r.fail(f"backend_options.{k}", f"the session sets it: use {instead}",
                         options[k])
    plant = options.get("plant")
    if isinstance(plant, dict):
        for k, instead in _SIM_PLANT_SET_BY_SESSION.items():
            if k in plant:
                raise r.fail(f"backend_options.plant.{k}",
                             f"the session sets it: use {instead}", plant[k])
    try:
        SimBackend().check_config(dict(options))
    except ConfigError as e:
        key = getattr(e, "key", "") or ""
        head, _, rest = key.partition(".")
        new = {"backend": f"backend_options.{rest}",
               "sim": ("backend_options.mechanics" if rest == "mechanics"
                       else f"backend_options.plant.{rest}")}.get(head, "backend_options")
        msg = str(e).removeprefix(f"key '{key}': ")
        if msg.startswith("unknown sim backend option"):
            msg = "unknown sim backend option (a protocol may set: mechanics, plant)"
        raise r.fail(new, msg, e.value) from e
