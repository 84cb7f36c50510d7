"""Leg energy (issue must-show (c)): a passive leg conserves energy over 10 s of swing
(1e-6 relative with the reference integrator); with damping it decays."""

import numpy as np
import pytest

from exoapp.io.channels import Command
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant
from exoapp.sim.reference import leg_energy


@pytest.mark.parametrize("dof", [1, 3])
def test_reference_swing_conserves_energy(dof):
    r = leg_energy(dof, duration_s=10.0)
    assert r.swing_energy_J > 0.5
    assert r.max_rel_drift < 1e-6


def test_reference_swing_with_damping_decays():
    r = leg_energy(1, duration_s=10.0, damping_Nms_rad=0.5)
    e = r.energy_J
    assert np.all(np.diff(e) <= 1e-9)
    assert e[0] - e[-1] > 0.5 * r.swing_energy_J


def _passive_plant(damping, mechanics="knee"):
    cfg = PlantConfig(mechanics=mechanics, attach_actuator=False, friction="none",
                      joint_damping_Nms_rad=damping, emg_muscles=(),
                      knee_rom_rad=(-3.0, -0.01), hip_rom_rad=(-3.0, 3.0),
                      ankle_rom_rad=(-3.0, 3.0))
    p = SimPlant(None, None, cfg)
    p.reset(knee_rad=-1.2)
    return p


def test_plant_fixed_step_swing_conserves_energy():
    """The plant's own (semi-implicit Euler, 1 ms) integrator: first order, so an energy
    error ~ h omega E that oscillates with the swing and does not drift."""
    p = _passive_plant(0.0)
    e0 = p.mechanical_energy_J()
    rest = leg_energy(1, duration_s=0.1)
    swing = rest.swing_energy_J
    errs = []
    for _ in range(10000):
        p.step(Command(0.0, 0.0), 1e-3)
        errs.append(abs(p.mechanical_energy_J() - e0))
    assert max(errs) < 5e-3 * swing
    assert np.mean(errs[-2000:]) < 1.2 * np.mean(errs[:2000]) + 1e-6   # no secular drift


def test_plant_swing_with_damping_decays():
    p = _passive_plant(0.5)
    e = [p.mechanical_energy_J()]
    for _ in range(10000):
        p.step(Command(0.0, 0.0), 1e-3)
        e.append(p.mechanical_energy_J())
    e = np.array(e)
    assert e[-1] < e[0] - 0.5 * leg_energy(1, duration_s=0.1).swing_energy_J
    # decays: energy at the end of each second never above the start of it
    assert np.all(np.diff(e[::1000]) < 0)


def test_leg3_plant_swing_energy():
    """Full 3-DOF leg swinging freely from the hip (pelvis fixed, no stops touched; a
    moderate amplitude: the triple pendulum is chaotic at large ones)."""
    cfg = PlantConfig(mechanics="leg3", attach_actuator=False, friction="none",
                      joint_damping_Nms_rad=0.0, emg_muscles=(), posture_rad=(0.15, -0.15, -1.12),
                      knee_rom_rad=(-3.0, 3.0), hip_rom_rad=(-3.0, 3.0),
                      ankle_rom_rad=(-3.0, 3.0))
    p = SimPlant(None, None, cfg)
    e0 = p.mechanical_energy_J()
    delta = p.leg.subject.foot.com_angle_rad       # foot COM straight down at rest
    e_rest = p.leg.energy([0.0, 0.0, -delta], [0.0, 0.0, 0.0])
    errs = []
    for _ in range(5000):
        p.step(Command(0.0, 0.0), 1e-3)
        errs.append(abs(p.mechanical_energy_J() - e0))
    # first order and (q, qd) semi-implicit Euler is not symplectic when M(q) varies: a
    # slow drift, ~1% of the swing energy over 5 s (exact conservation: the reference)
    assert max(errs) < 2e-2 * (e0 - e_rest)
