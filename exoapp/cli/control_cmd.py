"""``exoapp control stability`` (Sec. 5.2.1 root locus) and ``exoapp calibrate``
(stiction, viscous coefficient, valve time constant through the bus)."""

from __future__ import annotations

import math
import signal
import sys

from exoapp.cli._common import (PLOT_SUFFIXES, add_bus_args, bus_option_errors, bus_options,
                               check_output_file, hardware_config, nonneg_int, positive_float,
                               print_json)
from exoapp.errors import InputError

#: how each calibration drives the simulator (a free rod moves; the valve test holds it)
_SIM_MECHANICS = {"stiction": "free_rod", "viscous": "free_rod", "valve": "clamped"}


def register(sub) -> None:
    p = sub.add_parser("control", help="control-loop tools (stability check)")
    s = p.add_subparsers(dest="control_command", metavar="ACTION", required=True)
    st = s.add_parser("stability", help="PI force-loop stability (Routh) and root locus")
    st.add_argument("--kp", type=positive_float, required=True, help="Kp (V/N, > 0)")
    st.add_argument("--ki", type=positive_float, required=True, help="Ki (V/(N s), > 0)")
    st.add_argument("--tau", type=positive_float, default=None,
                    help="plant lag in series with the force integrator (s; default: the "
                         "--device's valve spool lag, else 0.1, the thesis' value)")
    st.add_argument("--k", type=positive_float, default=None,
                    help="plant gain k (N/(V s)) for poles and phase margin "
                         "(default: estimated from --device, else 1000)")
    st.add_argument("--device", default=None, metavar="FILE|NAME",
                    help="estimate k (and, if not given, tau: its valves' spool lag) "
                         "from this device")
    st.add_argument("--plot", metavar="FILE.png",
                    help="draw the root locus (PNG; refused if it exists, unless --force)")
    st.add_argument("--force", action="store_true",
                    help="overwrite --plot if it exists already")
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=_stability)

    c = sub.add_parser("calibrate", help="calibration routines run through the I/O bus")
    c.add_argument("what", choices=("stiction", "viscous", "valve"))
    c.add_argument("--backend", default="sim", help="I/O backend (default: sim)")
    c.add_argument("--device", default=None, metavar="FILE|NAME",
                   help="device file or shipped name (default: sim_rig)")
    c.add_argument("--out", metavar="FILE.toml", help="merge the result into this file")
    c.add_argument("--realtime", action="store_true", help="run in real time (default: "
                   "lockstep, as fast as the simulator allows)")
    c.add_argument("--seed", type=nonneg_int, default=None, help="simulator seed")
    c.add_argument("--hardware", metavar="FILE|NAME", default=None,
                   help="hardware file of a nidaq/can backend (default: the shipped one)")
    add_bus_args(c)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_calibrate)


def _stability(args) -> int:
    from exoapp.control.stability import (DEFAULT_PLANT_GAIN_N_Vs, DEFAULT_TAU_S, analyze,
                                          plot_root_locus)
    check_output_file(args.plot, "--plot", overwrite=args.force, suffixes=PLOT_SUFFIXES)
    tau, k, note = args.tau, args.k, None
    if args.device is not None and (tau is None or k is None):
        from exoapp.control.plant import plant_estimate
        est = plant_estimate(args.device)
        if tau is None:
            # the lag behind the valves' force-rate gain is their spool's (control/plant.py:
            # the apparent time constant of a pressure step is the integrator itself)
            tau = est.design_tau_s
            note = (f"tau: the valves' spool lag ({tau:g} s); the apparent time constant "
                    f"of a pressure step ({est.tau_s:.3g} s, the thesis' tau) is the "
                    f"chamber filling, already the integrator: give --tau to use it")
        k = est.gain_N_Vs if k is None else k
    rep = analyze(args.kp, args.ki, DEFAULT_TAU_S if tau is None else tau,
                  DEFAULT_PLANT_GAIN_N_Vs if k is None else k)
    if args.plot:
        plot_root_locus(rep, args.plot)
    if args.json:
        d = {f: getattr(rep, f) for f in ("kp", "ki", "tau_s", "plant_gain", "stable",
                                           "ratio", "bound", "ratio_margin",
                                           "relative_margin", "ki_growth_factor",
                                           "phase_margin_deg", "crossover_rad_s", "zero",
                                           "reason")}
        d["gain_margin"] = rep.gain_margin
        d["poles"] = [[z.real, z.imag] for z in rep.poles]
        print_json(_clean(d))
    else:
        print("\n".join(rep.lines()))
        if note:
            print(note)
        if args.plot:
            print(f"root locus written to {args.plot}")
    return 0 if rep.stable else 1


def _clean(obj):
    """JSON-safe: non-finite floats -> None (inf gain margin = unbounded)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _calibrate(args) -> int:
    from dataclasses import asdict

    from exoapp.control import calibration as cal
    from exoapp.io.registry import open_backend
    check_output_file(args.out, "--out", flag=None)    # merged into: only its directory
    if args.out:        # a file it may not merge into is refused before anything moves
        from exoapp.control.calibration_file import existing_calibration
        existing_calibration(args.out, args.device)
    if args.backend == "sim":
        if args.hardware is not None or bus_options(args):
            raise InputError("--hardware, --interface, --channel, --bitrate: options of a "
                             "hardware backend (--backend nidaq|can)")
        cfg: dict = {"device": args.device, "mechanics": _SIM_MECHANICS[args.what]}
        if args.seed is not None:
            cfg["seed"] = args.seed
    else:
        cfg = hardware_config(args)
    fn = {"stiction": cal.calibrate_stiction, "viscous": cal.calibrate_viscous,
          "valve": cal.calibrate_valve}[args.what]
    with bus_option_errors(args):
        backend = open_backend(args.backend, cfg)
    try:
        if not args.realtime and not backend.supports_lockstep:   # said "key 'lockstep'"
            raise InputError(f"backend '{args.backend}' runs in real time only: add "
                             f"--realtime")
        res = fn(backend, args.device, realtime=args.realtime)
    except cal.CalibrationInterrupted as e:     # vented on the loop's way out
        signum = getattr(e, "signum", None) or signal.SIGINT
        name = signal.Signals(signum).name
        what = "interrupted" if signum == signal.SIGINT else f"stopped by {name}"
        try:
            print(f"exoapp: calibration {what}: valves vented; nothing written",
                  file=sys.stderr)
        except OSError:
            pass
        return 128 + int(signum)
    except cal.CalibrationError as e:
        if getattr(e, "fault", None) is None:
            raise                               # no fit, no breakaway: exit 2
        try:                                    # a safety fault: as track's, exit 3
            print(f"exoapp: {e}; valves vented; nothing written", file=sys.stderr)
        except OSError:
            pass
        return 3
    finally:
        backend.close()
    if args.out:
        cal.write_calibration(args.out, {args.what: res}, device=args.device,
                              backend=args.backend)
    if args.json:
        print_json(_clean(asdict(res)))
    else:
        for k, v in asdict(res).items():
            if isinstance(v, tuple):
                v = ", ".join(f"{x:.4g}" for x in v)
            elif isinstance(v, float):
                v = f"{v:.4g}"
            print(f"{k:18s} {v}")
        if args.out:
            print(f"written to {args.out} [{args.what}]")
    return 0
