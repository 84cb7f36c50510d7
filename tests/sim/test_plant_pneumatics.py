"""Plant-level pneumatics (issue must-show (a)): Fig. 4 time constant, mass, Eq. 4."""

import math

import numpy as np
import pytest

from exoapp.io.channels import Command
from exoapp.model.valve import THESIS_APPARENT_TIME_CONSTANT_S
from exoapp.sim.config import PlantConfig
from exoapp.sim.experiments import step_response
from exoapp.sim.plant import SimPlant
from exoapp.sim.subject import VirtualSubject


def test_step_into_fixed_volume_reaches_63_percent_at_the_time_constant(thesis_rig):
    r = step_response(thesis_rig, 10.0)
    # the thesis' measured apparent time constant (~0.1 s) and the valve model's value
    assert r.t63_s == pytest.approx(THESIS_APPARENT_TIME_CONSTANT_S, rel=0.1)
    assert r.t63_s == pytest.approx(r.t63_model_s, rel=0.03)
    assert r.t63_measured_s == pytest.approx(r.t63_s, abs=3e-3)
    assert r.final_Pa == pytest.approx(thesis_rig.supply.pressure_Pa, rel=1e-3)


@pytest.mark.parametrize("dev", ["thesis_rig", "sim_rig"])
def test_slower_at_lower_voltage(dev, request):
    d = request.getfixturevalue(dev)
    t63 = [step_response(d, v, duration_s=1.5).t63_s for v in (10.0, 8.0, 7.0, 6.0)]
    assert all(a < b for a, b in zip(t63, t63[1:]))
    assert math.isinf(step_response(d, 5.05, duration_s=0.2).t63_s)   # inside the dead band


def test_mass_conserved_in_the_plant(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=3))
    rng = np.random.default_rng(3)
    for k in range(4000):
        if k % 50 == 0:
            c = Command(rng.uniform(0, 10), rng.uniform(0, 10))
        p.step(c, 1e-3)
    st = p.state()
    total = st.mass_a_kg + st.mass_b_kg
    assert abs(p.air_mass_balance_kg()) <= 1e-9 * max(total, st.supply_mass_kg)
    assert st.supply_mass_kg > 0 and st.exhaust_mass_kg > 0


def test_closed_valves_trap_the_air_while_the_leg_moves(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(),
                 PlantConfig(initial_spool_V=5.0, initial_pressure_a_Pa=2e5,
                             initial_pressure_b_Pa=2e5))
    m0 = p.state()
    for _ in range(3000):
        p.step(Command(5.0, 5.0), 1e-3)
    m1 = p.state()
    assert abs(m1.rod_position_m - m0.rod_position_m) > 1e-3          # the rod moved
    assert m1.mass_a_kg == pytest.approx(m0.mass_a_kg, rel=1e-12)
    assert m1.mass_b_kg == pytest.approx(m0.mass_b_kg, rel=1e-12)


def test_held_rod_force_is_eq4(sim_rig):
    p = SimPlant(sim_rig, None, PlantConfig(mechanics="clamped", clamp_rod_m=0.1,
                                            emg_muscles=()))
    cyl, patm = sim_rig.cylinder, sim_rig.supply.atmosphere_Pa
    prev = math.nan
    for k in range(1500):
        p.step(Command.from_effort(4.0 * math.sin(2 * math.pi * 1.3 * p.t)), 1e-3)
        f = p.pressure_a_Pa * cyl.area_a_m2 - p.pressure_b_Pa * cyl.area_b_m2 \
            - patm * cyl.area_rod_m2
        assert p.actuator_force_N == pytest.approx(f, rel=1e-12, abs=1e-9)
        s = p.sample()
        # the load cell reads it (latency 1 tick, noise 2 N, 16-bit quantization)
        if k > 2:
            assert abs(s.force_N - prev) < 6 * sim_rig.sensors.load_cell.noise_N + 1.0
        prev = f
    assert p.rod_position_m == 0.1
