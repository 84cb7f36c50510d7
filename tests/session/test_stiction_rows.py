"""The in-session stiction test's ticks are in the recording (exoapp.session.stiction_rows):
they were not - what the valves did to the leg during it was lost (a new user's finding:
no sample ever had state CALIBRATE_STICTION)."""

from __future__ import annotations

import numpy as np
import pytest

from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol
from exoapp.session.run import run_session
from exoapp.session.samples import read_session


def test_the_stiction_tests_ticks_precede_the_session_at_negative_times(tmp_path):
    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1)
    assert res.outcome == "completed"
    d = read_session(res.directory)
    st, t = d.column("state"), d.column("t_s")
    cal = st == int(State.CALIBRATE_STICTION)
    n = int(cal.sum())
    # as long as the test ran (cal_s), one row a tick, all before the session's
    assert abs(n * 1e-3 - res.calibration_s) < 0.01, (n, res.calibration_s)
    assert cal[:n].all() and not cal[n:].any()
    assert np.all(np.diff(t) > 0) and t[n - 1] < 0.0 <= t[n]
    assert t[n - 1] == -1e-3 or abs(t[n - 1] + 1e-3) < 1e-9
    for c in ("tick_deadline_s", "tick_start_s", "tick_end_s"):
        assert d.column(c)[n - 1] < 0.0 <= d.column(c)[n]
    # the saw-tooth pushed and pulled: the valves left their centre, the load cell saw it
    va = d.column("valve_a_V")[cal]
    assert va.max() > 5.05 and va.min() < 4.95
    assert np.abs(d.column("force_N")[cal]).max() > 20.0
    assert np.isfinite(d.column("f_true_rectus_femoris")[cal]).all()   # ground truth too
    assert d.complete and not d.problems


def test_what_the_session_has_not_begun_is_nan_and_the_sto_keeps_to_the_session(tmp_path):
    """The planner's and estimator's columns read 0 in the test's rows (an sto export
    then held 2301 rows of all-zero 'predicted' forces before the session)."""
    from exoapp.session.export import export_sto

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1)
    d = read_session(res.directory)
    cal = d.column("state") == int(State.CALIBRATE_STICTION)
    for c in ("knee_angle_rad", "desired_muscle_force_N", "predicted_muscle_force_N",
              "desired_actuator_force_N", "f_pred_rectus_femoris", "emg_env_rectus_femoris"):
        assert np.isnan(d.column(c)[cal]).all(), c
        assert np.isfinite(d.column(c)[~cal]).any(), c
    assert np.isfinite(d.column("force_N")[cal]).all()         # what was measured stays
    n_forces = export_sto(d, tmp_path / "f.sto", "forces")
    n_angles = export_sto(d, tmp_path / "a.sto", "angles")
    assert n_forces == n_angles == int((~cal).sum())


def _offset_load_cell_session(tmp_path, limits: str):
    """quick_demo on a simulator whose load cell reads 400 N too much (an offset), with
    ``limits`` added to its [limits] table."""
    from pathlib import Path

    from tests.session.quick import sim_backend

    text = Path(load_protocol("quick_demo").source).read_text()
    assert "\n[limits]\n" in text
    tmp_path.mkdir()
    proto = tmp_path / "p.toml"
    proto.write_text(text.replace("\n[limits]\n", f"\n[limits]\n{limits}\n"))
    p = load_protocol(proto)
    backend = sim_backend(p)
    backend.plant.inject_fault("force_N", "spike", start_s=0.0, duration_s=1e6,
                               magnitude=400.0, probability=1.0)
    try:
        return run_session(p, backend=backend, out_dir=tmp_path / "out", seed=1,
                           max_duration_s=3.0)
    finally:
        backend.close()


def test_the_protocols_load_cell_bound_holds_in_the_stiction_test_too(tmp_path):
    """[limits] force_mismatch_N reached the session's supervisor only: a rig whose
    commissioning widened it still failed the stiction test on the device's bound."""
    res = _offset_load_cell_session(tmp_path / "a", "")
    assert res.outcome == "calibration_failed"
    assert [f["cause"] for f in res.faults] == ["force_mismatch"]
    d = read_session(res.directory)
    flagged = d.column("t_s")[d.column("safety_flags") > 0]
    # the fault's time is the recording's: that of its first flagged row
    assert res.faults[0]["t_s"] == pytest.approx(flagged[0], abs=1.5e-3)
    res = _offset_load_cell_session(tmp_path / "b", "force_mismatch_N = 1000.0")
    assert res.outcome != "calibration_failed", res

