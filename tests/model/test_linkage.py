"""Knee linkage (thesis Eq. 18-19, erratum 4, docs/conventions.md)."""

import math

import pytest

from exoapp.errors import ConfigError, InputError
from exoapp.model.linkage import KneeLinkage

LINKAGES = [KneeLinkage(0.25, 0.20, 0.27), KneeLinkage(0.40, 0.40, 0.48),
            KneeLinkage(0.30, 0.15, 0.20)]
KNEES = [-math.pi + 0.05 + i * (math.pi - 0.1) / 40 for i in range(41)]


@pytest.mark.parametrize("lk", LINKAGES)
def test_rod_length_is_thesis_eq18(lk):
    for q in KNEES:
        theta_c = math.pi + q
        x = -lk.l3_m + math.sqrt(lk.l1_m ** 2 + lk.l2_m ** 2
                                 - 2 * lk.l1_m * lk.l2_m * math.cos(theta_c))
        assert lk.rod_length(q) == pytest.approx(x, abs=1e-14)


@pytest.mark.parametrize("lk", LINKAGES)
def test_round_trip_knee_rod_knee(lk):
    for q in KNEES:
        assert lk.knee_angle(lk.rod_length(q)) == pytest.approx(q, abs=1e-9)


@pytest.mark.parametrize("lk", LINKAGES)
def test_rod_grows_as_knee_extends(lk):
    xs = [lk.rod_length(q) for q in KNEES]
    assert all(b > a for a, b in zip(xs, xs[1:]))


@pytest.mark.parametrize("lk", LINKAGES)
def test_moment_arm_is_numerical_derivative(lk):
    h = 1e-6
    for q in KNEES:
        num = (lk.rod_length(q + h) - lk.rod_length(q - h)) / (2 * h)
        assert lk.moment_arm(q) == pytest.approx(num, rel=1e-7, abs=1e-10)
        assert lk.moment_arm(q) > 0


@pytest.mark.parametrize("lk", LINKAGES)
def test_moment_arm_equals_thesis_law_of_cosines_form(lk):
    for q in KNEES:
        d = lk.l3_m + lk.rod_length(q)
        thesis = lk.l2_m * math.sin(math.acos(
            (lk.l2_m ** 2 + d ** 2 - lk.l1_m ** 2) / (2 * lk.l2_m * d)))
        assert lk.moment_arm(q) == pytest.approx(thesis, rel=1e-9)
        assert lk.moment_arm_law_of_cosines(q) == pytest.approx(thesis, rel=1e-12)


def test_moment_arm_vanishes_straight_and_peaks_bent():
    lk = KneeLinkage(0.4, 0.4, 0.48)
    assert lk.moment_arm(0.0) == pytest.approx(0.0, abs=1e-15)
    # equal arms: B = l sin(|q|/2)
    for q in (-math.pi / 4, -math.pi / 2, -2.0):
        assert lk.moment_arm(q) == pytest.approx(0.4 * math.sin(-q / 2), rel=1e-12)


def test_velocities():
    lk = LINKAGES[0]
    q, qd = -1.0, 0.7
    h = 1e-6
    xd_num = (lk.rod_length(q + qd * h) - lk.rod_length(q - qd * h)) / (2 * h)
    assert lk.rod_velocity(q, qd) == pytest.approx(xd_num, rel=1e-7)
    assert lk.knee_velocity(q, lk.rod_velocity(q, qd)) == pytest.approx(qd, rel=1e-12)


def test_torque_sign_convention_and_inverse():
    lk = LINKAGES[1]
    q = -math.pi / 3
    b = lk.moment_arm(q)
    # pushing (F > 0) extends the knee -> negative (extending) torque in the convention
    assert lk.torque_from_force(q, 100.0) == pytest.approx(-b * 100.0)
    # pulling (F < 0) flexes the knee -> positive torque: resists the knee extensors
    assert lk.torque_from_force(q, -100.0) > 0
    for tau in (-250.0, -1.0, 0.0, 3.0, 250.0):
        assert lk.torque_from_force(q, lk.force_from_torque(q, tau)) == pytest.approx(tau)


def test_virtual_work_consistency():
    """Power through the rod F Xdot equals the generalized power Q qd with Q = -tau."""
    lk = LINKAGES[0]
    q, qd, f = -1.2, -0.4, -150.0
    power_rod = f * lk.rod_velocity(q, qd)
    q_gen = -lk.torque_from_force(q, f)
    assert power_rod == pytest.approx(q_gen * qd, rel=1e-12)


def test_singular_posture_raises_input_error():
    lk = LINKAGES[0]
    with pytest.raises(InputError):
        lk.force_from_torque(0.0, 10.0)
    with pytest.raises(InputError):
        lk.knee_velocity(0.0, 0.1)


def test_knee_angle_out_of_reach():
    lk = LINKAGES[0]
    x_max = lk.l1_m + lk.l2_m - lk.l3_m
    with pytest.raises(InputError, match="outside the linkage"):
        lk.knee_angle(x_max + 0.01)
    assert lk.knee_angle(x_max + 0.01, clamp=True) == pytest.approx(0.0)
    assert lk.knee_angle(x_max) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("args, key", [((0.25, 0.2, 0.45), "l3_m"), ((0.25, 0.2, 0.5), "l3_m"),
                                       ((-0.1, 0.2, 0.1), "l1_m"), ((0.2, 0.0, 0.1), "l2_m"),
                                       ((0.2, 0.2, float("nan")), "l3_m"),
                                       ((0.2, "a", 0.1), "l2_m")])
def test_unassemblable_geometry_raises_config_error(args, key):
    with pytest.raises(ConfigError) as ei:
        KneeLinkage(*args)
    assert ei.value.key == key
    assert key in str(ei.value)
