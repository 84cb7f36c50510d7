"""SimPlant API: Sample mapping, determinism, fast path == component path, modes."""

import math

import numpy as np
import pytest

from exoapp.errors import ConfigError, InputError
from exoapp.io.channels import SAFE_COMMAND, Command, Sample
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant, _make_sample
from exoapp.sim.subject import VirtualSubject


def _run(p, n=1500, seed_cmd=0):
    rng = np.random.default_rng(seed_cmd)
    out = []
    c = SAFE_COMMAND
    for k in range(n):
        if k % 40 == 0:
            c = Command(rng.uniform(0, 10), rng.uniform(0, 10))
        p.step(c, 1e-3)
        out.append(p.sample())
    return out


def test_sample_maps_onto_channels(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig(emg_muscles=("rectus_femoris",
                                                                     "vasti")))
    s0 = p.sample()
    assert isinstance(s0, Sample) and s0.seq == 0 and s0.t_s == 0.0
    p.step(Command(5.0, 5.0), 1e-3)
    s = p.sample()
    assert s.seq == 1 and s.t_s == pytest.approx(1e-3)
    assert len(s.emg_V) == 2 and p.emg_muscles == ("rectus_femoris", "vasti")
    assert s is p.sample()                               # cached until the next step
    assert s.pressure_a_Pa == pytest.approx(p.pressure_a_Pa, abs=5e3)
    assert s.knee_angle_rad == pytest.approx(p.knee_angle_rad, abs=0.02)
    assert p.channels[-2:] == ("emg_rectus_femoris_V", "emg_vasti_V")


def test_fast_sample_factory_equals_constructor():
    args = (1.5, 2e5, 3e5, -12.5, 0.1, -1.2, (0.01, -0.02), 7)
    assert _make_sample(*args) == Sample(*args)


def test_deterministic_for_a_seed(sim_rig):
    a = _run(SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=5)))
    b = _run(SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=5)))
    c = _run(SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=6)))
    assert a == b
    assert a != c
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=5))
    _run(p, 300)
    p.reset(5)
    assert _run(p) == a


def test_fused_kernel_equals_component_path(sim_rig):
    fast = SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=1))
    slow = SimPlant(sim_rig, VirtualSubject(), PlantConfig(seed=1), use_kernel=False)
    assert fast._kernel is not None and slow._kernel is None
    a, b = _run(fast, 3000), _run(slow, 3000)
    assert a == b
    sa, sb = fast.state(), slow.state()
    assert sa == sb


def test_ground_truth_accessors(sim_rig):
    p = SimPlant(sim_rig, VirtualSubject(), PlantConfig())
    _run(p, 2000)
    st = p.state()
    assert st.knee_angle_rad == p.knee_angle_rad and st.q_rad == p.q
    assert st.actuator_force_N == p.actuator_force_N
    assert st.actuator_torque_Nm == pytest.approx(
        -sim_rig.linkage.moment_arm(p.knee_angle_rad) * p.actuator_force_N, rel=1e-9)
    assert st.muscle_names == p.muscle_names and len(p.muscle_forces_N) == 9
    assert st.muscle_force("rectus_femoris") == p.muscle_force("rectus_femoris")
    assert st.phase in ("hold", "moving")
    assert st.piston_force_N == pytest.approx(
        p.pressure_a_Pa * sim_rig.cylinder.area_a_m2 - p.pressure_b_Pa
        * sim_rig.cylinder.area_b_m2 - 101325.0 * sim_rig.cylinder.area_rod_m2)
    tau = st.muscle_torque_Nm
    assert len(tau) == 3 and tau[1] == pytest.approx(
        float(p.true_model.moment_arms(p.q)[1] @ np.array(p.muscle_forces_N)))


