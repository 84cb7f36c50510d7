"""Thesis Fig. 9 in simulation: tracking a sinusoidal force between 20% and 80% of the
supply force at a fixed (clamped) rod position.

Thesis PI at 0.25, 0.5, 0.75 and 1 Hz; feedforward_pi at 2 Hz must stay within -3 dB and
45 deg of phase lag. Runs in lockstep (virtual time, as fast as the simulator goes); pass
``--realtime`` for wall-clock pacing. Prints a table; exit status 1 if a requirement fails.

    python benchmarks/bench_tracking.py [--device sim_rig] [--realtime]
"""

from __future__ import annotations

import argparse
import sys
import time

from exoapp.control.tracking import run_tracking

CASES = [("pi", 0.25), ("pi", 0.5), ("pi", 0.75), ("pi", 1.0), ("pi", 2.0),
         ("feedforward_pi", 0.25), ("feedforward_pi", 1.0), ("feedforward_pi", 2.0)]


def requirement(ctrl: str, f: float) -> str | None:
    if ctrl == "pi" and f <= 1.0:
        return "pi<=1Hz: |gain| < 1.5 dB, lag < 20 deg"
    if ctrl == "feedforward_pi" and f == 2.0:
        return "ff 2 Hz: gain > -3 dB, lag < 45 deg"
    return None


def passes(ctrl: str, f: float, r) -> bool:
    if r.fault:
        return False
    if ctrl == "pi" and f <= 1.0:
        return abs(r.gain_dB) < 1.5 and r.phase_lag_deg < 20.0
    if ctrl == "feedforward_pi" and f == 2.0:
        return r.gain_dB > -3.0 and r.phase_lag_deg < 45.0
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None)
    ap.add_argument("--realtime", action="store_true")
    args = ap.parse_args(argv)
    print("Fig. 9 force tracking, clamped rod, 20-80% of supply force "
          f"(device {args.device or 'sim_rig'}, {'real time' if args.realtime else 'lockstep'})")
    print(f"{'controller':15s} {'f (Hz)':>6s} {'ratio':>8s} {'gain dB':>7s} {'lag deg':>8s} "
          f"{'RMS N':>9s} {'RMS %':>7s}  requirement")
    ok = True
    t0 = time.perf_counter()
    for ctrl, f in CASES:
        # the default reference: 20-80 % of supply, the high end lowered to 90 % of the
        # device's force limit where that is lower (thesis_rig)
        r = run_tracking(f, controller=ctrl, device=args.device, realtime=args.realtime)
        if r.note and ctrl == CASES[0][0] and f == CASES[0][1]:
            print(f"note: {r.note}")
        req = requirement(ctrl, f)
        good = passes(ctrl, f, r)
        ok &= good
        verdict = "" if req is None else (("PASS " if good else "FAIL ") + req)
        print(r.row() + "  " + verdict + (f"  fault: {r.fault}" if r.fault else ""))
    print(f"{'all requirements met' if ok else 'REQUIREMENT FAILED'} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
