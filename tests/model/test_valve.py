"""Proportional valve (Festo MPYE) model: opening, spool lag, Fig. 4 pressure steps."""

import math

import pytest

from exoapp.errors import ConfigError
from exoapp.model.pneumatics import (
    P_ATM_Pa, R_AIR_J_kgK, CylinderParams, chamber_volumes, piston_force,
    pressure_derivatives, psi,
)
from exoapp.model.valve import (
    CENTRE_VOLTAGE_V, SAFE_VOLTAGE, SAFE_VOLTAGE_V, THESIS_APPARENT_TIME_CONSTANT_S,
    VENT_VOLTAGE_V, ValveParams, clamp_voltage, effective_area_from_nominal_flow,
    opening_fraction, pressure_step_t63, spool_step, supply_pressure_Pa, valve_areas,
    valve_mass_flow, voltage_for_opening,
)

T = 293.15
PS = 701325.0
M5 = ValveParams()  # Festo MPYE-5-M5-010-B defaults
BIMBA = CylinderParams(bore_m=0.0269875, rod_m=0.0079375, stroke_m=0.1778,
                       dead_volume_a_m3=5e-6, dead_volume_b_m3=5e-6)
V_MID = chamber_volumes(BIMBA, BIMBA.stroke_m / 2)[0]


def test_effective_area_of_the_m5_valve():
    ae = effective_area_from_nominal_flow(100.0)
    assert 1.5e-6 < ae < 1.8e-6          # ~1.66e-6 m^2, a 1.45 mm ideal orifice
    assert M5.effective_area_m2 == pytest.approx(ae)
    assert M5.max_area_m2 == pytest.approx(ae / M5.discharge_coefficient)
    # fully open it passes the rated 100 l/min (ANR) at 6 -> 5 bar gauge
    mdot = valve_mass_flow(M5, 10.0, 5e5 + P_ATM_Pa, 6e5 + P_ATM_Pa)
    assert mdot / 1.185 * 60000 == pytest.approx(100.0, rel=1e-9)
    assert effective_area_from_nominal_flow(2000.0) == pytest.approx(20 * ae)


def test_opening_versus_voltage():
    assert opening_fraction(M5, 5.0) == 0.0
    assert opening_fraction(M5, 10.0) == pytest.approx(1.0)
    assert opening_fraction(M5, 0.0) == pytest.approx(-1.0)
    assert opening_fraction(M5, 5.0 + 0.09) == 0.0     # dead band
    assert opening_fraction(M5, 5.0 - 0.09) == 0.0
    assert opening_fraction(M5, 12.0) == pytest.approx(1.0)  # clamped
    # linear outside the band
    f6, f8 = opening_fraction(M5, 6.0), opening_fraction(M5, 8.0)
    assert f8 - f6 == pytest.approx(2.0 / (5.0 - M5.dead_band_V))
    for f in (-1.0, -0.3, 0.0, 0.01, 0.5, 1.0):
        assert opening_fraction(M5, voltage_for_opening(M5, f)) == pytest.approx(f, abs=1e-12)


def test_areas_per_direction_and_leakage():
    s, e = valve_areas(M5, 8.0)
    assert s > 0 and e == 0.0                 # above 5 V: supply -> chamber
    s, e = valve_areas(M5, 2.0)
    assert s == 0.0 and e > 0                 # below 5 V: chamber -> exhaust
    assert valve_areas(M5, 5.0) == (0.0, 0.0)
    leaky = ValveParams(leak_fraction=0.01)
    s, e = valve_areas(leaky, 5.0)
    assert s == e == pytest.approx(0.01 * leaky.max_area_m2)
    assert valve_mass_flow(M5, 5.0, 3e5, PS) == 0.0
    assert valve_mass_flow(M5, 10.0, 3e5, PS) > 0
    assert valve_mass_flow(M5, 0.0, 3e5, PS) < 0


def test_spool_step_exact_first_order():
    tau = 0.1
    # one big step equals many small ones (exact discretization)
    p_big = spool_step(5.0, 10.0, 0.05, tau)
    p = 5.0
    for _ in range(500):
        p = spool_step(p, 10.0, 1e-4, tau)
    assert p == pytest.approx(p_big, rel=1e-12)
    # 63.2% of the step at t = tau
    p = 5.0
    for _ in range(1000):
        p = spool_step(p, 10.0, 1e-4, tau)
    assert (p - 5.0) / 5.0 == pytest.approx(1 - math.exp(-1), rel=1e-9)
    # stable for any dt, clamps the command, tau = 0 is instantaneous
    assert spool_step(5.0, 10.0, 100.0, tau) == pytest.approx(10.0)
    assert spool_step(5.0, 15.0, 100.0, tau) == pytest.approx(10.0)
    assert spool_step(5.0, -3.0, 1e-3, 0.0) == 0.0
    assert clamp_voltage(float("nan")) == SAFE_VOLTAGE_V


def test_fig4_pressure_step_matches_thesis_time_constant():
    """Thesis Fig. 4: 10 V step into the (fixed) cylinder volume: t63 ~ 0.1 s."""
    t63 = pressure_step_t63(M5, V_MID, PS, 10.0)
    assert t63 == pytest.approx(THESIS_APPARENT_TIME_CONSTANT_S, rel=0.3)


