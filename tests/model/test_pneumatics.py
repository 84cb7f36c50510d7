"""Orifice flow, chamber dynamics and piston force (thesis Ch. 4, errata 1-3)."""

import math

import pytest

from exoapp.errors import ConfigError
from exoapp.model import pneumatics as pn
from exoapp.model.pneumatics import (
    CRITICAL_RATIO, CRITICAL_RATIO_THESIS, GAMMA, P_ATM_Pa, R_AIR_J_kgK, CylinderParams,
    chamber_mass_flow, chamber_pressure_derivative, chamber_volumes, charging_mass_flow,
    discharging_mass_flow, end_stop_force, gas_mass_kg, orifice_mass_flow, piston_force,
    piston_force_rate, pressure_derivatives, psi,
)

T = 293.15
PS = 701325.0
BIMBA = CylinderParams(bore_m=0.0269875, rod_m=0.0079375, stroke_m=0.1778,
                       dead_volume_a_m3=5e-6, dead_volume_b_m3=5e-6)


def test_constants():
    assert GAMMA == 1.4 and R_AIR_J_kgK == 287.0
    assert CRITICAL_RATIO == pytest.approx(0.528282, abs=1e-6)
    assert CRITICAL_RATIO_THESIS == 0.528


def test_psi_zero_without_pressure_drop():
    assert psi(5e5, 5e5, T, 0.8) == 0.0
    assert psi(3e5, 5e5, T, 0.8) == 0.0
    assert orifice_mass_flow(1e-6, 5e5, 5e5) == 0.0


def test_psi_continuous_at_critical_ratio():
    pu = 6e5
    below = psi(pu, pu * CRITICAL_RATIO * (1 - 1e-12), T, 0.8)
    above = psi(pu, pu * CRITICAL_RATIO * (1 + 1e-12), T, 0.8)
    assert above == pytest.approx(below, rel=1e-9)
    # the unchoked branch peaks at the critical ratio (so choked = its maximum)
    for r in (0.53, 0.6, 0.9, 0.999):
        assert psi(pu, pu * r, T, 0.8) < below
    # the thesis' rounded ratio leaves only a negligible jump
    jump = (psi(pu, pu * 0.528 * (1 + 1e-12), T, critical_ratio=CRITICAL_RATIO_THESIS)
            / psi(pu, pu * 0.528 * (1 - 1e-12), T, critical_ratio=CRITICAL_RATIO_THESIS))
    assert abs(jump - 1) < 1e-6


def test_choked_flow_independent_of_downstream():
    pu = 7e5
    ref = psi(pu, 1e5, T, 0.7)
    for pd in (0.0, 1.0, 5e4, 2e5, 3.6e5, pu * CRITICAL_RATIO):
        assert psi(pu, pd, T, 0.7) == pytest.approx(ref, rel=1e-14)
    # the classic 0.0404 Cf pu / sqrt(T) of choked air
    assert ref == pytest.approx(0.04042 * 0.7 * pu / math.sqrt(T), rel=1e-3)
    # and proportional to the upstream pressure
    assert psi(2 * pu, 1e5, T, 0.7) == pytest.approx(2 * ref)


def test_unchoked_formula_erratum_2():
    pu, pd, cf = 6e5, 5e5, 0.8
    r = pd / pu
    expected = cf * pu * math.sqrt(2 * GAMMA / (R_AIR_J_kgK * T * (GAMMA - 1))) \
        * r ** (1 / GAMMA) * math.sqrt(1 - r ** ((GAMMA - 1) / GAMMA))
    misprint = cf * pu * math.sqrt(2 * GAMMA / (R_AIR_J_kgK * T * (GAMMA - 1))) \
        * math.sqrt(1 - r ** ((GAMMA - 1) / GAMMA) * r ** (1 / GAMMA))
    assert psi(pu, pd, T, cf) == pytest.approx(expected, rel=1e-13)
    assert abs(psi(pu, pd, T, cf) - misprint) > 0.1 * expected


def test_charging_and_discharging_directions_erratum_1():
    a = 1e-6
    pc = 3e5
    assert charging_mass_flow(a, PS, pc) == pytest.approx(a * psi(PS, pc))  # Pu = supply
    assert discharging_mass_flow(a, pc) == pytest.approx(a * psi(pc, P_ATM_Pa))  # Pu = chamber
    assert charging_mass_flow(a, PS, 8e5) < 0          # back-flow when chamber > supply
    assert discharging_mass_flow(a, 0.8e5) < 0         # air drawn in under vacuum
    assert orifice_mass_flow(a, 2e5, 4e5) == pytest.approx(-orifice_mass_flow(a, 4e5, 2e5))
    net = chamber_mass_flow(a, 2 * a, pc, PS)
    assert net == pytest.approx(charging_mass_flow(a, PS, pc)
                                - discharging_mass_flow(2 * a, pc))


