"""``exoapp bank build|show``: the thesis' precomputed force bank (Sec. 7.2)."""

from __future__ import annotations

import math

from exoapp.cli._common import (add_body_args, add_device_arg, check_output_file, finite_float,
                                load_body, load_device_arg, nonneg_float, print_json)
from exoapp.errors import InputError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD

#: the fastest plausible knee velocity of a bank's grid (rad/s): 2 pi, the bound the muscle
#: profiles use for their own max_velocity_rad_s (1e9 rad/s is a typo)
_MAX_VELOCITY_RAD_S = 2 * math.pi


def register(sub) -> None:
    p = sub.add_parser("bank", help="build or inspect a force bank (thesis Sec. 7.2)")
    s = p.add_subparsers(dest="bank_command", metavar="ACTION", required=True)
    b = s.add_parser("build", help="fit cylinder force vs knee angle per knee velocity")
    b.add_argument("--muscle", default="rectus_femoris")
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--force", type=nonneg_float,
                     help="constant desired muscle force (N, >= 0 and at most the muscle's "
                          "f_max, as `exoapp solve` accepts)")
    src.add_argument("--profile", help="muscle-profile name or file")
    b.add_argument("--velocities", default="-0.6,-0.3,0,0.3,0.6",
                   help="knee velocities (rad/s, comma separated, |v| <= 2 pi)")
    b.add_argument("--knee-range", default=f"{-math.pi / 2},{-math.pi / 4}",
                   help="knee range low,high (rad)")
    b.add_argument("--hip", type=finite_float, default=SEATED_HIP_RAD,
                   help="held hip angle (rad; default pi/2: seated, the posture every "
                        "session runs in; 0 = standing)")
    b.add_argument("--ankle", type=finite_float, default=SEATED_ANKLE_RAD,
                   help="held ankle angle (rad, default 0)")
    b.add_argument("--out", required=True,
                   help="bank file to write (JSON); refused if it exists, unless --overwrite")
    b.add_argument("--overwrite", action="store_true",
                   help="replace --out if it exists already (--force is the bank's force)")
    b.add_argument("--json", action="store_true")
    add_body_args(b)
    add_device_arg(b)
    b.set_defaults(func=_build)
    sh = s.add_parser("show", help="print a bank's key, grid and fit errors")
    sh.add_argument("file")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=_show)


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{what} '{text}': expected comma-separated numbers") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what} '{text}': expected finite numbers")
    return vals


def _profile_source(args, model):
    """(callable (knee, velocity) -> N, name, digest) for --force or --profile."""
    from exoapp.optimize.bank import digest_of

    if args.force is not None:
        f = float(args.force)
        return (lambda knee, vel: f), f"constant {f:g} N", digest_of({"constant_N": f})
    from exoapp.profile.bridge import bank_source  # muscle-profile plugins

    return bank_source(args.profile, args.muscle, model)


