"""``exoapp profile list|show|check|preview|new``: muscle-profile plugins (docs/profiles.md)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from exoapp.cli._common import (add_body_args, add_device_arg, bounded_float, bounded_int,
                                check_output_file, finite_float, print_json)
from exoapp.errors import InputError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD

_TOML_TEMPLATE = '''\
# Muscle profile "{name}" for exoapp -- the guide is docs/profiles.md.
# Units are SI (N, rad, s) unless a key says otherwise (_deg = degrees).
# Try it:  exoapp profile check {path}    exoapp profile preview {path} --plot {name}.png

[profile]
name = "{name}"
title = "{name}: {muscle} from base_N rising by rise_N"
description = """
What this profile is for, who wrote it, and the reference it follows.
"""
muscle = "{muscle}"          # the target muscle (see: exoapp model show)
rom_deg = [-90, -45]         # knee range of motion: 0 = straight leg, -90 = bent 90 deg
max_velocity_deg_s = 45      # fastest knee motion the check tests, both directions
repetitions = 10             # per set
sets = 1

# Tunable parameters: unit (SI), allowed range and default. Use them by name below.
[parameters.base_N]
unit = "N"
range = [0, 600]
default = 200
description = "force at the start of the range of motion"

[parameters.rise_N]
unit = "N"
range = [0, 300]
default = 100
description = "extra force at the end of the range of motion"

[force]
# The desired muscle force in N. Variables: knee (rad), knee_deg, knee_vel (rad/s, > 0
# while extending), speed, direction (+1 extending, -1 flexing, 0 still), t (s since the
# repetition started), rep and set (from 0), s (0 -> 1 across rom_deg), your parameters,
# and pi. Functions: min max clip abs sqrt exp log sin cos tan smoothstep ...
# "A if CONDITION else B" chooses. A table of points instead (or as `table` in a formula):
#   knee_deg = [-90, -67.5, -45]
#   force_N  = [200, 250, 300]
formula = "base_N + rise_N * s"
'''

_PY_TEMPLATE = '''\
"""Muscle profile "{name}" for exoapp (a Python profile) -- the guide is docs/profiles.md.

