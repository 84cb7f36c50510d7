"""Leg dynamics (exoapp.model.leg): proofs of the derived equations of motion.

Sign reminder (docs/conventions.md): q CCW, torques clockwise positive, so a joint torque's
generalized force is -tau and ``tau_applied + passive = -M qdd``.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from exoapp.model.leg import STANDARD_GRAVITY, LegModel
from exoapp.model.subject import load_subject

G = STANDARD_GRAVITY
SUBJECT = load_subject()
TH, SH, FT = SUBJECT.thigh, SUBJECT.shank, SUBJECT.foot
DELTA = FT.com_angle_rad
RNG = np.random.default_rng(20240611)
# Random postures within (and a bit beyond) the anatomical range, plus random rates.
QS = np.column_stack([RNG.uniform(-1.0, 2.2, 40), RNG.uniform(-2.5, 0.2, 40),
                      RNG.uniform(-0.9, 0.6, 40)])
QDS = RNG.uniform(-4.0, 4.0, (40, 3))


@pytest.fixture(scope="module")
def leg() -> LegModel:
    return LegModel(SUBJECT)


# --------------------------------------------------------------- independent Lagrangian
def lagrangian_energy(leg: LegModel, q, qd, h: float = 1e-6) -> float:
    """T + V from the COM positions only: velocities by finite differences along qd."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    r = leg.com_positions(q)
    v = (leg.com_positions(q + h * qd) - leg.com_positions(q - h * qd)) / (2 * h)
    w = np.cumsum(qd)  # absolute angular rates of thigh, shank, foot
    m = np.array([TH.mass_kg, SH.mass_kg, FT.mass_kg])
    inertia = np.array([TH.inertia_kgm2, SH.inertia_kgm2, FT.inertia_kgm2])
    return float(0.5 * np.sum(m * np.sum(v * v, axis=1)) + 0.5 * np.sum(inertia * w * w)
                 + leg.g_mps2 * np.sum(m * r[:, 1]))


def fd_mass(leg: LegModel, q) -> np.ndarray:
    """M from energy() by polarization (T is exactly quadratic in qd)."""
    def kin(qd):
        return leg.energy(q, qd) - leg.energy(q, np.zeros(3))
    e = np.eye(3)
    M = np.empty((3, 3))
    for i in range(3):
        M[i, i] = 2 * kin(e[i])
        for j in range(i):
            M[i, j] = M[j, i] = kin(e[i] + e[j]) - kin(e[i]) - kin(e[j])
    return M


def fd_passive(leg: LegModel, q, qd, h: float = 1e-5) -> np.ndarray:
    """dV/dq + c from energy(): c_i = (dM_ij/dq_k - 1/2 dM_jk/dq_i) qd_j qd_k."""
    q, qd = np.asarray(q, float), np.asarray(qd, float)
    dM = np.empty((3, 3, 3))  # dM[k] = dM/dq_k
    dV = np.empty(3)
    for k in range(3):
        dq = np.zeros(3)
        dq[k] = h
        dM[k] = (fd_mass(leg, q + dq) - fd_mass(leg, q - dq)) / (2 * h)
        dV[k] = (leg.energy(q + dq, np.zeros(3)) - leg.energy(q - dq, np.zeros(3))) / (2 * h)
    mdot = np.einsum("kij,k->ij", dM, qd)
    c = mdot @ qd - 0.5 * np.einsum("ijk,j,k->i", dM, qd, qd)
    return dV + c


# --------------------------------------------------------------- mass matrix
def test_mass_matrix_symmetric_positive_definite(leg):
    for q in QS:
        M = leg.mass_matrix(q)
        assert M.shape == (3, 3)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 1e-4


def test_energy_matches_position_based_lagrangian(leg):
    for q, qd in zip(QS, QDS):
        assert leg.energy(q, qd) == pytest.approx(lagrangian_energy(leg, q, qd), rel=1e-8)


def test_mass_matrix_matches_energy(leg):
    for q in QS:
        np.testing.assert_allclose(leg.mass_matrix(q), fd_mass(leg, q), rtol=1e-10,
                                   atol=1e-12)


def test_passive_torque_matches_finite_difference_lagrangian(leg):
    for q, qd in zip(QS[:15], QDS[:15]):
        np.testing.assert_allclose(leg.passive_torque(q, qd), fd_passive(leg, q, qd),
                                   rtol=1e-6, atol=1e-6)


