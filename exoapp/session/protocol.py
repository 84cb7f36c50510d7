"""Session protocol files (TOML): what one session runs, validated before anything moves.

Schema (SI units in the key names; unknown keys are errors; ``*`` = required)::

    name* = "thesis_table4"             description = "..."
    subject = "thesis"        # subject file (relative to this file) or built-in name
    model = "thesis"          # muscle model file or built-in name (exoapp model list)
    device = "sim_rig"        # device file or built-in name (sim_rig, thesis_rig)
    calibration = "cal.toml"  # optional: exoapp.control.calibration.write_calibration file
    backend* = "sim"          # a name of exoapp.io.registry (sim, nidaq, can, ...)
    target_muscle* = "rectus_femoris"
    constrained_joints = ["knee"]       # static-optimization rows (must include the knee)
    range_rad* = [-1.5707963267948966, -0.7853981633974483]  # knee [low, high]
    knee_velocity_rad_s* = 0.35         # intended speed: virtual subject, velocity limit
    loop_rate_Hz = 1000                 # 100 .. 5000
    inverse_method = "exact"            # "exact" | "bank" (the thesis' force bank)
    [bank]         velocities_rad_s, lookup = "nearest" | "interp" (bank only; session/_bank.py)
    profile_dirs = ["my_profiles"]      # extra profile directories (relative to this file)
    [backend_options]     # passed to the backend's configure() (it checks its own keys)
    [controller]*  name* = "pi"  [controller.gains]  (the plugin's Params fields)
    [emg]*         threshold_frac_mvc* = 0.10  hold_s* = 0.5
    [timing]*      rest_s* = 120.0  dither_s = 1.0  rest_action = "zero_force" | "hold"
    [limits]       max_force_N, max_pressure_Pa (absolute), max_knee_velocity_rad_s
    [recording]    enabled = true  directory = "sessions"  flush_interval_s = 0.1
                   emg_muscles = [target_muscle]
    [[sets]]*      profile* (registry name, or file relative to this file), mode* =
                   "direct" | "indirect", repetitions (default: the profile's), label,
                   [sets.parameters] (the profile's declared parameters), per-set
                   overrides: rest_s, knee_velocity_rad_s, range_rad, threshold_frac_mvc,
                   indirect_reference_rad (indirect only; default: mid-range)

EMG threshold unit: a **fraction of MVC** (0 < threshold_frac_mvc <= 1), the unit of
:class:`exoapp.sim.emg.EnvelopeProcessor`'s normalised envelope; ``threshold_pct_mvc`` is
rejected with a hint, and so is a fraction above 1. Indirect mode (thesis Sec. 7.1) holds the
knee muscle torque constant at the value that gives the profile's force at
``indirect_reference_rad``. ``rest_s`` is the rest *after* each set. ``[limits]`` default
to the device's and may only be lower: force <= ``limits.max_force_N``, pressure <= its
``max_pressure_Pa`` (and >= the supply, else every fill would trip the supervisor); the
velocity limit defaults to twice the fastest set, at least 3 rad/s
(:func:`exoapp.session._resolve.default_knee_velocity_limit`). Ranges of motion must lie in
the model's and the device's knee range and in the profile's own range of motion; set
velocities at or below the profile's ``max_velocity_rad_s``. With ``check_feasibility``
each set's profile also passes :func:`exoapp.profile.check.check_profile` on this model,
subject and device (with the protocol's force limit) at the session's seated posture.
Every error is one line naming the file, the dotted key
(``sets[2].parameters.base_N``) and the value.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from exoapp.errors import ConfigError
from exoapp.session import _bank
from exoapp.session._tomlcheck import REQUIRED, Reader
from exoapp.session.codes import Mode
from exoapp.shipped import shipped_dir
from exoapp.session.protocol_spec import (ControllerSpec, EmgSpec, LimitsSpec, Protocol,
                                          RecordingSpec, SetSpec, default_label,
                                          protocol_to_dict)

__all__ = ["SetSpec", "EmgSpec", "ControllerSpec", "LimitsSpec", "RecordingSpec", "Protocol",
           "load_protocol", "protocol_from_dict", "protocol_to_dict", "PROTOCOLS_DIR",
           "backend_option_error"]

#: the shipped protocols (top of the checkout, like ``profiles/``; a wheel's installed copy)
PROTOCOLS_DIR = shipped_dir("protocols")
_TOP = ("name", "description", "subject", "model", "device", "calibration", "backend",
        "backend_options", "target_muscle", "constrained_joints", "range_rad",
        "knee_velocity_rad_s", "loop_rate_Hz", "inverse_method", "profile_dirs", "controller",
        "emg", "timing", "limits", "recording", "sets", "bank")
#: the longest rest between sets (s): rests are 30 s to a few minutes; 1000 was 1 s in ms
MAX_REST_S = 900.0
_REST_HINT = "looks like ms: give seconds (2 min = 120)"
_SET = ("profile", "label", "mode", "repetitions", "parameters", "rest_s",
        "knee_velocity_rad_s", "range_rad", "threshold_frac_mvc", "indirect_reference_rad")
_DEG_HINT = "looks like deg/s: give rad/s (45 deg/s = 0.785 rad/s)"
_TOL = 1e-6


def load_protocol(path: str | Path, *, check_feasibility: bool = True) -> Protocol:
    """Read and validate a protocol file; a bare name (``quick_demo``) that is not a file
    loads the shipped ``protocols/<name>.toml``."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.parent == Path("."):
        if (PROTOCOLS_DIR / f"{p.name}.toml").is_file():
            p = PROTOCOLS_DIR / f"{p.name}.toml"
    try:
        raw = p.read_bytes()
    except OSError as e:
        shipped = sorted(x.stem for x in PROTOCOLS_DIR.glob("*.toml"))
        raise ConfigError(f"cannot read protocol file: {e.strerror or e} (shipped "
                          f"protocols: {', '.join(shipped) or 'none'})", file=str(p)) from e
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"invalid TOML: {e}", file=str(p)) from e
    return protocol_from_dict(data, source=str(p.resolve()),
                              digest=hashlib.sha256(raw).hexdigest()[:16],
                              check_feasibility=check_feasibility)