def _build(args) -> int:
    from exoapp.model.device import device_hash
    from exoapp.optimize.bank import BankKey, build_bank, digest_of, save_bank
    from exoapp.optimize.inverse import InverseSolver

    model, leg = load_body(args)
    device = load_device_arg(args)
    vels = _floats(args.velocities, "--velocities")
    fast = [v for v in vels if abs(v) > _MAX_VELOCITY_RAD_S]
    if fast:
        raise InputError(f"--velocities {fast[0]:g}: a knee velocity is within "
                         f"+-{_MAX_VELOCITY_RAD_S:.4g} rad/s (2 pi, 360 deg/s; rad/s, not "
                         "deg/s?)")
    twice = next((v for i, v in enumerate(vels) if v in vels[:i]), None)
    if twice is not None:
        raise InputError(f"--velocities {args.velocities}: {twice:g} rad/s is given twice "
                         f"(each velocity is one row of the bank)")
    kr = _floats(args.knee_range, "--knee-range")
    if len(kr) != 2:
        raise InputError(f"--knee-range '{args.knee_range}': expected low,high")
    if max(abs(kr[0]), abs(kr[1])) > 2 * math.pi:
        lo, hi = (math.radians(v) for v in kr)
        raise InputError(f"--knee-range {args.knee_range}: knee angles are in rad (these "
                         f"look like degrees: {lo:.4f},{hi:.4f} rad)")
    # checked before the (slow) build
    check_output_file(args.out, "--out", overwrite=args.overwrite, flag="--overwrite")
    if args.muscle not in model.names:
        raise InputError(f"--muscle {args.muscle}: unknown muscle (the model has: "
                         f"{', '.join(model.names)})")
    j = model.index(args.muscle)
    if args.force is not None and args.force > model.f_max[j]:
        # as `exoapp solve`: a force the muscle cannot reach is unattainable (exit 3); a
        # bank of it would fit the saturated force under the requested force's name
        import sys

        print(f"exoapp: error: --force {args.force:g}: unattainable, {args.muscle} pulls at "
              f"most its f_max {model.f_max[j]:g} N; no bank built", file=sys.stderr)
        return 3
    fn, pname, pdigest = _profile_source(args, model)
    solver = InverseSolver(model, leg, constrained_joints=args.joints)
    key = BankKey(model.digest, digest_of(leg.subject.to_dict()), device_hash(device), pdigest)
    model.check_posture((args.hip, 0.5 * (kr[0] + kr[1]), args.ankle))
    bank = build_bank(solver, device.linkage, args.muscle, fn, key, tuple(kr), vels,
                      hip=args.hip, ankle=args.ankle, profile_name=pname)
    if args.profile is not None:
        _warn_if_beyond_f_max(fn, kr, vels, args.muscle, float(model.f_max[j]))
    try:
        save_bank(bank, args.out)
    except OSError as e:
        raise InputError(f"--out {args.out}: cannot write: {e.strerror or e}") from e
    if args.json:   # the bank file does not record the posture: said here
        print_json({**bank.to_json(), "posture_rad": {"hip": args.hip, "ankle": args.ankle}})
    else:
        _print(bank)
        seated = " (seated, as a session)" if abs(args.hip - SEATED_HIP_RAD) < 1e-6 else ""
        print(f"posture: hip {args.hip:.4f} rad{seated}, ankle {args.ankle:.4f} rad")
        print(f"written to {args.out}")
    return 0


def _warn_if_beyond_f_max(fn, knee_range, vels, muscle: str, f_max_N: float) -> None:
    """A profile asking more than the muscle can pull gets a bank of the saturated force:
    say so (a constant --force beyond f_max is refused instead)."""
    import sys

    import numpy as np

    knees = np.linspace(knee_range[0], knee_range[1], 161)
    peak = max(float(fn(float(k), float(v))) for v in vels for k in knees)
    if peak > f_max_N:
        print(f"exoapp: warning: --profile asks up to {peak:.0f} N of {muscle}, beyond its "
              f"f_max {f_max_N:g} N: the bank fits the saturated force there", file=sys.stderr)


def _show(args) -> int:
    from exoapp.optimize.bank import load_bank

    bank = load_bank(args.file)
    if args.json:
        print_json(bank.to_json())
    else:
        _print(bank)
    return 0


def _print(bank) -> None:
    lo, hi = bank.knee_range_rad
    print(f"force bank: {bank.muscle}, profile {bank.profile_name or '?'}; knee "
          f"[{lo:.4f}, {hi:.4f}] rad; 4th-order fits of cylinder force (N)")
    print(f"key: model {bank.key.model} subject {bank.key.subject} device {bank.key.device} "
          f"profile {bank.key.profile}")
    print(f"  {'velocity rad/s':>14s} {'worst fit error N':>18s}  coefficients (high->low)")
    for v, e, c in zip(bank.velocities_rad_s, bank.worst_error_N, bank.coeffs):
        print(f"  {v:14.3f} {e:18.4f}  " + " ".join(f"{x:+.4g}" for x in c))