def test_mass_matrix_hanging_straight_by_hand(leg):
    # q = 0 except the ankle at -delta: every COM on the vertical line below the hip
    # except that the foot COM is straight below the ankle -> M_aa = I3 + m3 a3^2 and the
    # hip term is the parallel-axis sum about the hip.
    q = [0.0, 0.0, -DELTA]
    M = leg.mass_matrix(q)
    m1, m2, m3 = TH.mass_kg, SH.mass_kg, FT.mass_kg
    L1, L2, a1, a2, a3 = TH.length_m, SH.length_m, TH.com_m, SH.com_m, FT.com_m
    hip = (TH.inertia_kgm2 + m1 * a1**2 + SH.inertia_kgm2 + m2 * (L1 + a2)**2
           + FT.inertia_kgm2 + m3 * (L1 + L2 + a3)**2)
    knee = SH.inertia_kgm2 + m2 * a2**2 + FT.inertia_kgm2 + m3 * (L2 + a3)**2
    ankle = FT.inertia_kgm2 + m3 * a3**2
    assert M[0, 0] == pytest.approx(hip, rel=1e-12)
    assert M[1, 1] == pytest.approx(knee, rel=1e-12)
    assert M[2, 2] == pytest.approx(ankle, rel=1e-12)


# --------------------------------------------------------------- gravity
def test_gravity_zero_when_all_coms_below_their_joints(leg):
    # The foot COM is off the shank axis, so q = 0 is NOT an equilibrium; with the ankle
    # at -delta the foot COM hangs straight below the ankle and every torque vanishes.
    np.testing.assert_allclose(leg.gravity([0.0, 0.0, -DELTA]), 0.0, atol=1e-12)
    t = G * FT.mass_kg * FT.com_m * math.sin(DELTA)  # foot COM forward: plantarflexes
    np.testing.assert_allclose(leg.gravity([0.0, 0.0, 0.0]), [t, t, t], rtol=1e-12)
    assert t > 0


def test_gravity_knee_bent_90_standing(leg):
    # hip 0, knee -pi/2: shank horizontal pointing backwards; gravity extends the knee,
    # i.e. a NEGATIVE joint torque. Foot COM lever arm about the knee: L2 + a3 cos(delta).
    lever_foot = SH.length_m + FT.com_m * math.cos(DELTA)
    expected_knee = -(SH.mass_kg * SH.com_m + FT.mass_kg * lever_foot) * G
    g = leg.gravity([0.0, -math.pi / 2, 0.0])
    assert g[1] == pytest.approx(expected_knee, rel=1e-12)
    assert g[0] == pytest.approx(expected_knee, rel=1e-12)  # thigh vertical: no own lever
    assert g[2] == pytest.approx(-FT.mass_kg * FT.com_m * math.cos(DELTA) * G, rel=1e-12)


def test_gravity_hip_flexed_90(leg):
    # hip pi/2, knee 0: whole leg horizontal forward; gravity extends the hip (+).
    lever = (TH.mass_kg * TH.com_m + SH.mass_kg * (TH.length_m + SH.com_m)
             + FT.mass_kg * (TH.length_m + SH.length_m + FT.com_m * math.cos(DELTA)))
    assert leg.gravity([math.pi / 2, 0.0, 0.0])[0] == pytest.approx(lever * G, rel=1e-12)


def test_gravity_seated_knee_extension(leg):
    # Seated (hip pi/2): knee -pi/2 -> shank vertical, only the foot offset acts;
    # knee -pi/4 -> shank raised 45 deg, gravity flexes the knee (+), the muscles must extend.
    g = leg.gravity([math.pi / 2, -math.pi / 2, 0.0])
    assert g[1] == pytest.approx(G * FT.mass_kg * FT.com_m * math.sin(DELTA), rel=1e-12)
    g = leg.gravity([math.pi / 2, -math.pi / 4, 0.0])
    s45 = math.sin(math.pi / 4)
    expected = G * (SH.mass_kg * SH.com_m * s45 + FT.mass_kg * (
        SH.length_m * s45 + FT.com_m * math.sin(math.pi / 4 + DELTA)))
    assert g[1] == pytest.approx(expected, rel=1e-12) and expected > 0


def test_gravity_equals_weight_times_horizontal_lever(leg):
    # Statics: joint torque of gravity (clockwise +) = g * sum over distal COMs m (x - x_j).
    m = np.array([TH.mass_kg, SH.mass_kg, FT.mass_kg])
    for q in QS:
        joints = leg.segment_positions(q)[:3, 0]
        coms = leg.com_positions(q)[:, 0]
        expected = [G * np.sum(m[j:] * (coms[j:] - joints[j])) for j in range(3)]
        np.testing.assert_allclose(leg.gravity(q), expected, rtol=1e-11, atol=1e-11)


