"""Benchmark: the whole Table 4 protocol for N virtual subjects, headless, on the simulator.

Run:  python benchmarks/bench_table4.py [--subjects 3] [--perturb 0] [--out DIR]
      python benchmarks/bench_table4.py --subjects 1 --backend can --emulate   (over CAN)
      python benchmarks/bench_table4.py --perturb 0.1 --with-nominal   (model error's cost)

Prints the wall time of the batch (parallel processes, one per subject), the simulated time,
and the report's headline numbers: per-set RMS error of the true target-muscle force and
the direct/indirect spread ratio. The issue's target: 3 subjects in at most 60 s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--subjects", type=int, default=3)
    ap.add_argument("--perturb", type=float, default=0.0)
    ap.add_argument("--with-nominal", action="store_true",
                    help="with --perturb: also run each subject's nominal twin and print "
                         "what the model error costs")
    ap.add_argument("--protocol", default="thesis_table4")
    ap.add_argument("--out", default=None)
    ap.add_argument("--backend", default=None, help="e.g. can (with --emulate)")
    ap.add_argument("--emulate", action="store_true",
                    help="run over the CAN actuator-box emulator on the virtual bus")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    from exoapp.session.batch import run_batch
    from exoapp.session.protocol import load_protocol
    from exoapp.session.report import write_report

    out = Path(a.out or tempfile.mkdtemp(prefix="bench_table4_"))
    p = load_protocol(a.protocol)
    t0 = time.perf_counter()
    results = run_batch(p.source, subjects=a.subjects, seed=0, out_dir=out,
                        perturb=a.perturb, backend=a.backend, emulate=a.emulate,
                        show_progress=False, with_nominal=a.with_nominal)
    t_batch = time.perf_counter() - t0
    t1 = time.perf_counter()
    summary = write_report(out, figures=False)
    t_report = time.perf_counter() - t1
    comb = summary.get("combined", {})
    res = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
                   f"Python {platform.python_version()}",
        "subjects": a.subjects, "perturb": a.perturb, "wall_batch_s": t_batch,
        "wall_report_s": t_report,
        "outcomes": [r["outcome"] for r in results],
        "sim_time_s": [r["sim_time_s"] for r in results],
        "sets": [{k: s.get(k) for k in ("index", "profile", "mode", "rms_error_pct",
                                        "curve_rms_error_pct", "abs_error_median_pct",
                                        "abs_error_p90_pct")}
                 for s in comb.get("sets", [])],
        "direct_indirect": comb.get("direct_indirect", []),
        "perturbation": summary.get("perturbation"),
        "out": str(out),
    }
    if a.json:
        json.dump(res, sys.stdout, indent=1, default=str)
        print()
        return 0
    print(f"machine: {res['machine']}")
    cohort = f"perturbed {a.perturb}" if a.perturb else "true model = controller model"
    print(f"{a.subjects} subjects ({cohort}): "
          f"batch {t_batch:.1f} s wall (+ report {t_report:.1f} s), outcomes {res['outcomes']}, "
          f"simulated {sum(res['sim_time_s']):.0f} s in all")
    for s in res["sets"]:
        print(f"  set {s['index']:>2}: {s['profile']:<12s} {s['mode']:<8s} "
              f"RMS error of the true target force {s['rms_error_pct']:.1f} % "
              f"(mean curve over the ROM {s['curve_rms_error_pct']:.1f} %)")
    for d in res["direct_indirect"]:
        print(f"  direct/indirect spread of the target force: {d.get('force_spread_ratio'):.3f} "
              f"(EMG {d.get('emg_spread_ratio'):.3f})")
    cmp = res["perturbation"]
    if cmp and cmp["n_nominal"]:
        from exoapp.session.perturbation import fmt_factors, fmt_value
        print(f"  (the lines above pool perturbed and nominal subjects) model perturbations: "
              f"{cmp['n_perturbed']} perturbed subjects "
              f"(f_max {fmt_factors(cmp['f_max_factors'])}) "
              f"vs their {cmp['n_nominal']} nominal twins:")
        for r in cmp["sets"]:
            print(f"    set {r['index']:>2} {r['mode']:<8s} RMS error "
                  f"{fmt_value(r['rms_error_pct_nominal'])} -> "
                  f"{fmt_value(r['rms_error_pct_perturbed'])}, "
                  f"mean curve {fmt_value(r['curve_rms_error_pct_nominal'])} -> "
                  f"{fmt_value(r['curve_rms_error_pct_perturbed'])}")
        for d in cmp["direct_indirect"]:
            print("    direct/indirect spread "
                  f"{fmt_value(d['force_spread_ratio_nominal'], 3, '')} -> "
                  f"{fmt_value(d['force_spread_ratio_perturbed'], 3, '')}")
    print(f"sessions in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
