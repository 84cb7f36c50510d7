"""benchmarks/error_budget.py: the parts of the target-force error add up to the true
error (the split is exact, not a fit), and a perfect cylinder and plan leave less."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "error_budget.py"


def _module():
    spec = importlib.util.spec_from_file_location("error_budget", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_error_budget_parts_add_up_to_the_true_error():
    from exoapp.session.protocol import load_protocol

    mod = _module()
    r = mod._run_set(load_protocol("thesis_table4"), 2, reps=1, seed=0,   # set 3, 375 N
                     bins=5)
    assert r["outcome"] == "completed" and r["n"] > 500
    # all parts together reproduce the ground truth's error sample by sample
    assert r["model_pct"] == pytest.approx(r["rms_error_pct"], rel=1e-3)
    assert r["median_abs_error_pct"] < r["rms_error_pct"]
    for k in ("actuator_pct", "inertia_pct", "plan_pct", "residual_pct"):
        assert r[k] > 0
    # the leg's own acceleration is what is left with a perfect cylinder and plan
    assert r["perfect_actuator_and_plan_pct"] < r["rms_error_pct"]
    assert r["perfect_actuator_and_plan_pct"] > 0.5 * r["inertia_pct"]
    # over the range of motion: five parts of it, from the stroke's start, that hold every
    # sample and whose errors recombine into the set's
    rows = r["by_position"]
    assert len(rows) == 5 and sum(b["n"] for b in rows) == r["n"]
    assert rows[0]["knee_from_rad"] == pytest.approx(-1.5707963267948966)
    assert rows[-1]["knee_to_rad"] == pytest.approx(-0.7853981633974483)
    assert sum(b["share_of_squared_error"] for b in rows) == pytest.approx(1.0)
    ms = sum(b["n"] * b["error_rms_pct"] ** 2 for b in rows) / r["n"]
    assert ms ** 0.5 == pytest.approx(r["rms_error_pct"], rel=1e-9)


def test_error_budget_rejects_bad_sets(capsys):
    mod = _module()
    assert mod.main(["--sets", "0,12"]) == 2
    assert "--sets" in capsys.readouterr().err
    assert mod.main(["--sets", "x"]) == 2
    assert mod.main(["--bins", "-1"]) == 2
    assert "--bins" in capsys.readouterr().err


def test_what_if_ideal_actuator_and_rod_encoder(tmp_path):
    """The what-if run: with the planned force applied exactly and the rod measured, the
    constant 200 N set tracks within 1.5 % (as built it is ~4 %), and the cylinder's part
    of the error is gone."""
    from exoapp.model.device import load_device
    from exoapp.session.protocol import load_protocol

    mod = _module()
    p = mod._rod_encoder(load_protocol("thesis_table4"), str(tmp_path))
    sensor = load_device(p.device).sensors.position
    assert (sensor.rate_Hz, sensor.noise_m, sensor.latency_s) == (1000.0, 2e-5, 0.0)
    assert p.backend_options["plant"]["position_measures"] == "rod"
    r = mod._run_set(p, 0, reps=1, seed=0, ideal=True)
    assert r["outcome"] == "completed", r
    assert r["rms_error_pct"] < 1.5 and r["actuator_pct"] < 1.5


def test_inertia_oracle_through_the_real_cylinder_is_planned_and_costs_accuracy():
    """Without --ideal-actuator the oracle's inertia torque goes into the plan for the real
    cylinder (README "Known limits": it destabilizes the leg-cylinder loop). Two
    repetitions: the first stroke starts at the range's start, inside the scored range, and
    its start transient alone weighed as much as the oracle's cost in one."""
    from exoapp.session.protocol import load_protocol

    mod = _module()
    p = load_protocol("thesis_table4")
    base = mod._run_set(p, 2, reps=2, seed=0)
    r = mod._run_set(p, 2, reps=2, seed=0, oracle=0.8)
    assert r["n"] > 0 and base["outcome"] == "completed"
    assert r["outcome"] != "completed" or r["rms_error_pct"] > 1.5 * base["rms_error_pct"]