# --------------------------------------------------------------- thesis split, pelvis
def test_thesis_split_reproduces_velocity_and_pelvis_terms(leg):
    for q, qd in zip(QS, QDS):
        C, V, P = leg.centrifugal_matrix(q), leg.coriolis_matrix(q), leg.pelvis_matrix(q)
        assert C.shape == (3, 3) and V.shape == (3, 3) and P.shape == (3, 2)
        prods = np.array([qd[0] * qd[1], qd[0] * qd[2], qd[1] * qd[2]])
        np.testing.assert_allclose(C @ qd**2 + V @ prods, leg.velocity_torque(q, qd),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.diag(C), 0.0, atol=1e-15)
        acc = RNG.uniform(-5, 5, 2)
        np.testing.assert_allclose(
            leg.passive_torque(q, qd, acc),
            leg.gravity(q) + leg.velocity_torque(q, qd) + P @ acc, rtol=1e-12, atol=1e-12)


def test_pelvis_matrix_by_virtual_work(leg, h=1e-6):
    # Fictitious force -m a at each COM; joint-torque convention: P_i a = sum m a.dr/dq_i.
    m = np.array([TH.mass_kg, SH.mass_kg, FT.mass_kg])
    for q in QS[:10]:
        P = np.empty((3, 2))
        for i in range(3):
            dq = np.zeros(3)
            dq[i] = h
            dr = (leg.com_positions(q + dq) - leg.com_positions(q - dq)) / (2 * h)
            P[i] = m @ dr
        np.testing.assert_allclose(leg.pelvis_matrix(q), P, rtol=1e-8, atol=1e-9)


def test_upward_pelvis_acceleration_equals_stronger_gravity():
    a = 3.7
    leg, heavy = LegModel(SUBJECT), LegModel(SUBJECT, g_mps2=G + a)
    for q, qd in zip(QS, QDS):
        np.testing.assert_allclose(leg.passive_torque(q, qd, (0.0, a)),
                                   heavy.passive_torque(q, qd), rtol=1e-12, atol=1e-12)
        tau = RNG.uniform(-20, 20, 3)
        np.testing.assert_allclose(leg.forward_dynamics(q, qd, tau, (0.0, a)),
                                   heavy.forward_dynamics(q, qd, tau), rtol=1e-11,
                                   atol=1e-11)


def test_forward_pelvis_acceleration_equals_tilted_gravity():
    # Accelerating forward by a is gravity of magnitude hypot(g, a) tilted backwards: the
    # same as the whole leg rotated CCW by atan(a/g) in upright gravity.
    a = 2.5
    leg = LegModel(SUBJECT)
    tilted = LegModel(SUBJECT, pelvis_angle_rad=math.atan2(a, G), g_mps2=math.hypot(G, a))
    for q, qd in zip(QS, QDS):
        np.testing.assert_allclose(leg.passive_torque(q, qd, (a, 0.0)),
                                   tilted.passive_torque(q, qd), rtol=1e-11, atol=1e-11)
    # equilibrium of the hanging leg lags behind: thigh at -atan(a/g)
    q_eq = [-math.atan2(a, G), 0.0, -DELTA]
    np.testing.assert_allclose(leg.passive_torque(q_eq, np.zeros(3), (a, 0.0)), 0.0,
                               atol=1e-12)


# --------------------------------------------------------------- equations of motion
def test_forward_dynamics_solves_the_equation(leg):
    for q, qd in zip(QS, QDS):
        tau = RNG.uniform(-50, 50, 3)
        acc = RNG.uniform(-3, 3, 2)
        qdd = leg.forward_dynamics(q, qd, tau, acc)
        expected = np.linalg.solve(leg.mass_matrix(q), -(tau + leg.passive_torque(q, qd, acc)))
        np.testing.assert_allclose(qdd, expected, rtol=1e-10, atol=1e-10)


