import math

import numpy as np
import pytest

from exoapp.errors import InputError
from exoapp.model.leg import LegModel
from exoapp.model.subject import load_subject
from exoapp.optimize.inverse import InverseSolver
from exoapp.optimize.static_opt import StaticOptimizer


@pytest.fixture(scope="module")
def leg():
    return LegModel(load_subject())


def test_sanity_value_massless(model):
    r = InverseSolver(model).solve("rectus_femoris", 200, [0, -math.pi / 2, 0])
    assert r.status == "ok"
    assert r.muscle_torque_Nm[1] == pytest.approx(-127.8, abs=0.1)
    assert r.actuator_torque_Nm == pytest.approx(127.8, abs=0.1)  # resists extension
    assert r.forces_N[model.index("vasti")] == pytest.approx(4786, abs=5)


def test_forward_static_optimization_reproduces_target(model, leg):
    """The torque the inverse returns, fed to the static optimization, gives f_d."""
    inv = InverseSolver(model, leg)
    so = StaticOptimizer(model)
    for knee in np.linspace(-2.0, -0.1, 12):
        for fd in (50.0, 375.0, 800.0):
            q, qd = [0, knee, 0], [0, 0.4, 0]
            r = inv.solve("rectus_femoris", fd, q, qd)
            tau_m = -r.passive_torque_Nm - np.array([0, r.actuator_torque_Nm, 0])
            f = so.solve(q, tau_m).forces_N
            assert f[model.index("rectus_femoris")] == pytest.approx(fd, abs=1e-6)


def test_exact_and_iterative_agree_on_dense_grid(model, leg):
    inv = InverseSolver(model, leg)
    worst = 0.0
    for knee in np.linspace(-2.05, -0.05, 21):
        for fd in (0.0, 1.0, 50.0, 200.0, 462.5, 800.0, 999.0, 1000.0, 1300.0):
            q = [0.0, knee, 0.0]
            a = inv.solve("rectus_femoris", fd, q, [0, 0.3, 0], method="exact")
            b = inv.solve("rectus_femoris", fd, q, [0, 0.3, 0], method="iterative")
            assert a.status == b.status
            worst = max(worst, float(np.abs(a.forces_N - b.forces_N).max()))
            assert a.actuator_torque_Nm == pytest.approx(b.actuator_torque_Nm, abs=1e-3)
    assert worst < 0.1


def test_every_muscle_and_two_constrained_joints_agree(model):
    inv = InverseSolver(model, constrained_joints=("hip", "knee"))
    inv1 = InverseSolver(model)
    for name in model.names:
        for q in ([0.3, -1.2, 0.0], [0.0, -0.6, 0.1], [0.9, -1.8, -0.3]):
            for fd in (30.0, 300.0):
                for solver in (inv, inv1):
                    a = solver.solve(name, fd, q, method="exact")
                    b = solver.solve(name, fd, q, method="iterative")
                    assert a.status == b.status, (name, q, fd)
                    assert a.achieved_force_N == pytest.approx(b.achieved_force_N, abs=0.1)
                    np.testing.assert_allclose(a.forces_N, b.forces_N, atol=0.1)


def test_unattainable_returns_nearest(model):
    inv = InverseSolver(model)
    r = inv.solve("rectus_femoris", 1500, [0, -1.0, 0])
    assert r.status == "unattainable" and r.achieved_force_N == pytest.approx(1000)
    r = inv.solve("soleus", 100, [0, -1.0, 0])  # does not cross the knee
    assert r.status == "unattainable" and r.achieved_force_N == 0.0
    r = inv.solve("rectus_femoris", -5, [0, -1.0, 0])
    assert r.status == "unattainable" and r.achieved_force_N == 0.0
    two = InverseSolver(model, constrained_joints=("hip", "knee"))
    r = two.solve("gluteus", 100, [0.3, -1.0, 0])  # nothing can cancel it at the hip
    assert r.status == "unattainable" and r.achieved_force_N == pytest.approx(0, abs=1e-6)


def test_unattainable_with_two_constrained_joints_is_the_nearest_force_both_ways(model, leg):
    """Beyond what the hip and knee rows let the target muscle have, both methods return
    the nearest attainable force: the exact method returned the best of its 401 samples
    (0.2 N short), the iterative one the best of its 41 (2 N short): 132.55 vs 130.72 N
    for 375 N of rectus femoris at the seated posture, 90 deg knee."""
    two = InverseSolver(model, leg, constrained_joints=("hip", "knee"))
    q = [math.pi / 2, -math.pi / 2, 0.0]
    a = two.solve("rectus_femoris", 375.0, q, method="exact")
    b = two.solve("rectus_femoris", 375.0, q, method="iterative")
    assert a.status == b.status == "unattainable"
    assert a.achieved_force_N == pytest.approx(b.achieved_force_N, abs=0.01)
    assert a.actuator_torque_Nm == pytest.approx(b.actuator_torque_Nm, abs=0.05)
    # ... and nothing nearer exists: no torque of a fine sweep gives more
    so = StaticOptimizer(model, constrained_joints=("hip", "knee"))
    j = model.index("rectus_femoris")
    best = 0.0
    for tau_act in np.linspace(a.actuator_torque_Nm - 2.0, a.actuator_torque_Nm + 2.0, 81):
        tau_m = -a.passive_torque_Nm - np.array([0.0, tau_act, 0.0])
        best = max(best, so.solve(q, tau_m).forces_N[j])
    assert best <= a.achieved_force_N + 1e-3


