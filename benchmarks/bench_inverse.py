"""Benchmark: exact vs iterative inverse solver, and force-bank lookup.

Run:  python benchmarks/bench_inverse.py [--n 2000] [--json]

Measures, side by side in one run on the same random states (rectus femoris, knee-only
static optimization, thesis subject, knee in [-pi/2, -pi/4], velocity in [-0.6, 0.6] rad/s):
time per solve (median, p99) of the full exact solve, the exact per-tick fast path, the
iterative thesis method (QP per step, piqp) and a force-bank lookup; and the agreement of
exact and iterative (max |force difference| over all muscles).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
import warnings

import numpy as np


def _pct(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def timed(fn, args_list):
    out = []
    for a in args_list:
        t0 = time.perf_counter_ns()
        fn(*a)
        out.append((time.perf_counter_ns() - t0) / 1e3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000, help="exact solves (iterative: n/10)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from exoapp.model.device import load_device
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.bank import BankKey, build_bank
    from exoapp.optimize.inverse import InverseSolver

    model = load_model()
    leg = LegModel(load_subject())
    inv = InverseSolver(model, leg)
    j = model.index("rectus_femoris")
    rng = np.random.default_rng(0)
    states = [([0.0, rng.uniform(-math.pi / 2, -math.pi / 4), 0.0],
               [0.0, rng.uniform(-0.6, 0.6), 0.0], rng.uniform(50, 900)) for _ in range(a.n)]
    for q, qd, f in states[:50]:  # warm up
        inv.solve("rectus_femoris", f, q, qd)
    t_exact = timed(lambda q, qd, f: inv.solve("rectus_femoris", f, q, qd), states)
    passive = [float(leg.passive_torque(q, qd)[1]) for q, qd, _ in states]
    t_fast = timed(lambda q, p, f: inv.actuator_torque(j, f, q, p),
                   [(q, p, f) for (q, _, f), p in zip(states, passive)])
    n_it = max(20, a.n // 10)
    t_iter = timed(lambda q, qd, f: inv.solve("rectus_femoris", f, q, qd, method="iterative"),
                   states[:n_it])
    worst = 0.0
    for q, qd, f in states[:n_it]:
        e = inv.solve("rectus_femoris", f, q, qd)
        it = inv.solve("rectus_femoris", f, q, qd, method="iterative")
        worst = max(worst, float(np.abs(e.forces_N - it.forces_N).max()))
    dev = load_device()
    bank = build_bank(inv, dev.linkage, "rectus_femoris", lambda k, v: 375.0,
                      BankKey("m", "s", "d", "p"))
    t_bank = timed(lambda k, v: bank.lookup(k, v), [(q[1], qd[1]) for q, qd, _ in states])
    res = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}, "
                   f"Python {platform.python_version()}",
        "n_exact": a.n, "n_iterative": n_it,
        "exact_full_us": {"median": statistics.median(t_exact), "p99": _pct(t_exact, 99)},
        "exact_fast_us": {"median": statistics.median(t_fast), "p99": _pct(t_fast, 99)},
        "iterative_us": {"median": statistics.median(t_iter), "p99": _pct(t_iter, 99)},
        "bank_lookup_us": {"median": statistics.median(t_bank), "p99": _pct(t_bank, 99)},
        "speedup_full": statistics.median(t_iter) / statistics.median(t_exact),
        "speedup_fast": statistics.median(t_iter) / statistics.median(t_fast),
        "max_force_difference_N": worst,
        "bank_worst_fit_error_N": max(bank.worst_error_N),
    }
    if a.json:
        json.dump(res, sys.stdout, indent=1)
        print()
        return 0
    print(f"machine: {res['machine']}")
    print(f"{'method':26s} {'median us':>10s} {'p99 us':>10s}")
    for key, label in (("exact_full_us", "exact (full result)"),
                       ("exact_fast_us", "exact (per-tick path)"),
                       ("iterative_us", "iterative (QP per step)"),
                       ("bank_lookup_us", "force-bank lookup")):
        print(f"{label:26s} {res[key]['median']:10.1f} {res[key]['p99']:10.1f}")
    print(f"speed-up exact/iterative: {res['speedup_full']:.0f}x (full), "
          f"{res['speedup_fast']:.0f}x (per-tick path)")
    print(f"max |force difference| exact vs iterative: {worst:.2e} N")
    print(f"force bank worst fit error: {res['bank_worst_fit_error_N']:.2f} N (cylinder force)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