def test_inverse_forward_round_trip(leg):
    for q, qd in zip(QS, QDS):
        tau = RNG.uniform(-50, 50, 3)
        acc = RNG.uniform(-3, 3, 2)
        qdd = leg.forward_dynamics(q, qd, tau, acc)
        np.testing.assert_allclose(leg.inverse_dynamics(q, qd, qdd, acc), tau, rtol=1e-10,
                                   atol=1e-10)
        qdd2 = RNG.uniform(-10, 10, 3)
        tau2 = leg.inverse_dynamics(q, qd, qdd2)
        np.testing.assert_allclose(leg.forward_dynamics(q, qd, tau2), qdd2, rtol=1e-10,
                                   atol=1e-10)


def test_holding_torque_is_minus_passive(leg):
    # quasi-static (Eq. 14): the applied torque that holds a posture is -p
    q = [math.pi / 2, -math.pi / 4, 0.1]
    tau = -leg.passive_torque(q, np.zeros(3))
    np.testing.assert_allclose(leg.forward_dynamics(q, np.zeros(3), tau), 0.0, atol=1e-12)
    assert tau[1] < 0  # knee extension (rectus femoris/vasti) holds the raised shank


@pytest.mark.parametrize("pelvis_angle", [0.0, 0.4])
def test_passive_swing_conserves_energy(pelvis_angle):
    leg = LegModel(SUBJECT, pelvis_angle_rad=pelvis_angle)
    zero = np.zeros(3)

    def rhs(_t, y):
        return np.concatenate([y[3:], leg.forward_dynamics(y[:3], y[3:], zero)])

    y0 = np.array([0.9, -1.2, 0.4, 1.5, -2.0, 3.0])
    sol = solve_ivp(rhs, (0.0, 10.0), y0, method="DOP853", rtol=1e-10, atol=1e-10,
                    dense_output=False, t_eval=np.linspace(0, 10, 501))
    assert sol.success
    e = np.array([leg.energy(y[:3], y[3:]) for y in sol.y.T])
    assert np.max(np.abs(e - e[0])) <= 1e-6 * abs(e[0])
    assert np.ptp(sol.y[1]) > 0.5  # the knee really swung


def test_scaled_subject_scales_dynamics():
    h, m = 1.2, 0.8
    base = LegModel(SUBJECT)
    big = LegModel(SUBJECT.scaled(height_m=SUBJECT.height_m * h,
                                  mass_kg=SUBJECT.body_mass_kg * m))
    for q in QS[:10]:
        np.testing.assert_allclose(big.mass_matrix(q), base.mass_matrix(q) * m * h * h,
                                   rtol=1e-12)
        np.testing.assert_allclose(big.gravity(q), base.gravity(q) * m * h, rtol=1e-12,
                                   atol=1e-12)


def test_segment_positions(leg):
    pts = leg.segment_positions([0.0, 0.0, 0.0])
    L1, L2 = TH.length_m, SH.length_m
    np.testing.assert_allclose(pts[:3], [[0, 0], [0, -L1], [0, -L1 - L2]], atol=1e-15)
    np.testing.assert_allclose(pts[3], [FT.com_m * math.sin(DELTA),
                                        -L1 - L2 - FT.com_m * math.cos(DELTA)], atol=1e-15)
    assert pts[3, 0] > 0  # foot COM in front of the ankle (subject faces +x)
    # hip flexion moves the knee forward; knee flexion moves the ankle backward
    assert leg.segment_positions([0.3, 0.0, 0.0])[1, 0] > 0
    assert leg.segment_positions([0.0, -0.3, 0.0])[2, 0] < 0
    for q in QS:
        p = leg.segment_positions(q)
        assert np.linalg.norm(p[1] - p[0]) == pytest.approx(L1)
        assert np.linalg.norm(p[2] - p[1]) == pytest.approx(L2)
        assert np.linalg.norm(p[3] - p[2]) == pytest.approx(FT.com_m)


def test_forward_dynamics_is_fast(leg):
    q, qd, tau = QS[0], QDS[0], np.zeros(3)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        leg.forward_dynamics(q, qd, tau)
    per_call = (time.perf_counter() - t0) / n
    assert per_call < 2e-4  # 1 kHz loop budget is 1e-3 s for everything


def test_knee_passive_is_passive_tuple_knee_term(leg):
    for q in [(0.1, -1.2, 0.3), (0.0, 0.0, 0.0), (0.2, -0.4, -0.1)]:
        for wk in (0.0, -0.0, 0.7, -2.5, math.nan):
            want = leg.passive_tuple(q, (0.0, wk, 0.0))[1]
            got = leg.knee_passive(q, wk)
            assert got == want or (math.isnan(got) and math.isnan(want))
            assert math.copysign(1.0, got) == math.copysign(1.0, want)
