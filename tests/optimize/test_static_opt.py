import math

import numpy as np
import pytest

from exoapp.errors import InfeasibleTarget, InputError
from exoapp.optimize.static_opt import StaticOptimizer

Q90 = [0.0, -math.pi / 2, 0.0]


def test_seed_sanity_values(model):
    """SEED-NOTES 2: -128 N m at the knee, bent 90 deg: RF ~200 N, vasti ~4790 N."""
    so = StaticOptimizer(model)
    for method in ("dual", "qp"):
        f = so.solve(Q90, [0, -128, 0], method=method).forces_N
        assert f[model.index("rectus_femoris")] == pytest.approx(200, abs=1.0)
        assert f[model.index("vasti")] == pytest.approx(4790, abs=5.0)
    lo, hi = so.capacity(Q90)[1]
    assert lo == pytest.approx(-161.4, abs=0.2)
    lo45 = so.capacity([0, -math.pi / 4, 0])[1][0]
    assert lo45 == pytest.approx(-245, abs=2)


def test_forces_split_in_proportion_to_arm_times_fmax_squared(model):
    so = StaticOptimizer(model)
    f = so.solve(Q90, [0, -100, 0]).forces_N
    a = model.moment_arms(Q90)[1]
    i, j = model.index("rectus_femoris"), model.index("vasti")
    ratio = (a[j] * model.f_max[j] ** 2) / (a[i] * model.f_max[i] ** 2)
    assert f[j] / f[i] == pytest.approx(ratio, rel=1e-9)


@pytest.mark.parametrize("joints", [("knee",), ("hip", "knee"), ("knee", "ankle"),
                                    ("hip", "knee", "ankle")])
def test_dual_equals_qp(model, joints):
    so = StaticOptimizer(model, joints)
    rng = np.random.default_rng(1)
    for _ in range(40):
        q = [rng.uniform(-0.4, 1.0), rng.uniform(-2.0, 0.0), rng.uniform(-0.8, 0.5)]
        cap = so.capacity(q)
        tau = np.array([rng.uniform(0.6 * c[0], 0.6 * c[1]) for c in cap])
        try:
            ref = so.solve(q, tau, method="qp")
        except InfeasibleTarget:
            continue
        got = so.solve(q, tau, method="dual")
        np.testing.assert_allclose(got.forces_N, ref.forces_N, atol=0.05)
        np.testing.assert_allclose(got.torque_Nm[so.rows], tau[so.rows], atol=1e-6)
        assert np.all(got.forces_N >= 0) and np.all(got.forces_N <= model.f_max + 1e-9)


def test_infeasible_torque_states_range(model):
    so = StaticOptimizer(model)
    with pytest.raises(InfeasibleTarget) as e:
        so.solve(Q90, [0, -300, 0])
    assert "[-161.43, 124.07]" in str(e.value)
    assert e.value.attainable == pytest.approx((-161.43, 124.07), abs=0.01)


def test_bad_joints_and_torques(model):
    with pytest.raises(InputError):
        StaticOptimizer(model, ("elbow",))
    with pytest.raises(InputError):
        StaticOptimizer(model).solve(Q90, [0, float("nan"), 0])
