"""Seal friction at plant level (issue must-show (b)): stiction holds the rod until the net
force exceeds it; dither makes it move at a lower applied (mean) force."""

import math

import pytest

from exoapp.io.channels import Command
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant


def _ramp_until_motion(dev, dither_N=0.0, dither_Hz=10.0, rate_N_s=20.0):
    """Closed-loop force ramp on the free rod; returns (mean reference, piston force) at
    the first rod motion (the rod does not move at all before)."""
    p = SimPlant(dev, None, PlantConfig(mechanics="free_rod", emg_muscles=(),
                                        sensor_noise=False, initial_spool_V=5.0))
    x0 = p.rod_position_m
    for _ in range(30000):
        ref = rate_N_s * p.t + dither_N * math.sin(2 * math.pi * dither_Hz * p.t)
        e = ref - p.piston_force_N
        p.step(Command.from_effort(max(-5.0, min(5.0, 0.05 * e))), 1e-3)
        if p.rod_position_m != x0:              # first motion of any size
            return rate_N_s * p.t, p.state()
        assert p.state().friction_stuck
    raise AssertionError("the rod never moved")


@pytest.mark.parametrize("dev", ["thesis_rig", "sim_rig"])
def test_rod_still_until_force_exceeds_stiction(dev, request):
    d = request.getfixturevalue(dev)
    mean, st = _ramp_until_motion(d)
    fs = d.friction.stiction_N
    assert abs(st.piston_force_N) == pytest.approx(fs, rel=0.05)
    assert mean >= 0.95 * fs


@pytest.mark.parametrize("dev", ["thesis_rig", "sim_rig"])
def test_dither_breaks_away_at_lower_applied_force(dev, request):
    d = request.getfixturevalue(dev)
    fs = d.friction.stiction_N
    plain, _ = _ramp_until_motion(d)
    dithered, st = _ramp_until_motion(d, dither_N=0.5 * fs)
    assert dithered < 0.85 * plain
    assert abs(st.piston_force_N) == pytest.approx(fs, rel=0.05)   # the peak broke it


def test_knee_held_by_stiction(sim_rig):
    """With the leg attached the seal holds the knee while the net reflected load is below
    breakaway (vented cylinder, the leg a little off its rest angle)."""
    p = SimPlant(sim_rig, None, PlantConfig(emg_muscles=()))
    p.reset(knee_rad=-1.5)
    for _ in range(500):
        p.step(Command(0.0, 0.0), 1e-3)
    assert p.knee_angle_rad == -1.5
    p2 = SimPlant(sim_rig, None, PlantConfig(emg_muscles=(), friction="none"))
    p2.reset(knee_rad=-1.5)
    for _ in range(500):
        p2.step(Command(0.0, 0.0), 1e-3)
    assert p2.knee_angle_rad != pytest.approx(-1.5, abs=1e-3)