def test_areas_and_volumes():
    c = BIMBA
    assert c.area_a_m2 == pytest.approx(math.pi / 4 * 0.0269875 ** 2)
    assert c.area_b_m2 == pytest.approx(c.area_a_m2 - c.area_rod_m2)
    va, vb = chamber_volumes(c, 0.0)
    assert va == pytest.approx(5e-6) and vb == pytest.approx(5e-6 + c.area_b_m2 * c.stroke_m)
    va, vb = chamber_volumes(c, c.stroke_m)
    assert va == pytest.approx(5e-6 + c.swept_volume_a_m3) and vb == pytest.approx(5e-6)


def test_held_rod_force_is_eq4():
    c = BIMBA
    for pa, pb in ((P_ATM_Pa, P_ATM_Pa), (PS, P_ATM_Pa), (P_ATM_Pa, PS), (4e5, 3e5)):
        assert piston_force(c, pa, pb) == pytest.approx(
            pa * c.area_a_m2 - pb * c.area_b_m2 - P_ATM_Pa * c.area_rod_m2)
    assert piston_force(c, P_ATM_Pa, P_ATM_Pa) == pytest.approx(0.0, abs=1e-12)


def test_held_rod_charging_reaches_supply_and_force():
    """Rod held mid-stroke, chamber A charged from supply, B vented: force -> (Ps-Patm) Aa."""
    c = BIMBA
    x, a = c.stroke_m / 2, 1.66e-6
    pa = pb = P_ATM_Pa
    dt = 1e-4
    for _ in range(20000):
        ma = charging_mass_flow(a, PS, pa)
        mb = -discharging_mass_flow(a, pb)
        dpa, dpb = pressure_derivatives(c, x, 0.0, pa, pb, ma, mb)
        pa, pb = pa + dpa * dt, pb + dpb * dt
    assert pa == pytest.approx(PS, rel=1e-6)
    assert piston_force(c, pa, pb) == pytest.approx(pa * c.area_a_m2 - pb * c.area_b_m2
                                                    - P_ATM_Pa * c.area_rod_m2)
    assert piston_force(c, pa, pb) == pytest.approx((PS - P_ATM_Pa) * c.area_a_m2, rel=1e-5)


def test_force_rate_erratum_3():
    c = BIMBA
    dpa, dpb = 2e5, 3e5
    assert piston_force_rate(c, dpa, dpb) == pytest.approx(dpa * c.area_a_m2 - dpb * c.area_b_m2)
    h = 1e-6
    f0 = piston_force(c, 3e5, 4e5)
    f1 = piston_force(c, 3e5 + dpa * h, 4e5 + dpb * h)
    assert (f1 - f0) / h == pytest.approx(piston_force_rate(c, dpa, dpb), rel=1e-6)


@pytest.mark.parametrize("n", [1.0, 1.4])
def test_closed_compression_is_polytropic(n):
    """No flow, piston moving: P V^n stays constant."""
    p, v, dv = 2e5, 1e-4, -2e-4  # m^3/s
    dt = 1e-6
    k0 = p * v ** n
    for _ in range(200000):  # V: 1e-4 -> 6e-5
        # midpoint step
        p_mid = p + 0.5 * dt * chamber_pressure_derivative(p, v, dv, 0.0, T, n)
        p += dt * chamber_pressure_derivative(p_mid, v + 0.5 * dt * dv, dv, 0.0, T, n)
        v += dv * dt
    assert p * v ** n == pytest.approx(k0, rel=1e-6)


