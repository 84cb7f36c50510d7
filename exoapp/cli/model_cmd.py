"""``exoapp model show|check|list``: inspect a musculoskeletal model at a posture."""

from __future__ import annotations

import math

from exoapp.cli._common import add_body_args, finite_float, load_body, print_json
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD


def register(sub) -> None:
    p = sub.add_parser("model", help="inspect or validate a musculoskeletal model")
    s = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    show = s.add_parser("show", help="moment-arm table and torque capacities at a posture")
    show.add_argument("--hip", type=finite_float, default=SEATED_HIP_RAD,
                      help="hip angle (rad; default pi/2: seated, as every session; 0 = "
                           "standing)")
    show.add_argument("--knee", type=finite_float, default=-math.pi / 2,
                      help="knee angle (rad, default -pi/2)")
    show.add_argument("--ankle", type=finite_float, default=SEATED_ANKLE_RAD,
                      help="ankle angle (rad, default 0)")
    show.add_argument("--json", action="store_true")
    add_body_args(show)
    show.set_defaults(func=_show)
    chk = s.add_parser("check", help="validate a model file and list its warnings")
    chk.add_argument("file", help="model file (TOML) or built-in name")
    chk.set_defaults(func=_check)
    ls = s.add_parser("list", help="list the built-in models")
    ls.set_defaults(func=_list)


def _show(args) -> int:
    from exoapp.optimize.static_opt import StaticOptimizer

    model, _ = load_body(args)
    q = [args.hip, args.knee, args.ankle]
    model.check_posture(q)
    arms = model.moment_arms(q)
    cap = StaticOptimizer(model, args.joints).capacity(q, arms)
    if args.json:
        print_json({
            "model": model.name, "posture_rad": {"hip": q[0], "knee": q[1], "ankle": q[2]},
            "moment_arms_m": {m.name: {j: float(arms[k, i]) for k, j in
                                       enumerate(("hip", "knee", "ankle"))}
                              for i, m in enumerate(model.muscles)},
            "f_max_N": {m.name: m.f_max_N for m in model.muscles},
            "capacity_Nm": {j: [float(cap[k, 0]), float(cap[k, 1])]
                            for k, j in enumerate(("hip", "knee", "ankle"))},
            "warnings": list(model.warnings), "notes": list(model.notes)})
        return 0
    print(f"model {model.name}: {model.description}")
    seated = " (seated, as a session)" if abs(q[0] - SEATED_HIP_RAD) < 1e-6 else (
        " (standing)" if q[0] == 0.0 else "")
    print(f"posture (rad): hip {q[0]:.4f}{seated}, knee {q[1]:.4f}, ankle {q[2]:.4f}")
    print("moment arms (m; + = hip extension / knee flexion / ankle plantarflexion)")
    print(f"  {'muscle':28s} {'f_max N':>8s} {'hip':>9s} {'knee':>9s} {'ankle':>9s}")
    for i, m in enumerate(model.muscles):
        cells = " ".join(f"{arms[k, i]:+9.4f}" if arms[k, i] else f"{'.':>9s}"
                         for k in range(3))
        print(f"  {m.name:28s} {m.f_max_N:8.0f} {cells}")
    print("muscle torque capacity at this posture (N m, each joint alone)")
    for k, j in enumerate(("hip", "knee", "ankle")):
        print(f"  {j:6s} [{cap[k, 0]:9.2f}, {cap[k, 1]:9.2f}]")
    for w in model.notes:
        print(f"note: {w}")
    return 0


def _check(args) -> int:
    import warnings

    from exoapp.model.muscles import ModelWarning, load_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(args.file)
    print(f"{model.source}: model '{model.name}' OK: {len(model.muscles)} muscles")
    for w in model.warnings:
        print(f"warning: {w}")
    for n in model.notes:
        print(f"note: {n}")
    return 0


def _list(args) -> int:
    from exoapp.model.muscles import builtin_models

    for name in builtin_models():
        print(name)
    return 0
