"""``exoapp protocol list|check``: the shipped protocols, and a protocol file validated
the way ``exoapp run`` validates it (schema, names, units, ranges, limits, each set's
profile feasibility) without running anything. The schema: docs/protocols.md."""

from __future__ import annotations

import math

from exoapp.cli._common import print_json


def register(sub) -> None:
    p = sub.add_parser("protocol", help="list the shipped protocols or check one "
                                        "(docs/protocols.md)")
    s = p.add_subparsers(dest="protocol_command", metavar="ACTION", required=True)
    ls = s.add_parser("list", help="the shipped protocols, with their descriptions")
    ls.set_defaults(func=_list)
    chk = s.add_parser("check", help="validate a protocol as `exoapp run` would and show "
                                     "what it runs (runs and writes nothing)")
    chk.add_argument("protocol", help="protocol file (TOML) or shipped name")
    chk.add_argument("--backend", default=None, metavar="NAME",
                     help="check it as run with this backend (as `exoapp run --backend`)")
    chk.add_argument("--json", action="store_true",
                     help="the protocol as it will run (the manifest's 'protocol')")
    chk.set_defaults(func=_check)


def _list(args) -> int:
    from exoapp.session.protocol import PROTOCOLS_DIR, load_protocol

    for f in sorted(PROTOCOLS_DIR.glob("*.toml")):
        p = load_protocol(f, check_feasibility=False)
        print(f"{f.stem:16s} {p.description}")
    return 0


def _check(args) -> int:
    from exoapp.session.preflight import backend_preflight
    from exoapp.session.protocol import protocol_to_dict
    from exoapp.session.assemble import expected_duration_s
    from exoapp.session.protocol_spec import custom_label
    from exoapp.tui.link import load_console_protocol   # the file with a --backend override

    p = load_console_protocol(args.protocol, backend=args.backend)
    # what the session needs from the backend (driver, options, EMG, MVC): opens nothing
    backend_lines = backend_preflight(p)
    if args.json:
        print_json(protocol_to_dict(p))
        return 0
    lo, hi = p.range_rad
    gains = ", ".join(f"{k} = {v}" for k, v in p.controller.gains.items()) or "defaults"
    print(f"protocol {p.name}: ok ({p.source})")
    print(f"  {p.description}" if p.description else "  (no description)")
    print(f"  subject {p.subject}, model {p.model}, device {p.device_name}, backend "
          f"{p.backend}" + (f", calibration {p.calibration}" if p.calibration else ""))
    for line in backend_lines:
        print(f"  {line}")
    print(f"  target muscle {p.target_muscle}; joints {', '.join(p.constrained_joints)}; "
          f"range {lo:.4f} .. {hi:.4f} rad ({math.degrees(lo):.1f} .. "
          f"{math.degrees(hi):.1f} deg) at {p.knee_velocity_rad_s:g} rad/s")
    print(f"  controller {p.controller.name} ({gains}); loop {p.loop_rate_Hz:g} Hz; "
          f"inverse {p.inverse_method}")
    if p.bank is not None:      # built at the session's start (docs/protocols.md)
        vels = p.bank.velocities_rad_s
        grid = ", ".join(f"{v:g}" for v in vels) + " rad/s" if vels else (
            f"multiples of half the set's velocity to +-{p.limits.max_knee_velocity_rad_s:g} rad/s")
        print(f"  force bank: each set's range, velocities {grid}; lookup "
              f"{'nearest velocity' if p.bank.lookup == 'nearest' else 'interpolated'}")
    print(f"  EMG threshold {p.emg.threshold_frac_mvc:g} x MVC for {p.emg.hold_s:g} s; "
          f"dither {p.dither_s:g} s; rest action {p.rest_action}")
    lim = p.limits
    print(f"  limits: force {lim.max_force_N:g} N, pressure {lim.max_pressure_Pa:g} Pa, knee "
          f"velocity {lim.max_knee_velocity_rad_s:g} rad/s")
    print("  recording: " + (f"{p.recording.directory}/ (flush every "
                              f"{p.recording.flush_interval_s:g} s)"
                              if p.recording.enabled else "off"))
    print(f"  {'set':>3}  {'profile':22s} {'mode':8s} {'reps':>4}  {'range (rad)':17s} "
          f"{'rad/s':>5}  {'rest s':>6}  parameters")
    for s in p.sets:
        a, b = s.range_rad
        par = ", ".join(f"{k}={v:g}" for k, v in s.parameters.items()) or "-"
        print(f"  {s.index + 1:>3}  {s.profile:22s} {s.mode.name.lower():8s} {s.repetitions:>4}  "
              f"{a:+.3f} .. {b:+.3f}  {s.knee_velocity_rad_s:5.2f}  {s.rest_s:6.1f}  {par}")
        if custom_label(s.label, s.label_given):
            print(f"       label: {s.label}")
    print(f"  {len(p.sets)} set(s), {p.total_repetitions} repetitions; up to about "
          f"{expected_duration_s(p) / 60:.1f} min of session time a subject")
    for n in p.notes:       # a shadowed profile name is a warning (one line)
        print(f"  {n}" if n.startswith("warning: ") else f"  note: {n}")
    return 0