def backend_option_error(e: BaseException, p: Protocol) -> BaseException:
    """``e`` as the protocol's user should read it: a backend (or the simulator) checks the
    options the protocol's ``[backend_options]`` passed it and names them by its own keys
    (``backend.X``, and ``sim.X`` for a plant option) - keys that exist nowhere for the
    user. One of those, about an option the protocol gave, becomes the same error naming
    the protocol file and its key ``backend_options.X`` (``backend_options.plant.X``).
    Anything else is returned unchanged."""
    key = getattr(e, "key", None)
    if not isinstance(e, ConfigError) or not isinstance(key, str) or e.file:
        return e
    opts = p.backend_options
    plant = opts.get("plant") if isinstance(opts.get("plant"), Mapping) else {}
    head, _, rest = key.partition(".")
    if head == "backend" and rest.split(".")[0] in opts:
        new = f"backend_options.{rest}"
    elif head == "sim" and rest == "mechanics" and "mechanics" in opts:
        new = "backend_options.mechanics"
    elif head == "sim" and rest in plant:
        new = f"backend_options.plant.{rest}"
    else:
        return e
    msg = str(e).removeprefix(f"key '{key}': ")
    shown = "" if e.value is None or repr(e.value) in msg else f" (value {e.value!r})"
    return ConfigError(f"{msg}{shown}", file=p.source, key=new, value=e.value)