def test_fig4_pressure_step_is_slower_at_lower_voltage():
    ts = [pressure_step_t63(M5, V_MID, PS, v) for v in (10.0, 9.0, 8.0, 7.0, 6.0)]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    assert ts[-1] > 3 * ts[0]
    assert pressure_step_t63(M5, V_MID, PS, 5.05) == math.inf  # inside the dead band


def test_pressure_step_integration_matches_direct_simulation():
    """Integrate chamber pressure with the spool dynamics directly (pneumatics API)."""
    valve = ValveParams(time_constant_s=0.1)
    c = BIMBA
    x = c.stroke_m / 2
    pa, spool, t, dt = P_ATM_Pa, CENTRE_VOLTAGE_V, 0.0, 1e-5
    target = P_ATM_Pa + (1 - math.exp(-1)) * (PS - P_ATM_Pa)
    while pa < target:
        spool = spool_step(spool, 10.0, dt, valve.time_constant_s)
        m = valve_mass_flow(valve, spool, pa, PS)
        dpa, _ = pressure_derivatives(c, x, 0.0, pa, P_ATM_Pa, m, 0.0)
        pa += dpa * dt
        t += dt
    assert t == pytest.approx(pressure_step_t63(valve, V_MID, PS, 10.0), rel=2e-3)


def test_large_orifice_is_spool_limited_small_orifice_fill_limited():
    """Pressure t63 >= the fill-only time and grows with the spool time constant.

    With the rated M5 orifice the fill dominates (the thesis' ~0.1 s is a fill time); with
    a 100x orifice the spool lag dominates: the chamber fills as soon as the spool has
    opened a little, so t63 is a fraction of tau that scales like sqrt(tau) (choked flow
    integrates the initially linear opening: P ~ t^2 / tau). The pressure never follows
    the spool's own exponential.
    """
    fill_only = pressure_step_t63(ValveParams(time_constant_s=0.0), V_MID, PS)
    slow = pressure_step_t63(ValveParams(time_constant_s=0.1), V_MID, PS)
    assert fill_only < pressure_step_t63(M5, V_MID, PS) < slow
    assert 0.1 < slow < 0.1 + fill_only
    big = [pressure_step_t63(ValveParams(nominal_flow_l_min=1e4, time_constant_s=tau),
                             V_MID, PS) for tau in (0.0, 0.1, 0.4)]
    assert big[0] < 0.1 * big[1]               # the orifice alone is fast
    assert 0.01 < big[1] < 0.1                 # spool-limited, below tau
    assert big[2] / big[1] == pytest.approx(2.0, rel=0.15)  # ~ sqrt(tau)


def test_safe_voltage_vents_both_chambers_to_zero_force():
    assert SAFE_VOLTAGE == SAFE_VOLTAGE_V == VENT_VOLTAGE_V == 0.0
    c = BIMBA
    x = 0.07
    pa, pb = PS, 4e5
    sa = sb = 10.0
    dt = 1e-4
    for _ in range(20000):
        sa = spool_step(sa, SAFE_VOLTAGE_V, dt, M5.time_constant_s)
        sb = spool_step(sb, SAFE_VOLTAGE_V, dt, M5.time_constant_s)
        ma = valve_mass_flow(M5, sa, pa, PS)
        mb = valve_mass_flow(M5, sb, pb, PS)
        dpa, dpb = pressure_derivatives(c, x, 0.0, pa, pb, ma, mb)
        pa, pb = pa + dpa * dt, pb + dpb * dt
    assert pa == pytest.approx(P_ATM_Pa, rel=1e-6)
    assert pb == pytest.approx(P_ATM_Pa, rel=1e-6)
    assert abs(piston_force(c, pa, pb)) < 1e-3


def test_vent_step_t63():
    t = pressure_step_t63(M5, V_MID, PS, VENT_VOLTAGE_V, p_initial_Pa=PS)
    assert 0.05 < t < 0.3


def test_supply_droop():
    assert supply_pressure_Pa(PS, 0.01, 0.0) == PS
    assert supply_pressure_Pa(PS, 0.01, 1e6) == pytest.approx(PS - 1e4)
    assert supply_pressure_Pa(PS, 10.0, 1e6) == P_ATM_Pa


def test_flow_consistent_with_orifice_law():
    m = valve_mass_flow(M5, 10.0, 2e5, PS)
    assert m == pytest.approx(M5.max_area_m2 * psi(PS, 2e5, T, M5.discharge_coefficient))
    # dP/dt into the mid-stroke volume at full opening (choked), isothermal
    assert R_AIR_J_kgK * T * m / V_MID > 1e6


@pytest.mark.parametrize("kwargs, key", [
    ({"nominal_flow_l_min": 0.0}, "nominal_flow_l_min"),
    ({"discharge_coefficient": 1.2}, "discharge_coefficient"),
    ({"dead_band_V": 5.0}, "dead_band_V"), ({"leak_fraction": -0.1}, "leak_fraction"),
    ({"time_constant_s": -1.0}, "time_constant_s"), ({"model": 3}, "model")])
def test_valve_validation(kwargs, key):
    with pytest.raises(ConfigError) as ei:
        ValveParams(**kwargs)
    assert ei.value.key == key
