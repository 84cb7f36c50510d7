"""Chamber integrator: orifice law equals the model's, exact volume change, no overshoot."""

import math

import numpy as np
import pytest

from exoapp.model.pneumatics import CRITICAL_RATIO, psi
from exoapp.model.valve import valve_areas
from exoapp.sim.pneumatic import ChamberPair, _conductance, valve_path_areas


def test_conductance_equals_model_psi():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        hi = rng.uniform(1.2e5, 9e5)
        lo = hi * rng.uniform(0.05, 0.9999)
        scale = 0.8 / math.sqrt(287.0 * 293.15)
        g = _conductance(2e-6, hi, lo, scale)
        ref = 2e-6 * psi(hi, lo, 293.15, 0.8) / (hi - lo)
        assert g == pytest.approx(ref, rel=1e-12)
        assert _conductance(2e-6, lo, hi, scale) == g          # symmetric (reverse flow)


def test_valve_areas_equal_model(sim_rig):
    for v in np.linspace(0, 10, 201):
        assert valve_path_areas(sim_rig.valve_a, v) == pytest.approx(
            valve_areas(sim_rig.valve_a, v), abs=1e-15)


def _pair(dev):
    return ChamberPair(dev.cylinder, dev.valve_a, dev.valve_b, dev.supply.pressure_Pa,
                       dev.supply.atmosphere_Pa)


def test_closed_chambers_conserve_mass_under_motion(sim_rig):
    ch = _pair(sim_rig)
    x = 0.1
    ch.reset(3e5, 2e5, 5.0, 5.0, x)
    m0 = sum(ch.masses_kg(x))
    rng = np.random.default_rng(0)
    for _ in range(2000):
        x1 = min(max(x + rng.normal(0, 2e-3), 0.0), sim_rig.cylinder.stroke_m)
        ch.advance(1e-3, x, x1, 5.0, 5.0)
        x = x1
    assert sum(ch.masses_kg(x)) == pytest.approx(m0, rel=1e-12)


def test_fill_never_overshoots_supply_and_settles(sim_rig):
    ch = _pair(sim_rig)
    x = 0.16
    ch.reset(1.01325e5, 1.01325e5, 5.0, 5.0, x)
    ps = sim_rig.supply.pressure_Pa
    for _ in range(3000):
        ch.advance(1e-3, x, x, 10.0, 0.0)
        assert ch.pa <= ps * (1 + 1e-12)
        assert ch.pb >= sim_rig.supply.atmosphere_Pa * (1 - 1e-12)
    assert ch.pa == pytest.approx(ps, rel=1e-6)


def test_large_steps_stay_stable(sim_rig):
    """The exponential secant update is stable at any step (stiff flow near equilibrium)."""
    ch = _pair(sim_rig)
    ch.reset(1.01325e5, 6e5, 5.0, 5.0, 0.16)
    for _ in range(50):
        ch.advance(0.05, 0.16, 0.16, 10.0, 0.0)
        assert sim_rig.supply.atmosphere_Pa * 0.999 <= ch.pa <= sim_rig.supply.pressure_Pa * 1.001
    assert ch.pb == pytest.approx(sim_rig.supply.atmosphere_Pa, rel=1e-6)


def test_choked_and_unchoked_fill_rate_continuous(thesis_rig):
    """Plant-level: along a fill into a fixed volume, dP/dt has no jump where the flow
    passes from choked to unchoked (P / Ps = critical ratio)."""
    from exoapp.sim.experiments import step_response

    r = step_response(thesis_rig, 10.0, duration_s=0.6, dt_s=2e-4)
    p, t = r.pressure_Pa, r.t_s
    rate = np.diff(p) / np.diff(t)
    ratio = p[1:] / thesis_rig.supply.pressure_Pa
    k = int(np.argmax(ratio > CRITICAL_RATIO))
    assert 10 < k < len(rate) - 10
    before, after = rate[k - 3:k], rate[k:k + 3]
    # the jump across the boundary is no larger than the local change from step to step
    local = np.max(np.abs(np.diff(rate[k - 6:k + 6])))
    assert abs(after[0] - before[-1]) <= 1.5 * local + 1e-9 * abs(before[-1])