def test_fast_path_equals_full_solve(model, leg):
    inv = InverseSolver(model, leg)
    j = model.index("rectus_femoris")
    for knee in np.linspace(-2.0, -0.1, 9):
        q = [0.0, knee, 0.0]
        r = inv.solve("rectus_femoris", 300, q)
        tau, f = inv.actuator_torque(j, 300.0, q, float(r.passive_torque_Nm[1]))
        assert tau == pytest.approx(r.actuator_torque_Nm, abs=1e-9) and f == 300.0


def test_per_tick_paths_honour_the_passive_torque_with_two_constrained_joints(model, leg):
    """With hip and knee constrained the per-tick paths fall back to the full solve; the
    actuated joint's passive torque the caller gives (velocity terms, joint viscosity) is
    still the actuator's to supply, not the zero-velocity one of the fallback."""
    inv = InverseSolver(model, leg, constrained_joints=("hip", "knee"))
    j, q, qd = model.index("rectus_femoris"), [0.2, -1.2, 0.0], [0.0, 0.6, 0.0]
    r = inv.solve("rectus_femoris", 300, q, qd)
    p_act = float(r.passive_torque_Nm[1])
    assert p_act != pytest.approx(float(inv.solve("rectus_femoris", 300, q)
                                        .passive_torque_Nm[1]))   # qd matters here
    tau, f = inv.actuator_torque(j, 300.0, q, p_act)
    assert tau == pytest.approx(r.actuator_torque_Nm, abs=1e-6) and f == pytest.approx(300)
    tau2, forces = inv.tick_forces(j, 300.0, q, p_act)
    assert tau2 == pytest.approx(r.actuator_torque_Nm, abs=1e-6)
    assert forces[j] == pytest.approx(300, abs=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    (dict(muscle="deltoid"), "unknown muscle 'deltoid'"),
    (dict(force_N=float("nan")), "finite"),
    (dict(force_N=float("inf")), "finite"),
    (dict(q=[0, 0.7, 0]), "knee angle 0.7"),
    (dict(q=[0, float("nan"), 0]), "finite"),
    (dict(qd=[0, float("inf"), 0]), "finite"),
])
def test_bad_input(model, kwargs, match):
    args = dict(muscle="rectus_femoris", force_N=200.0, q=[0, -1, 0], qd=[0, 0, 0])
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        InverseSolver(model).solve(**args)


def test_actuated_joint_must_be_constrained(model):
    with pytest.raises(InputError, match="constrained"):
        InverseSolver(model, constrained_joints=("hip",), actuated_joint="knee")


def test_forces_for_torque_is_the_static_optimum_up_to_and_beyond_capacity(model, leg):
    """Indirect mode's per-tick forward solve equals the QP of the static optimization,
    within the muscles' capacity; beyond it every muscle of that sign saturates."""
    inv = InverseSolver(model, leg)
    so = StaticOptimizer(model)
    f_max = np.array([m.f_max_N for m in model.muscles])
    for knee in np.linspace(-2.0, -0.1, 7):
        q = [0.0, knee, 0.0]
        arms = model.moment_arms(q)[1]
        cap_lo = float(np.minimum(arms * f_max, 0).sum())
        cap_hi = float(np.maximum(arms * f_max, 0).sum())
        for tau in np.linspace(0.98 * cap_lo, 0.98 * cap_hi, 9):
            f = np.array(inv.forces_for_torque(q, tau))
            ref = so.solve(q, [0.0, tau, 0.0], method="qp").forces_N
            assert np.allclose(f, ref, atol=1e-3 * max(1.0, abs(tau)))
            assert float(arms @ f) == pytest.approx(tau, abs=1e-6)
        for tau, cap, sign in ((2 * cap_lo, cap_lo, -1), (2 * cap_hi, cap_hi, 1)):
            f = np.array(inv.forces_for_torque(q, tau))
            assert float(arms @ f) == pytest.approx(cap, rel=1e-9)
            engaged = arms * sign > 0
            assert np.allclose(f[engaged], f_max[engaged]) and np.all(f[~engaged] == 0)
