"""Sensors (range, noise, 16-bit quantization, latency, tracker rate) and fault injection."""

import math

import numpy as np
import pytest

from exoapp.errors import ConfigError
from exoapp.io.channels import Command
from exoapp.sim.config import PlantConfig
from exoapp.sim.faults import FaultSpec
from exoapp.sim.plant import SimPlant
from exoapp.sim.subject import VirtualSubject


def _clamped(dev, **kw):
    return SimPlant(dev, None, PlantConfig(mechanics="clamped", emg_muscles=(), **kw))


def test_quantization_noise_and_range(thesis_rig):
    p = _clamped(thesis_rig, initial_pressure_a_Pa=3e5, initial_spool_V=5.0)
    f, pa = [], []
    for _ in range(3000):
        p.step(Command(5.0, 5.0), 1e-3)
        s = p.sample()
        f.append(s.force_N)
        pa.append(s.pressure_a_Pa)
    f, pa = np.array(f), np.array(pa)
    lsb_f = 2 * 222.4 / 2 ** 16
    assert np.allclose(f / lsb_f, np.round(f / lsb_f), atol=1e-6)
    lsb_p = 2 * 1.0e6 / 2 ** 16
    assert np.allclose((pa - 101325.0) / lsb_p, np.round((pa - 101325.0) / lsb_p), atol=1e-6)
    assert np.std(f) == pytest.approx(thesis_rig.sensors.load_cell.noise_N, rel=0.15)
    assert np.std(pa) == pytest.approx(thesis_rig.sensors.pressure.noise_Pa, rel=0.15)
    assert np.mean(f) == pytest.approx(p.actuator_force_N, abs=0.05)
    # beyond the 50 lbf load cell the reading rails
    p2 = _clamped(thesis_rig)
    for _ in range(800):
        p2.step(Command(10.0, 0.0), 1e-3)
    assert p2.actuator_force_N > 300 and p2.sample().force_N == pytest.approx(222.4, abs=0.01)


def test_daq_latency_in_ticks(sim_rig):
    for lat in (0.0, 0.003):
        p = _clamped(sim_rig, sensor_noise=False, daq_latency_s=lat)
        true, meas = [], []
        for _ in range(300):
            p.step(Command(8.0, 2.0), 1e-3)
            true.append(p.actuator_force_N)
            meas.append(p.sample().force_N)
        k = int(round(lat / 1e-3))
        lsb = 2 * 5000.0 / 2 ** 16
        assert np.allclose(meas[k + 1:], true[1:len(true) - k], atol=lsb)


def test_tracker_rate_latency_and_derived_rod(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig(emg_muscles=()))
    knees, changes = [], []
    last = None
    for k in range(3000):
        p.step(Command(0.0, 0.0), 1e-3)
        s = p.sample()
        if last is not None and s.knee_angle_rad != last:
            changes.append(p.t)
        last = s.knee_angle_rad
        knees.append((p.knee_angle_rad, s.knee_angle_rad, s.rod_position_m))
    gaps = np.diff(changes)
    assert gaps.min() >= 1 / 120.0 - 1.5e-3
    assert np.median(gaps) == pytest.approx(1 / 120, abs=1.5e-3)
    k = np.array(knees)
    res = math.radians(0.025)
    assert np.allclose(k[:, 1] / res, np.round(k[:, 1] / res), atol=1e-6)
    assert np.allclose(k[:, 2], [sim_rig.linkage.rod_length(v) for v in k[:, 1]])
    assert np.max(np.abs(k[:, 0] - k[:, 1])) < 0.05


def test_rod_position_mode_and_free_rod(sim_rig):
    p = SimPlant(sim_rig, None, PlantConfig(position_measures="rod", emg_muscles=()))
    p.step(Command(0.0, 0.0), 1e-3)
    s = p.sample()
    assert math.isnan(s.knee_angle_rad) and s.rod_position_m == pytest.approx(
        p.rod_position_m, abs=1e-3)


