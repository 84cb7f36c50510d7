"""The documented accuracy check: plant (1 ms fixed step) vs tight solve_ivp."""

from exoapp.sim.reference import accuracy_check


def test_clamped_pressures_match_the_reference(sim_rig):
    r = accuracy_check(sim_rig, "clamped", duration_s=0.6)
    assert r.max_pressure_error_rel < 0.005          # < 0.5% of supply gauge
    assert r.max_force_error_N < 0.005 * 6000
    assert r.final_mass_error_rel < 0.01


def test_knee_mode_matches_the_reference(sim_rig):
    r = accuracy_check(sim_rig, "knee", duration_s=1.0)
    assert r.max_pressure_error_rel < 0.005
    assert r.max_knee_error_rad < 3e-3


def test_error_shrinks_with_the_step(thesis_rig):
    """The largest error sits where a chamber arrives at the supply pressure (the unchoked
    flow ~ sqrt(Ps - P) gets there in finite time, the exponential update asymptotically);
    a finer step shrinks it."""
    coarse = accuracy_check(thesis_rig, "clamped", duration_s=0.3, dt_s=1e-3)
    fine = accuracy_check(thesis_rig, "clamped", duration_s=0.3, dt_s=2.5e-4)
    assert coarse.max_pressure_error_rel < 0.005
    assert fine.max_pressure_error_Pa < 0.5 * coarse.max_pressure_error_Pa
