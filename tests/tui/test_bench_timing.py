"""benchmarks/bench_loop_timing_tui.py: the lateness arithmetic on a hand-made recording,
and a 2 s real-time session started through the real console, which yields per-tick
timing numbers while the console redraws. No timing thresholds here: the benchmark
measures speed, these tests only check that it measures what it says."""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import pytest

from exoapp.session.codes import State
from exoapp.session.recorder import Recorder

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_loop_timing_tui.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_loop_timing_tui", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_lateness_counts_from_the_earliest_deadline_not_served(bench, tmp_path):
    cols = ["t_s", "state", "tick_deadline_s", "tick_start_s", "tick_end_s"]
    rec = Recorder(tmp_path / "s", cols, {"loop_rate_Hz": 1000.0})
    # ticks on a 1 ms grid, 10 us late; the 4th overran, deadlines 4 and 5 ms were skipped
    deadlines = [0.000, 0.001, 0.002, 0.003, 0.006, 0.007]
    starts = [d + 10e-6 for d in deadlines]
    starts[4] = 0.0062                 # served 6 ms, but 4 ms was the earliest not served
    ends = [s + 50e-6 for s in starts]
    ends[3] = 0.0059
    for d, s, e in zip(deadlines, starts, ends):
        rec.append([s, float(int(State.TRACK)), d, s, e])
    rec.close()
    r = bench.tick_timing(tmp_path / "s")
    assert r["ticks"] == 6 and r["skipped"] == 2
    assert r["max"] == pytest.approx(2200.0, abs=0.01)        # 6.2 ms - 4 ms
    assert r["n_late1ms"] == 1 and r["late1ms"] == pytest.approx(20.0)   # 1 of 5 judged
    assert r["p50"] == pytest.approx(10.0, abs=0.01)
    assert r["worst"][0][0] == pytest.approx(0.0062) and r["outcome"] == "completed"


def _skip_if_stalled(why: str) -> None:
    if "plugin_budget" in why or "overrun" in why:
        pytest.skip(f"the machine stalled the real-time loop: {why}")


@pytest.mark.realtime
@pytest.mark.timeout(180)
def test_console_run_measures_the_loop_while_the_console_redraws(bench, tmp_path):
    before = os.sched_getaffinity(0)
    try:
        r = bench.run_console(2.0, tmp_path, rt=True)
    except bench.RunFailed as e:     # a stall of the machine faulted the real-time loop
        _skip_if_stalled(str(e))
        raise
    assert os.sched_getaffinity(0) == before          # the benchmark undoes its pinning
    if r["outcome"] == "fault":      # a stall after the measured loop time (it is recorded)
        _skip_if_stalled(r["fault"] or "")
    assert r["outcome"] == "aborted" and r["complete"]
    assert r["loop_s"] >= 2.0 and r["ticks"] >= 2000   # 1 kHz, every tick recorded
    assert all(math.isfinite(r[k]) for k in ("p50", "p99", "p999", "max", "late1ms"))
    assert r["frames"] > 0 and r["telemetry"] > 0
    assert "Hz" in r["ui"] and "redrew the charts" in r["ui"]
    assert bench.row("console", r).startswith("console ")
