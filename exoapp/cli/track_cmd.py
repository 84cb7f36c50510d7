"""``exoapp track``: force tracking of a sinusoid at a fixed rod position (thesis Fig. 9)."""

from __future__ import annotations

import json

from exoapp.cli._common import bounded_float, finite_float, positive_float, print_json
from exoapp.errors import InputError


#: the lowest frequency worth tracking (4 periods = 400 s at 0.01 Hz) and the fewest loop
#: ticks a reference period must span (as ``sim sweep``: at least 10 samples a cycle; a
#: faster sine aliases into a meaningless result)
_MIN_FREQ_HZ = 0.01
_TICKS_PER_CYCLE = 10


def register(sub) -> None:
    p = sub.add_parser("track", help="force tracking at a fixed rod position (Fig. 9)")
    p.add_argument("--backend", default="sim", help="I/O backend (default: sim, rod clamped)")
    p.add_argument("--device", default=None, metavar="FILE|NAME",
                   help="device file or shipped name (default: sim_rig)")
    p.add_argument("--reference", default="sine", choices=("sine",))
    p.add_argument("--freq", type=positive_float, default=1.0,
                   help=f"frequency (Hz, default 1; from {_MIN_FREQ_HZ:g} Hz to --rate / "
                        f"{_TICKS_PER_CYCLE}, at least {_TICKS_PER_CYCLE} ticks a cycle)")
    p.add_argument("--low", type=finite_float, default=None,
                   help="low end, fraction of the supply force (default 0.2)")
    p.add_argument("--high", type=finite_float, default=None,
                   help="high end, fraction of the supply force (default 0.8, or 90%% of "
                        "the device's force limit where that is lower; a given end beyond "
                        "the limit is refused)")
    p.add_argument("--controller", default="pi", help="controller plugin (default: pi)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="controller parameter override (repeatable; JSON values)")
    p.add_argument("--duration", type=bounded_float(0.01, 3600.0, "s"), default=None,
                   help="run length (s, at most 3600; default: 2 s settling + 4 periods)")
    p.add_argument("--rate", type=bounded_float(100.0, 20000.0, "Hz"), default=1000.0,
                   help="loop rate (Hz, 100..20000, as a protocol's loop_rate_Hz from 100: "
                        "slower, the force loop overshoots; default 1000)")
    p.add_argument("--realtime", action="store_true",
                   help="real-time pacing (default: lockstep, as fast as possible)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_track)


def _params(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise InputError(f"--param '{item}': expected NAME=VALUE")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def _track(args) -> int:
    from exoapp.control.tracking import DEFAULT_HIGH, DEFAULT_LOW, run_tracking

    low = DEFAULT_LOW if args.low is None else args.low
    high = DEFAULT_HIGH if args.high is None else args.high
    if not 0.0 <= low < high <= 1.0:
        raise InputError(f"--low {low:g} --high {high:g}: need 0 <= --low < --high "
                         f"<= 1 (fractions of the supply force, not percent)")
    f_max = args.rate / _TICKS_PER_CYCLE
    if not _MIN_FREQ_HZ <= args.freq <= f_max:
        raise InputError(f"--freq {args.freq:g}: must be in [{_MIN_FREQ_HZ:g}, {f_max:g}] Hz "
                         f"(at least {_TICKS_PER_CYCLE} samples a cycle at the --rate "
                         f"{args.rate:g} Hz loop)")
    res = run_tracking(args.freq, args.low, args.high, controller=args.controller,
                       controller_params=_params(args.param), backend=args.backend,
                       device=args.device, duration_s=args.duration,
                       realtime=args.realtime, rate_hz=args.rate)
    if args.json:
        print_json({k: getattr(res, k) for k in res.__dataclass_fields__})
    else:
        if res.note:
            print(f"note: {res.note}")
        print(f"force tracking, {args.controller}, {res.freq_Hz:g} Hz sine "
              f"{res.low_N:.1f} .. {res.high_N:.1f} N ({res.low:.3g}-{res.high:.3g} of "
              f"supply)")
        print(f"amplitude ratio {res.amplitude_ratio:.3f} ({res.gain_dB:+.2f} dB)")
        print(f"phase lag       {res.phase_lag_deg:.1f} deg")
        print(f"RMS error       {res.rms_error_N:.2f} N ({res.rms_error_pct:.1f}% of span)")
        if res.fault:
            print(f"SAFETY FAULT    {res.fault}")
    return 3 if res.fault else 0