def protocol_from_dict(data: dict[str, Any], source: str = "<protocol>", digest: str = "",
                       *, check_feasibility: bool = True) -> Protocol:
    """Validate a TOML-shaped dict; relative paths are resolved against ``source``'s
    directory (the current one for ``"<protocol>"``)."""
    from exoapp.session import _resolve as R

    r = Reader(source)
    base = Path(source).parent if source != "<protocol>" else Path.cwd()
    if not data:
        raise r.fail(None, "empty protocol: the file defines nothing (only blank lines or "
                     "comments); a protocol needs name, backend, target_muscle, range_rad, "
                     "knee_velocity_rad_s, [controller], [emg], [timing] and [[sets]] "
                     "(docs/protocols.md)")
    r.no_unknown(data, _TOP)
    name = r.string(data, "name", default=REQUIRED)
    if any(c in name for c in "/\\") or ".." in name or name.startswith(".") \
            or not name.isprintable():
        raise r.fail("name", "names the session folders: letters, digits, spaces, '_', '-' "
                     "and '.', no '/', '\\', '..' or a leading '.'", name)
    description = r.string(data, "description", default="")
    model, model_ref, notes = R.model(r, base, r.string(data, "model", default=None))
    subject, subject_ref = R.subject(r, base, r.string(data, "subject", default=None))
    device, device_ref = R.device(r, base, r.string(data, "device", default=None))
    muscle = r.string(data, "target_muscle", default=REQUIRED)
    if muscle not in model.names:
        raise r.fail("target_muscle", f"not a muscle of model '{model.name}' (known: "
                     f"{', '.join(model.names)})", muscle)
    joints = R.joints(r, data)
    rng = _range(r, data, "", model, device, REQUIRED)
    vel = r.number(data, "knee_velocity_rad_s", default=REQUIRED, lo=0.0, lo_open=True,
                   hi=2 * math.pi, unit="rad/s", hint_hi=_DEG_HINT)
    rate = r.number(data, "loop_rate_Hz", default=1000.0, lo=100.0, hi=5000.0, unit="Hz")
    inverse = r.string(data, "inverse_method", default="exact", choices=("exact", "bank"))
    backend = R.backend(r, r.string(data, "backend", default=REQUIRED))
    backend_options = MappingProxyType(dict(r.table(data, "backend_options")))
    if backend == "sim":
        R.sim_options(r, backend_options)
    emg_t = r.table(data, "emg", required=True, allowed=("threshold_frac_mvc", "hold_s"))
    emg = EmgSpec(_threshold(r, emg_t, "emg", REQUIRED),
                  r.number(emg_t, "hold_s", "emg", REQUIRED, lo=0.0, hi=60.0, unit="s"))
    tim = r.table(data, "timing", required=True, allowed=("rest_s", "dither_s",
                                                          "rest_action"))
    rest = r.number(tim, "rest_s", "timing", REQUIRED, lo=0.0, hi=MAX_REST_S, unit="s",
                    hint_hi=_REST_HINT)
    dither = r.number(tim, "dither_s", "timing", 1.0, lo=0.0, hi=60.0, unit="s")
    rest_action = r.string(tim, "rest_action", "timing", "zero_force",
                           choices=("zero_force", "hold"))
    dirs = tuple(R.profile_dirs(r, base, r.strings(data, "profile_dirs", default=())))
    cal_path, stiction = R.calibration(r, base, r.string(data, "calibration", default=None),
                                       device)
    controller = R.controller(r, data, device_ref, rate)
    sets = tuple(_set(r, t, i, R, dirs, model, device, muscle, rng, vel, emg, rest)
                 for i, t in enumerate(_set_tables(r, data)))
    notes += R.shadow_warnings(base, [(s, t.get("profile")) for s, t in
                                      zip(sets, _set_tables(r, data))], dirs, model)
    limits = R.limits(r, data, device, max(s.knee_velocity_rad_s for s in sets))
    if stiction is not None and stiction > limits.max_force_N:
        raise r.fail("calibration", f"stiction {stiction:g} N in {cal_path} exceeds "
                     f"limits.max_force_N = {limits.max_force_N:g} N", stiction)
    recording = R.recording(r, data, model, muscle)
    bank = _bank.check(r, data, inverse, sets, limits, joints)
    if check_feasibility:
        R.feasibility(r, sets, model, subject, device, limits, joints)
    return Protocol(
        source=source, digest=digest, name=name, description=description,
        subject=subject_ref, model=model_ref, device=device_ref, device_name=device.name,
        calibration=cal_path, calibration_stiction_N=stiction, backend=backend,
        backend_options=backend_options, target_muscle=muscle, constrained_joints=joints,
        range_rad=rng, knee_velocity_rad_s=vel, loop_rate_Hz=rate, inverse_method=inverse,
        profile_dirs=dirs, controller=controller, emg=emg, dither_s=dither, rest_s=rest,
        rest_action=rest_action, limits=limits, recording=recording, sets=sets,
        notes=tuple(notes), bank=bank)


def _threshold(r: Reader, t: dict, prefix: str, default: Any) -> Any:
    return r.number(t, "threshold_frac_mvc", prefix, default, lo=0.0, lo_open=True, hi=1.0,
                    hint_hi="a fraction of MVC is expected: 10 % is 0.10")


def _range(r: Reader, t: dict, prefix: str, model, device, default: Any) -> Any:
    key = r.join(prefix, "range_rad")
    rng = r.pair(t, "range_rad", prefix, default, unit="rad")
    if rng is None:
        return None
    if max(abs(rng[0]), abs(rng[1])) > 2 * math.pi:
        raise r.fail(key, "looks like degrees: give radians (-90 deg = -1.5708 rad)",
                     list(rng))
    mlo, mhi = model.joint_ranges_rad["knee"]
    if rng[0] < mlo - _TOL or rng[1] > mhi + _TOL:
        raise r.fail(key, f"outside the knee range [{mlo:.4g}, {mhi:.4g}] rad of model "
                     f"'{model.name}'", list(rng))
    dlo, dhi = device.limits.knee_min_rad, device.limits.knee_max_rad
    if rng[0] < dlo - _TOL or rng[1] > dhi + _TOL:
        raise r.fail(key, f"beyond device '{device.name}' knee range [{dlo:.4g}, "
                     f"{dhi:.4g}] rad", list(rng))
    return rng