def test_invalid_step_and_nan_command(sim_rig):
    p = SimPlant(sim_rig, None, PlantConfig(mechanics="clamped", initial_pressure_a_Pa=5e5,
                                            initial_spool_V=5.0))
    with pytest.raises(InputError):
        p.step(SAFE_COMMAND, 0.0)
    with pytest.raises(InputError):
        p.step(SAFE_COMMAND, math.inf)
    for _ in range(500):
        p.step(Command(math.nan, math.nan), 1e-3)    # the valve sees the safe voltage
    assert p.pressure_a_Pa == pytest.approx(101325.0, rel=1e-3)


@pytest.mark.parametrize("mode", ["knee", "leg3", "clamped", "free_rod"])
def test_every_mode_runs_without_subject(sim_rig, mode):
    p = SimPlant(sim_rig, None, PlantConfig(mechanics=mode))
    for k in range(400):
        p.step(Command.from_effort(2.0 * math.sin(k * 0.02)), 1e-3)
        s = p.sample()
    assert all(math.isfinite(v) for v in (s.pressure_a_Pa, s.pressure_b_Pa, s.force_N))
    assert 0.0 <= p.rod_position_m <= sim_rig.cylinder.stroke_m + 1e-3
    assert p.muscle_forces_N == () and p.intent is None
    if mode in ("clamped", "free_rod"):
        assert math.isnan(s.knee_angle_rad)


def test_rom_stops_are_stiff_but_stable(sim_rig):
    """Full pull with no subject: the knee rests on its stop, a few hundredths in."""
    p = SimPlant(sim_rig, None, PlantConfig(emg_muscles=()))
    qs = []
    for _ in range(3000):
        p.step(Command(0.0, 10.0), 1e-3)
        qs.append(p.knee_angle_rad)
    lo = sim_rig.limits.knee_min_rad
    assert min(qs) > lo - 0.08
    assert np.std(qs[-500:]) < 1e-4 and qs[-1] < lo


def test_config_validation():
    with pytest.raises(ConfigError, match="mechanics"):
        PlantConfig(mechanics="hover")
    with pytest.raises(ConfigError, match="posture"):
        PlantConfig(posture_rad=(0.0, 1.0))
    with pytest.raises(ConfigError, match="knee_rom"):
        PlantConfig(knee_rom_rad=(0.0, -1.0))
    with pytest.raises(ConfigError):
        PlantConfig(control_period_s=0.0)


def test_config_refuses_what_it_would_ignore_or_misread():
    """A protocol's `plant = { sensor_noise = "false" }` (a string: noise stayed on) and a
    clamp position with a leg (silently ignored) were accepted (review pass)."""
    with pytest.raises(ConfigError, match="sensor_noise.*true or false"):
        PlantConfig(sensor_noise="false")
    with pytest.raises(ConfigError, match="attach_actuator"):
        PlantConfig(attach_actuator=1)
    for mech in ("knee", "leg3"):
        with pytest.raises(ConfigError, match="clamp_rod_m.*only to mechanics"):
            PlantConfig(mechanics=mech, clamp_rod_m=0.1)
    assert PlantConfig(mechanics="clamped", clamp_rod_m=0.1).clamp_rod_m == 0.1


def test_lugre_friction_and_adiabatic_chambers_take_the_component_path(sim_rig):
    import dataclasses

    from exoapp.model.friction import LuGreFriction

    dev = dataclasses.replace(
        sim_rig, friction=LuGreFriction(60.0, 40.0, 200.0, bristle_stiffness_N_m=2e5,
                                        bristle_damping_N_s_m=1000.0),
        cylinder=dataclasses.replace(sim_rig.cylinder, polytropic_index=1.4))
    p = SimPlant(dev, VirtualSubject(), PlantConfig())
    assert p._kernel is None
    _run(p, 2000)
    assert all(math.isfinite(v) for v in (p.knee_angle_rad, p.pressure_a_Pa, p.pressure_b_Pa))
    assert dev.limits.knee_min_rad - 0.1 < p.knee_angle_rad < dev.limits.knee_max_rad + 0.1
