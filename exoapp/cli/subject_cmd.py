"""``exoapp subject list|show``: the shipped subject files, and one subject's leg."""

from __future__ import annotations

import math

from exoapp.cli._common import print_json


def register(sub) -> None:
    p = sub.add_parser("subject", help="list the shipped subjects or show one")
    s = p.add_subparsers(dest="subject_command", metavar="ACTION", required=True)
    ls = s.add_parser("list", help="the shipped subject files")
    ls.set_defaults(func=_list)
    show = s.add_parser("show", help="a subject's segments, joint viscosity and knee inertia "
                                     "(validates the file)")
    show.add_argument("subject", help="subject file (TOML) or shipped name")
    show.add_argument("--json", action="store_true")
    show.set_defaults(func=_show)


def _list(args) -> int:
    from exoapp.model.subject import builtin_subjects, load_subject

    seen = set()
    for name, path in sorted(builtin_subjects().items()):
        if path in seen or name.endswith("_subject"):
            continue
        seen.add(path)
        s = load_subject(path)
        print(f"{name:14s} {s.body_mass_kg:g} kg, {s.height_m:g} m  ({path.name})")
    return 0


def _show(args) -> int:
    from exoapp.model.leg import LegModel
    from exoapp.model.subject import load_subject

    s = load_subject(args.subject)
    # seated (hip flexed 90 deg), ankle neutral: the knee inertia the device moves
    mkk = float(LegModel(s).mass_matrix((math.pi / 2, -math.pi / 2, 0.0))[1, 1])
    if args.json:
        d = s.to_dict()
        d["joints"] = {"damping_Nms_rad": s.joint_damping_Nms_rad}
        d["knee_inertia_kgm2"] = mkk
        print_json(d)
        return 0
    print(f"subject {s.name}: {s.body_mass_kg:g} kg, {s.height_m:g} m"
          + (f"  ({s.notes})" if s.notes else ""))
    for key in ("thigh", "shank"):
        g = getattr(s, key)
        print(f"  {key}: {g.length_m:g} m, {g.mass_kg:g} kg, COM {g.com_m:g} m from the "
              f"proximal joint, I {g.inertia_kgm2:g} kg m^2")
    f = s.foot
    print(f"  foot: {f.mass_kg:g} kg, COM {f.com_m:g} m from the ankle at "
          f"{math.degrees(f.com_angle_rad):.0f} deg, I {f.inertia_kgm2:g} kg m^2")
    print(f"  passive joint viscosity: {s.joint_damping_Nms_rad:g} N m s/rad")
    print(f"  knee inertia (shank + foot about the knee): {mkk:.3f} kg m^2")
    return 0