def _set_tables(r: Reader, data: dict) -> list[dict]:
    sets = data.get("sets")
    if sets is None:
        raise r.fail("sets", "missing: give at least one [[sets]] table")
    if not isinstance(sets, list) or not sets or not all(isinstance(t, dict) for t in sets):
        raise r.fail("sets", "must be a non-empty list of [[sets]] tables", sets)
    if len(sets) > 100:
        raise r.fail("sets", f"{len(sets)} sets: at most 100", len(sets))
    return sets


def _set(r: Reader, t: dict, i: int, R, dirs, model, device, muscle: str, rng, vel, emg,
         rest) -> SetSpec:
    from exoapp.errors import ProfileError

    pre = f"sets[{i}]"
    r.no_unknown(t, _SET, pre)
    ref = r.string(t, "profile", pre, REQUIRED)
    prof = R.profile(r, f"{pre}.profile", ref, dirs, model)
    if tuple(prof.muscles) != (muscle,):
        raise r.fail(f"{pre}.profile", f"profile targets {', '.join(prof.muscles)}, not the "
                     f"protocol's target_muscle '{muscle}'", ref)
    # exactly as written: Mode.parse would also take "Direct " (it reads recordings)
    mode = Mode.parse(r.string(t, "mode", pre, REQUIRED, choices=("direct", "indirect")))
    reps = r.integer(t, "repetitions", pre, prof.repetitions, lo=1, hi=1000)
    ptab = r.table(t, "parameters", pre)
    declared = {p.name: p for p in prof.params}
    for k, v in ptab.items():
        key = f"{pre}.parameters.{k}"
        if k not in declared:
            raise r.fail(key, f"profile '{prof.name}' declares no parameter '{k}' "
                         f"(declared: {', '.join(declared) or 'none'})", v)
        try:
            declared[k].validate(v)
        except ProfileError as e:
            raise r.fail(key, str(e), v) from None
    params = MappingProxyType(dict(prof.param_values(ptab)))
    srng = _range(r, t, pre, model, device, rng)
    plo, phi = prof.rom_rad
    if srng[0] < plo - _TOL or srng[1] > phi + _TOL:
        where = f"{pre}.range_rad" if "range_rad" in t else "range_rad"
        raise r.fail(where, f"outside profile '{prof.name}' range of motion [{plo:.4g}, "
                     f"{phi:.4g}] rad", list(srng))
    svel = r.number(t, "knee_velocity_rad_s", pre, vel, lo=0.0, lo_open=True,
                    hi=2 * math.pi, unit="rad/s", hint_hi=_DEG_HINT)
    if svel > prof.max_velocity_rad_s + 1e-9:
        where = f"{pre}.knee_velocity_rad_s" if "knee_velocity_rad_s" in t else \
            "knee_velocity_rad_s"
        raise r.fail(where, f"faster than profile '{prof.name}' allows "
                     f"({prof.max_velocity_rad_s:.4g} rad/s)", svel)
    ref_knee = r.number(t, "indirect_reference_rad", pre, None)
    if ref_knee is not None and mode is not Mode.INDIRECT:
        raise r.fail(f"{pre}.indirect_reference_rad", "only for mode = 'indirect'", ref_knee)
    if mode is Mode.INDIRECT:
        if ref_knee is None:
            ref_knee = srng[0]   # "the value the direct method starts from" (Sec. 9.1)
        elif not srng[0] - _TOL <= ref_knee <= srng[1] + _TOL:
            deg = math.radians(ref_knee)
            hint = f" ({ref_knee:g} looks like degrees: {ref_knee:g} deg = {deg:.4g} rad)" \
                if abs(ref_knee) > 2 * math.pi and srng[0] <= deg <= srng[1] else ""
            raise r.fail(f"{pre}.indirect_reference_rad", f"outside the set's range "
                         f"[{srng[0]:.4g}, {srng[1]:.4g}] rad{hint}", ref_knee)
    return SetSpec(
        index=i, profile=prof.name, profile_origin=str(prof.origin),
        profile_sha256=prof.source_sha256,
        label=r.string(t, "label", pre, default_label(i + 1, prof.name, mode.name.lower())),
        label_given="label" in t,
        mode=mode, repetitions=reps, parameters=params,
        rest_s=r.number(t, "rest_s", pre, rest, lo=0.0, hi=MAX_REST_S, unit="s",
                        hint_hi=_REST_HINT),
        knee_velocity_rad_s=svel, range_rad=srng,
        threshold_frac_mvc=_threshold(r, t, pre, emg.threshold_frac_mvc),
        indirect_reference_rad=ref_knee, profile_impl=prof)