Put this file in profiles/ (or a directory of EXOAPP_PROFILE_PATH, or --profile-dir).
A profile gets a frozen ProfileState and its parameter values, and returns the desired
force of its target muscle in N. It must not touch the hardware, files or the network.
"""

import math

from exoapp.profile.api import Profile, ProfileParam


class {cls}(Profile):
    name = "{name}"
    title = "{name}: {muscle} from base_N rising by rise_N"
    description = "What this profile is for, who wrote it, the reference it follows."
    muscles = ("{muscle}",)
    rom_rad = (math.radians(-90), math.radians(-45))  # knee: 0 straight, flexion negative
    max_velocity_rad_s = math.radians(45)
    repetitions = 10
    sets = 1
    params = (
        ProfileParam("base_N", "N", (0.0, 600.0), 200.0, "force at the start of the ROM"),
        ProfileParam("rise_N", "N", (0.0, 300.0), 100.0, "extra force at the end"),
    )

    def _force(self, state, p):
        # state: knee_rad, knee_velocity_rad_s (> 0 extending), time_s, repetition,
        # set_index, direction; self.position(knee) is 0 -> 1 across rom_rad
        return p["base_N"] + p["rise_N"] * self.position(state.knee_rad)
'''


def register(sub) -> None:
    p = sub.add_parser("profile", help="list, inspect, check, preview or create muscle "
                                       "profiles (docs/profiles.md)")
    s = p.add_subparsers(dest="profile_command", metavar="ACTION", required=True)

    def parser(name, help_):
        q = s.add_parser(name, help=help_)
        q.add_argument("--profile-dir", action="append", default=[], metavar="DIR",
                       help="extra profile directory (searched first; repeatable)")
        return q

    ls = parser("list", "list the profiles found, and where each came from")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=_list)
    sh = parser("show", "a profile's declaration, parameters and formula")
    sh.add_argument("name", help="profile name or file (.toml, .py, FILE.py:NAME)")
    sh.set_defaults(func=_show)
    for name, help_, fn in (("check", "check a profile against muscles, inverse and device",
                             _check),
                            ("preview", "desired force, actuator torque and cylinder force "
                                        "over the range of motion", _preview)):
        c = parser(name, help_)
        c.add_argument("name", help="profile name or file (.toml, .py, FILE.py:NAME)")
        c.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                       help="override a declared parameter (repeatable)")
        c.add_argument("--hip", type=finite_float, default=SEATED_HIP_RAD,
                       help="held hip angle (rad; default pi/2: seated, the posture every "
                            "session runs in; 0 = standing)")
        c.add_argument("--ankle", type=finite_float, default=SEATED_ANKLE_RAD,
                       help="held ankle angle (rad, default 0)")
        c.add_argument("--massless", action="store_true",
                       help="ignore the leg's gravity and inertia (no subject)")
        c.add_argument("--no-device", action="store_true", help="skip the device checks")
        add_body_args(c)
        add_device_arg(c)
        c.set_defaults(func=fn)
    chk = s.choices["check"]
    chk.add_argument("--angles", type=int, default=31, help="knee samples (default 31)")
    chk.add_argument("--speeds", type=int, default=4,
                     help="speeds per direction up to the profile's maximum (default 4)")
    chk.add_argument("--json", action="store_true")
    pre = s.choices["preview"]
    pre.add_argument("--plot", metavar="FILE.png",
                     help="write the figure to this file (refused if it exists, unless "
                          "--force)")
    pre.add_argument("--force", action="store_true",
                     help="overwrite --plot if it exists already")
    # the unit in the name (the profile files' rom_deg, max_velocity_deg_s); --velocity,
    # its first name, still works
    pre.add_argument("--velocity-deg-s", "--velocity", action="append", metavar="DEG_S",
                     dest="velocity_deg_s",
                     type=bounded_float(-360.0, 360.0, "deg/s", "a profile's knee speed is "
                                        "at most 2 pi rad/s = 360 deg/s"),
                     help="knee velocity to draw, deg/s (> 0 extending; |v| <= 360; "
                          "repeatable; default 0 and +/- the profile's maximum)")
    # a protocol runs a profile for up to 1000 repetitions per set and as any of its up to
    # 100 sets (the profile's own repetitions/sets are only defaults), so those bound these
    pre.add_argument("--rep", type=bounded_int(0, 999, "a protocol set has at most 1000 "
                                                      "repetitions"),
                     default=0, help="repetition index (from 0, at most 999)")
    pre.add_argument("--set", type=bounded_int(0, 99, "a protocol has at most 100 sets"),
                     default=0, dest="set_index", help="set index (from 0, at most 99)")
    new = parser("new", "write a commented template profile to start from")
    new.add_argument("name", help="profile name (letters, digits, _)")
    new.add_argument("--muscle", default="rectus_femoris", help="target muscle")
    new.add_argument("--python", action="store_true", help="a Python profile, not TOML")
    new.add_argument("--dir", default=".", help="where to write it (default: here)")
    new.add_argument("--force", action="store_true",
                     help="overwrite an existing file; take a shipped profile's name")
    new.set_defaults(func=_new)


def _load(args):
    from exoapp.profile.registry import check_profile_dirs, load_profile

    check_profile_dirs(args.profile_dir, env=False)   # given, even if NAME is a file
    return load_profile(args.name, args.profile_dir)


def _params(args, prof=None) -> dict[str, float]:
    """--param NAME=VALUE overrides; with ``prof``, each checked against its declared
    parameters (an unknown name or a value out of range is bad input, exit 2 - not a
    failing check, exit 3)."""
    from exoapp.errors import ProfileError

    out = {}
    for text in args.param:
        k, eq, v = (x.strip() for x in text.partition("="))
        try:
            value = float(v)
        except ValueError:
            value = math.nan
        if not eq or not k or not math.isfinite(value):
            raise InputError(f"--param '{text}': expected NAME=NUMBER")
        if prof is not None:
            try:
                prof.param_values({k: value})
            except ProfileError as e:
                raise InputError(f"--param '{text}': {e}") from e
        out[k] = value
    return out


def _body(args, prof=None) -> dict:
    return dict(model=args.model, subject=None if args.massless else (args.subject or
                                                                       "default"),
                device=None if args.no_device else (args.device or "default"),
                params=_params(args, prof), hip_rad=args.hip, ankle_rad=args.ankle,
                constrained_joints=args.joints)


def _list(args) -> int:
    from exoapp.profile.registry import discover, profile_dirs

    d = discover(args.profile_dir)
    if args.json:
        print_json({"profiles": [{"name": e.name, "kind": e.kind, "origin": e.origin,
                                  "found_by": e.found_by, "muscles": list(e.profile.muscles),
                                  "title": e.profile.title} for e in d.entries],
                    "problems": [str(p) for p in d.problems],
                    "searched": [str(p) for p, _ in profile_dirs(args.profile_dir)]})
        return 0
    print(f"{'name':24s} {'kind':6s} {'muscles':24s} {'ROM (deg)':>14s}  origin")
    for e in d.entries:
        lo, hi = (math.degrees(x) for x in e.profile.rom_rad)
        print(f"{e.name:24s} {e.kind:6s} {','.join(e.profile.muscles):24s} "
              f"{f'[{lo:.0f}, {hi:.0f}]':>14s}  {e.origin} ({e.found_by})")
    if not d.entries:
        print("(no profiles found; searched: "
              + ", ".join(str(p) for p, _ in profile_dirs(args.profile_dir)) + ")")
    for p in d.problems:
        print(f"exoapp: warning: skipped {p}", file=sys.stderr)
    return 0


def _show(args) -> int:
    from exoapp.profile.api import ProfileState

    prof = _load(args)
    i = prof.info
    lo, hi = i.rom_rad
    print(f"profile {i.name}: {i.title}")
    print(f"  kind {i.kind}, from {i.origin}")
    if i.description.strip():
        for line in i.description.strip().splitlines():
            print(f"  | {line}")
    print(f"  target muscle(s): {', '.join(i.muscles)}")
    print(f"  range of motion: [{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg "
          f"([{lo:.4f}, {hi:.4f}] rad); max velocity {math.degrees(i.max_velocity_rad_s):.0f}"
          f" deg/s; {i.repetitions} repetitions x {i.sets} set(s)")
    if i.params:
        print("  parameters:")
        for p in i.params:
            u = "" if p.unit == "1" else f" {p.unit}"
            print(f"    {p.name:16s} default {p.default:g}{u}, range "
                  f"[{p.range[0]:g}, {p.range[1]:g}]{u}  {p.description}")
    if i.uses is not None:
        print(f"  depends on: {', '.join(sorted(i.uses)) or 'nothing (constant)'}")
    for name, e in getattr(prof, "defines", ()):
        print(f"  define {name} = {' '.join(e.source.split())}")
    for muscle, e, tab, _ in getattr(prof, "forces", ()):
        if tab is not None:
            pts = ", ".join(f"({math.degrees(k):.1f} deg, {f:g} N)"
                            for k, f in zip(tab.knee, tab.force))
            print(f"  {muscle}: table ({tab.method}) {pts}")
        if e is not None:
            print(f"  {muscle} = {' '.join(e.source.split())}  [N]")
    print("  static values at repetition 0:")
    for k in [lo + (hi - lo) * x / 4 for x in range(5)]:
        try:
            d = prof.desired(ProfileState(k)).as_dict()
            vals = ", ".join(f"{m} {f:.1f} N" for m, f in d.items())
        except Exception as e:  # noqa: BLE001 - shown, not fatal: check reports it too
            vals = f"error: {e}"
        print(f"    knee {math.degrees(k):7.2f} deg: {vals}")
    return 0


def _check(args) -> int:
    from exoapp.profile.check import check_profile

    prof = _load(args)
    if not (2 <= args.angles <= 2000 and 1 <= args.speeds <= 200):
        raise InputError(f"--angles {args.angles} / --speeds {args.speeds}: must be in "
                         f"2..2000 and 1..200 (the check solves angles x speeds x 2 cases)")
    rep = check_profile(prof, n_angles=args.angles, n_speeds=args.speeds,
                        **_body(args, prof))
    if args.json:
        print_json({"profile": rep.profile, "origin": rep.origin, "ok": rep.ok,
                    "model": rep.model, "subject": rep.subject, "device": rep.device,
                    "posture_rad": {"hip": rep.posture_rad[0], "ankle": rep.posture_rad[1]},
                    "points_checked": rep.points_checked, "notes": list(rep.notes),
                    "peak_forces_N": dict(rep.peak_forces_N),
                    "peak_actuator_torque_Nm": rep.peak_actuator_torque_Nm,
                    "failures": [{"kind": f.kind, "reason": f.reason, "knee_rad": f.knee_rad,
                                  "knee_velocity_rad_s": f.knee_velocity_rad_s,
                                  "repetition": f.repetition, "set_index": f.set_index}
                                 for f in rep.failures]})
    else:
        for line in rep.lines():
            print(line)
    if rep.ok:
        return 0
    print(f"exoapp: error: {rep.summary()}", file=sys.stderr)
    return 3


def _preview(args) -> int:
    from exoapp.profile.check import posture_text
    from exoapp.profile.preview import preview_data

    prof = _load(args)
    vels = None if not args.velocity_deg_s else [math.radians(v) for v in
                                                  args.velocity_deg_s]
    if args.rep < 0 or args.set_index < 0:
        raise InputError("--rep and --set must be >= 0")
    check_output_file(args.plot, "--plot", overwrite=args.force)
    data = preview_data(prof, velocities_rad_s=vels, repetition=args.rep,
                        set_index=args.set_index, **_body(args, prof))
    if args.plot:
        from exoapp.profile.plot import plot_preview

        path = plot_preview(data, args.plot)
        print(f"preview of {data.profile} written to {path}")
        return 0
    print(f"preview of {data.profile}: model {data.model}, "
          f"subject {data.subject or 'none (massless leg)'}, device {data.device or 'none'}; "
          f"{posture_text(data.posture_rad)}")
    for c in data.curves:
        print(f"{c.label}:")
        print(f"  {'knee deg':>9s} {'desired N':>10s} {'torque N m':>11s} {'cyl. N':>9s}")
        for j in range(0, len(data.knee_rad), max(1, len(data.knee_rad) // 12)):
            want = "/".join(f"{ys[j]:.1f}" for _, ys in c.desired_N)
            flag = "" if c.attainable[j] else "  unattainable/unsafe"
            print(f"  {math.degrees(data.knee_rad[j]):9.2f} {want:>10s} "
                  f"{c.actuator_torque_Nm[j]:11.2f} {c.cylinder_force_N[j]:9.1f}{flag}")
    return 0


def _new(args) -> int:
    import re

    from exoapp.profile.registry import default_muscle_names, load_profile_file, shipped_profiles

    if not re.match(r"^[A-Za-z][A-Za-z0-9_]*$", args.name):
        raise InputError(f"profile name '{args.name}': use letters, digits and _ "
                         "(starting with a letter)")
    if args.muscle not in default_muscle_names():
        raise InputError(f"unknown muscle '{args.muscle}' (known: "
                         f"{', '.join(default_muscle_names())})")
    path = Path(args.dir) / f"{args.name}{'.py' if args.python else '.toml'}"
    if path.exists() and not args.force:
        raise InputError(f"{path} exists (use --force to overwrite)")
    shipped = shipped_profiles().get(args.name)
    if shipped and not args.force:
        raise InputError(f"profile name '{args.name}' is taken by the shipped profile "
                         f"{shipped}: one of the same name in --profile-dir, "
                         f"EXOAPP_PROFILE_PATH or a protocol's profile_dirs is found first and "
                         f"runs instead of it; choose another name (or --force)")
    cls = "".join(w.capitalize() for w in args.name.split("_")) + "Profile"
    text = (_PY_TEMPLATE if args.python else _TOML_TEMPLATE).format(
        name=args.name, muscle=args.muscle, cls=cls, path=path.as_posix())
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise InputError(f"cannot write {path}: {e.strerror or e}") from e
    load_profile_file(path)  # the template must load
    print(f"wrote {path}")
    print(f"next: edit it, then  exoapp profile check {path}  and  "
          f"exoapp profile preview {path} --plot {args.name}.png")
    return 0
