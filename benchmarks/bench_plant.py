"""Benchmark: the simulated plant (device + virtual subject + EMG + sensors) per 1 ms tick.

Run:  python benchmarks/bench_plant.py [--seconds 20] [--repeats 3] [--json]

What is timed: ``plant.step(command, 0.001)`` + ``plant.sample()``, i.e. everything the
``sim`` backend costs per control tick -- valves, chambers, cylinder, seal friction, leg,
the virtual subject's nervous system (200 Hz), EMG synthesis for the electrode muscle,
sensors with noise/quantization/latency. The controller is *not* timed: a first, untimed
run records the valve commands of a PI force loop holding a 300 N resistance while the
subject does its repetitions; the timed runs reset the plant (same seed: the identical
trajectory) and replay them.

Reported: microseconds per tick (best and median of the repeats, wall clock and process
CPU time) and the real-time factor ``1000 us / (us per tick)``; the requirement is >= 50x
(<= 20 us per tick). The load average is printed too: on a shared machine the wall-clock
figure includes time the process waited for a core, the CPU figure does not.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings


def _record(plant, pi, n, f_ref):
    cmds = []
    s = plant.sample()
    for k in range(n):
        r = f_ref * min(1.0, plant.t / 2.0)
        c = pi.command(r, s.force_N, 0.001)
        cmds.append(c)
        plant.step(c, 0.001)
        s = plant.sample()
    return cmds


def _time(plant, cmds, seed, repeats):
    walls, cpus = [], []
    for _ in range(repeats):
        plant.reset(seed)
        step, sample = plant.step, plant.sample
        w0, c0 = time.perf_counter(), time.process_time()
        for c in cmds:
            step(c, 0.001)
            sample()
        walls.append((time.perf_counter() - w0) / len(cmds) * 1e6)
        cpus.append((time.process_time() - c0) / len(cmds) * 1e6)
    return walls, cpus


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", action="store_true",
                    help="also time: no subject, component path, 3-DOF leg")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from exoapp.model.device import load_device
    from exoapp.sim.config import PlantConfig
    from exoapp.sim.experiments import ForcePI
    from exoapp.sim.plant import SimPlant
    from exoapp.sim.subject import VirtualSubject

    dev = load_device()
    n = int(round(a.seconds * 1000))
    cases = [("knee + subject + EMG + sensors (default)", VirtualSubject(), PlantConfig(), True)]
    if a.variants:
        cases += [("no subject", None, PlantConfig(), True),
                  ("component path (no fused kernel)", VirtualSubject(), PlantConfig(), False),
                  ("3-DOF leg + subject", VirtualSubject(),
                   PlantConfig(mechanics="leg3"), True)]
    results = []
    for label, subj, cfg, kernel in cases:
        plant = SimPlant(dev, subj, cfg, use_kernel=kernel)
        nn = n if cfg.mechanics == "knee" else min(n, 4000)
        cmds = _record(plant, ForcePI.for_device(dev), nn, -300.0)
        walls, cpus = _time(plant, cmds, cfg.seed, a.repeats)
        st = plant.state()
        results.append({
            "case": label, "ticks": nn,
            "wall_us_best": min(walls), "wall_us_median": statistics.median(walls),
            "cpu_us_best": min(cpus), "cpu_us_median": statistics.median(cpus),
            "realtime_factor_wall": 1000.0 / min(walls),
            "realtime_factor_cpu": 1000.0 / min(cpus),
            "repetitions_done": st.repetitions_done, "substeps_last": st.substeps})
    try:
        load = os.getloadavg()
    except OSError:  # pragma: no cover
        load = (math.nan,) * 3
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
                      f"{platform.system()}, Python {platform.python_version()}",
           "load_average": list(load), "results": results}
    if a.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return 0
    print(f"machine: {out['machine']}; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'case':44s} {'wall us/tick':>13s} {'cpu us/tick':>12s} {'x real time':>12s}")
    for r in results:
        print(f"{r['case']:44s} {r['wall_us_best']:7.1f} ({r['wall_us_median']:5.1f}) "
              f"{r['cpu_us_best']:6.1f} ({r['cpu_us_median']:5.1f}) "
              f"{r['realtime_factor_wall']:6.1f} (cpu {r['realtime_factor_cpu']:.1f})")
    r = results[0]
    ok = r["realtime_factor_wall"] >= 50.0
    print(f"plant at 1 kHz: {r['wall_us_best']:.1f} us per 1 ms tick = "
          f"{r['realtime_factor_wall']:.1f}x real time (wall clock, best of {a.repeats}); "
          f"{r['realtime_factor_cpu']:.1f}x by process CPU time -> requirement 50x "
          f"{'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
