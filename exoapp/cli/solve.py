"""``exoapp solve``: the actuator torque that puts a desired force into one muscle."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from exoapp.cli._common import (add_body_args, add_device_arg, finite_float, joint_dict,
                                nonneg_float,
                                load_body, load_device_arg, print_json)
from exoapp.errors import ExoError, InputError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD


def register(sub) -> None:
    p = sub.add_parser(
        "solve", help="actuator torque for a desired muscle force (inverse solver)",
        description="Compute the actuator torque (and cylinder force) that makes the "
                    "static optimization put the desired force into the target muscle. "
                    "Angles in rad (knee 0 = straight, -pi/2 = bent 90 deg); torques in "
                    "N m, positive = hip extension / knee flexion / ankle plantarflexion. "
                    "The posture defaults to the sessions': seated, hip pi/2.")
    p.add_argument("--muscle", help="target muscle, e.g. rectus_femoris")
    p.add_argument("--force", type=nonneg_float, help="desired muscle force (N, >= 0)")
    p.add_argument("--hip", type=finite_float, default=SEATED_HIP_RAD,
                   help="hip angle (rad; default pi/2: seated, as every session; 0 = "
                        "standing)")
    p.add_argument("--knee", type=finite_float, help="knee angle (rad)")
    p.add_argument("--ankle", type=finite_float, default=SEATED_ANKLE_RAD,
                   help="ankle angle (rad, default 0)")
    p.add_argument("--knee-velocity", type=finite_float, default=0.0,
                   help="knee angular velocity (rad/s)")
    p.add_argument("--method", choices=("exact", "iterative"), default="exact")
    p.add_argument("--actuated", default="knee", help="actuated joint (default: knee)")
    p.add_argument("--batch", metavar="FILE.csv",
                   help="CSV with columns muscle,force,hip,knee,ankle,knee_velocity (an "
                        "empty hip is seated, pi/2); writes one JSON object per line")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    add_body_args(p)
    add_device_arg(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from exoapp.optimize.inverse import InverseSolver

    model, leg = load_body(args)
    solver = InverseSolver(model, leg, constrained_joints=args.joints,
                           actuated_joint=args.actuated)
    device = load_device_arg(args) if args.actuated == "knee" else None
    if args.batch:
        return _batch(args, solver, device)
    missing = [o for o, v in (("--muscle", args.muscle), ("--force", args.force),
                              ("--knee", args.knee)) if v is None]
    if missing:
        raise InputError(f"missing {', '.join(missing)} (or give --batch FILE.csv)")
    why = _implausible_velocity(args.knee_velocity)
    if why:
        raise InputError(f"--knee-velocity {args.knee_velocity:g}: {why}")
    res = solver.solve(args.muscle, args.force, [args.hip, args.knee, args.ankle],
                       [0.0, args.knee_velocity, 0.0], method=args.method)
    out = result_dict(res, model, device, args.knee, (args.hip, args.knee, args.ankle))
    if args.json:
        print_json(out)
    else:
        _print_human(out)
    beyond = out["actuator"].get("beyond_device")
    return 0 if res.status == "ok" and not beyond else 3


def result_dict(res, model, device, knee: float, posture) -> dict:
    force, rng, beyond = None, None, None
    if device is not None:
        force = float(device.linkage.force_from_torque(knee, res.actuator_torque_Nm))
        rng = list(device.force_range_N())
        beyond = not rng[0] <= force <= rng[1]
    return {
        "muscle": res.muscle,
        "desired_force_N": res.desired_force_N,
        "achieved_force_N": res.achieved_force_N,
        "status": res.status,
        "method": res.method,
        "constrained_joints": list(res.constrained_joints),
        "muscle_torque_Nm": joint_dict(res.muscle_torque_Nm),
        "passive_torque_Nm": joint_dict(res.passive_torque_Nm),
        "actuator": {"joint": res.actuated_joint, "torque_Nm": res.actuator_torque_Nm,
                     "force_N": force, "device_range_N": rng,
                     "beyond_device": beyond},
        "muscle_forces_N": {n: float(f) for n, f in zip(model.names, res.forces_N)},
        "posture_rad": joint_dict(posture),
    }


def _print_human(o: dict) -> None:
    a = o["actuator"]
    print(f"target    {o['muscle']}: desired {o['desired_force_N']:.2f} N, "
          f"achieved {o['achieved_force_N']:.2f} N  [{o['status']}]")
    q = o["posture_rad"]
    seated = " (seated, as a session)" if abs(q["hip"] - SEATED_HIP_RAD) < 1e-6 else (
        " (standing)" if q["hip"] == 0.0 else "")
    print(f"posture   hip {q['hip']:.4f}{seated}, knee {q['knee']:.4f}, ankle "
          f"{q['ankle']:.4f} rad")
    print(f"joints    constrained: {', '.join(o['constrained_joints'])}; "
          f"method: {o['method']}")
    for key, label in (("muscle_torque_Nm", "muscle"), ("passive_torque_Nm", "passive")):
        t = o[key]
        print(f"{label:9s} torque (N m): hip {t['hip']:9.3f}  knee {t['knee']:9.3f}  "
              f"ankle {t['ankle']:9.3f}")
    force = "n/a" if a["force_N"] is None else f"{a['force_N']:.1f} N"
    if a.get("beyond_device"):
        lo, hi = a["device_range_N"]
        force += f"  [beyond the device: {lo:.0f}..{hi:.0f} N]"
    print(f"actuator  {a['joint']} torque {a['torque_Nm']:.3f} N m, cylinder force {force}")
    print("forces    " + ", ".join(f"{n} {f:.1f}" for n, f in o["muscle_forces_N"].items()
                                   if f > 0.05) + " (N)")


#: the fastest knee velocity `solve` takes (rad/s): 4 pi, 720 deg/s, the bound of a
#: protocol's velocity limit; beyond it a value is a typo or degrees (1e155 gave NaN)
MAX_KNEE_VELOCITY_RAD_S = 4 * math.pi


def _implausible_velocity(v: float) -> str | None:
    if abs(v) <= MAX_KNEE_VELOCITY_RAD_S:
        return None
    hint = " (looks like deg/s: give rad/s, 45 deg/s = 0.785 rad/s)" if abs(v) <= 2000 else ""
    return (f"not a plausible knee velocity: within +-{MAX_KNEE_VELOCITY_RAD_S:.4g} rad/s "
            f"(4 pi){hint}")


COLUMNS = ("muscle", "force", "hip", "knee", "ankle", "knee_velocity")


def _batch(args, solver, device) -> int:
    path = Path(args.batch)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a CSV text file (not UTF-8: byte {e.start})") from e
    rows = list(csv.DictReader(text.splitlines()))
    header = set(rows[0].keys()) if rows else set()
    need = {"muscle", "force", "knee"}
    if not need <= header:
        raise InputError(f"{path}: missing column(s) {', '.join(sorted(need - header))} "
                         f"(columns: {', '.join(COLUMNS)})")
    jobs = []
    for line, row in enumerate(rows, start=2):
        vals = {}
        for col in COLUMNS[1:]:
            raw = (row.get(col) or "").strip()
            if raw == "" and col in ("hip", "ankle", "knee_velocity"):
                vals[col] = SEATED_HIP_RAD if col == "hip" else 0.0
                continue
            try:
                v = float(raw)
            except ValueError:
                raise InputError(f"{path}:{line}: column '{col}' value {raw!r} is not a "
                                 "number") from None
            if not math.isfinite(v):
                raise InputError(f"{path}:{line}: column '{col}' value {raw!r} is not finite")
            why = _implausible_velocity(v) if col == "knee_velocity" else None
            if why:
                raise InputError(f"{path}:{line}: column '{col}' value {raw!r}: {why}")
            vals[col] = v
        jobs.append((line, (row.get("muscle") or "").strip(), vals))
    bad = 0
    for line, muscle, v in jobs:
        try:
            res = solver.solve(muscle, v["force"], [v["hip"], v["knee"], v["ankle"]],
                               [0.0, v["knee_velocity"], 0.0], method=args.method)
        except ExoError as e:
            raise InputError(f"{path}:{line}: {e}") from e
        out = result_dict(res, solver.model, device, v["knee"],
                          (v["hip"], v["knee"], v["ankle"]))
        out["line"] = line
        bad += res.status != "ok"
        print_json(out)
    return 0 if not bad else 3