def test_mass_conservation_closed_system():
    """Finite supply tank -> chamber A of a moving piston (isothermal, RK4).

    Supply mass out == chamber mass in; total mass constant; pressures equalize.
    """
    c = BIMBA
    vs = 2e-4
    a = 1.66e-6

    def rhs(state, t):
        ps, pa, x = state
        xdot = 0.05 * math.cos(4 * t)
        m = charging_mass_flow(a, ps, pa, T, 0.8)
        va, _ = chamber_volumes(c, x)
        dps = chamber_pressure_derivative(ps, vs, 0.0, -m, T, 1.0)
        dpa = chamber_pressure_derivative(pa, va, c.area_a_m2 * xdot, m, T, 1.0)
        return (dps, dpa, xdot), m

    state, t, dt = (PS, P_ATM_Pa, 0.05), 0.0, 1e-4
    m_supply0 = gas_mass_kg(PS, vs, T)
    m_chamber0 = gas_mass_kg(P_ATM_Pa, chamber_volumes(c, 0.05)[0], T)
    transferred = 0.0
    for _ in range(5000):
        k1, m1 = rhs(state, t)
        k2, m2 = rhs(tuple(s + 0.5 * dt * k for s, k in zip(state, k1)), t + dt / 2)
        k3, m3 = rhs(tuple(s + 0.5 * dt * k for s, k in zip(state, k2)), t + dt / 2)
        k4, m4 = rhs(tuple(s + dt * k for s, k in zip(state, k3)), t + dt)
        state = tuple(s + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
                      for s, a1, a2, a3, a4 in zip(state, k1, k2, k3, k4))
        transferred += dt / 6 * (m1 + 2 * m2 + 2 * m3 + m4)
        t += dt
    ps, pa, x = state
    m_supply = gas_mass_kg(ps, vs, T)
    m_chamber = gas_mass_kg(pa, chamber_volumes(c, x)[0], T)
    assert transferred > 0.5 * m_supply0 * 0.1
    assert m_supply0 - m_supply == pytest.approx(transferred, rel=1e-6)
    assert m_chamber - m_chamber0 == pytest.approx(transferred, rel=1e-6)
    assert m_supply + m_chamber == pytest.approx(m_supply0 + m_chamber0, rel=1e-9)
    assert ps == pytest.approx(pa, rel=1e-3)


def test_end_stops_zero_inside_and_restoring_outside():
    c = BIMBA
    for x in (0.0, 0.01, c.stroke_m / 2, c.stroke_m):
        assert end_stop_force(c, x, 0.3) == 0.0
    assert end_stop_force(c, -1e-3, 0.0) == pytest.approx(c.end_stop_stiffness_N_m * 1e-3)
    assert end_stop_force(c, c.stroke_m + 1e-3, 0.0) < 0
    # never pulls the piston into a stop while it leaves it
    assert end_stop_force(c, -1e-4, 10.0) == 0.0
    assert end_stop_force(c, c.stroke_m + 1e-4, -10.0) == 0.0


@pytest.mark.parametrize("end", ["retract", "extend"])
def test_end_stop_impact_is_stable_and_dissipative(end):
    """A 1 m/s impact on each stop at the recommended step: bounded, loses energy."""
    c = BIMBA
    m = c.moving_mass_kg
    dt = pn.end_stop_max_time_step_s(c)
    assert dt > 5e-5  # usable at 1 kHz with a handful of substeps
    x, v = (0.001, -1.0) if end == "retract" else (c.stroke_m - 0.001, 1.0)
    min_pen = 0.0
    for _ in range(int(0.05 / dt)):
        v += end_stop_force(c, x, v) / m * dt
        x += v * dt
        pen = -x if end == "retract" else x - c.stroke_m
        min_pen = max(min_pen, pen)
    assert min_pen < 0.01                     # stiff: < 1 cm at 1 m/s
    assert abs(v) < 1.0                       # restitution < 1
    assert (v > 0) == (end == "retract")      # bounced back
    assert 0 < x < c.stroke_m


@pytest.mark.parametrize("kwargs, key", [
    ({"bore_m": -0.02}, "bore_m"), ({"rod_m": 0.03}, "rod_m"),
    ({"dead_volume_a_m3": 0.0}, "dead_volume_a_m3"), ({"polytropic_index": 1.6},
                                                       "polytropic_index"),
    ({"stroke_m": float("inf")}, "stroke_m"), ({"end_stop_damping_N_s_m": -1.0},
                                               "end_stop_damping_N_s_m")])
def test_cylinder_validation(kwargs, key):
    base = dict(bore_m=0.027, rod_m=0.008, stroke_m=0.18, dead_volume_a_m3=5e-6,
                dead_volume_b_m3=5e-6)
    base.update(kwargs)
    with pytest.raises(ConfigError) as ei:
        CylinderParams(**base)
    assert ei.value.key == key
    assert repr(kwargs[key]) in str(ei.value)