@pytest.mark.parametrize("mode,check", [
    ("stuck", lambda v, ref, lo, hi: np.all(v == v[0])),
    ("nan", lambda v, ref, lo, hi: np.all(np.isnan(v))),
    ("rail", lambda v, ref, lo, hi: np.all(v == hi)),
    ("dropout", lambda v, ref, lo, hi: np.all(v == 0.0)),
])
def test_fault_modes_force_channel(sim_rig, mode, check):
    p = _clamped(sim_rig)
    p.inject_fault("force_N", mode, start_s=0.2, duration_s=0.1)
    vals = []
    for _ in range(400):
        p.step(Command.from_effort(3 * math.sin(2 * math.pi * 2 * p.t)), 1e-3)
        vals.append((p.t, p.sample().force_N))
    t, v = np.array(vals).T
    win = (t >= 0.2 + 1e-9) & (t <= 0.3 - 1e-9)
    lo, hi, _ = p.sensors.channel_limits("force_N")
    assert check(v[win], None, lo, hi)
    assert np.all(np.isfinite(v[t > 0.31])) and len(set(v[t > 0.31])) > 10


def test_spike_dropout_probability_and_tracker_dropout(sim_rig):
    p = _clamped(sim_rig, sensor_noise=False, initial_pressure_b_Pa=3e5, initial_spool_V=5.0)
    p.inject_fault("pressure_a_Pa", "spike", start_s=0.05, magnitude=2e5)
    p.inject_fault("rod_position_m", "dropout", start_s=0.1, duration_s=0.05)
    p.inject_fault("pressure_b_Pa", "dropout", start_s=0.0, probability=0.3)
    pa, rod, pb = [], [], []
    for _ in range(200):
        p.step(Command(5.0, 5.0), 1e-3)
        s = p.sample()
        pa.append(s.pressure_a_Pa)
        rod.append((p.t, s.rod_position_m))
        pb.append(s.pressure_b_Pa)
    pa = np.array(pa)
    assert np.sum(pa > 101325 + 1e5) == 1                  # exactly one spiked sample
    t, r = np.array(rod).T
    assert np.all(np.isnan(r[(t > 0.1) & (t < 0.15)])) and np.all(np.isfinite(r[t > 0.16]))
    frac = np.mean(np.array(pb) == 101325.0)
    assert 0.15 < frac < 0.45


def test_emg_liftoff_and_clear(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig())
    p.inject_fault(FaultSpec("emg_rectus_femoris_V", "liftoff", 0.1, 0.2))
    e = []
    for _ in range(500):
        p.step(Command(0.0, 0.0), 1e-3)
        e.append((p.t, p.sample().emg_V[0]))
    t, v = np.array(e).T
    assert np.max(np.abs(v[(t > 0.1) & (t < 0.3)])) > 3.0
    assert np.max(np.abs(v[t > 0.31])) < 1.0
    p.inject_fault("force_N", "nan", start_s=0.0)
    p.clear_faults("force_N")
    p.step(Command(0.0, 0.0), 1e-3)
    assert math.isfinite(p.sample().force_N)


def test_fault_errors(sim_rig):
    p = _clamped(sim_rig)
    with pytest.raises(ConfigError, match="unknown channel"):
        p.inject_fault("torque", "nan")
    with pytest.raises(ConfigError, match="unknown fault mode"):
        FaultSpec("force_N", "melt", 0.0)
    with pytest.raises(ConfigError, match="EMG"):
        FaultSpec("force_N", "liftoff", 0.0)


def test_faults_from_config_survive_reset(sim_rig):
    p = SimPlant(sim_rig, None, PlantConfig(mechanics="clamped", emg_muscles=(),
                                            faults=(FaultSpec("force_N", "nan", 0.0),)))
    p.step(Command(5.0, 5.0), 1e-3)
    assert math.isnan(p.sample().force_N)
    p.reset()
    p.step(Command(5.0, 5.0), 1e-3)
    assert math.isnan(p.sample().force_N)
