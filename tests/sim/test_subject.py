"""Virtual subject: static optimization, perturbations, cohort, intent, must-show (d)."""

import dataclasses
import math

import numpy as np
import pytest

from exoapp.errors import ConfigError
from exoapp.io.channels import Command
from exoapp.optimize.static_opt import StaticOptimizer
from exoapp.sim.config import PlantConfig
from exoapp.sim.experiments import subject_run
from exoapp.sim.intent import IntentControl, IntentParams, Phase, Stroke
from exoapp.sim.nervous import compile_arm, so_single_joint
from exoapp.sim.plant import SimPlant
from exoapp.sim.subject import (MotorParams, Perturbations, VirtualSubject, generate_subjects,
                                perturb_model)


@pytest.fixture(scope="module")
def nominal(model):
    return model


# ---------------------------------------------------------------------- static optimization
def test_single_joint_so_matches_static_optimizer(nominal):
    so = StaticOptimizer(nominal, ("knee",))
    sig = nominal.specific_tension_N_per_cm2
    h = [0.5 * f * f / sig ** 2 for f in nominal.f_max]
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = [0.0, rng.uniform(-2.0, -0.1), 0.0]
        arms = nominal.moment_arms(q)
        cap = so.capacity(q, arms)[1]
        tau = rng.uniform(cap[0], cap[1]) * 0.999
        f = so_single_joint(list(arms[1]), h, list(nominal.f_max), tau)
        ref = so.solve(q, [0.0, tau, 0.0], method="qp").forces_N
        assert np.allclose(f, ref, atol=1e-3 * max(1.0, abs(tau)))
        assert sum(a * x for a, x in zip(arms[1], f)) == pytest.approx(tau, abs=1e-6)


def test_sanity_value_from_the_seed_notes(nominal):
    q = [0.0, -math.pi / 2, 0.0]
    arms = nominal.moment_arms(q)
    sig = nominal.specific_tension_N_per_cm2
    h = [0.5 * f * f / sig ** 2 for f in nominal.f_max]
    f = so_single_joint(list(arms[1]), h, list(nominal.f_max), -128.0)
    assert f[nominal.index("rectus_femoris")] == pytest.approx(200, abs=5)
    assert f[nominal.index("vasti")] == pytest.approx(4790, abs=40)


def test_compiled_arms_equal_model(nominal):
    for m in nominal.muscles:
        for a in m.arms:
            fn = compile_arm(a)
            for t in np.linspace(-2.1, 1.7, 23):
                assert fn(float(t)) == pytest.approx(a(float(t)), rel=1e-12, abs=1e-15)


# ---------------------------------------------------------------------- perturbations, cohort
def test_perturbations_scale_fmax_and_arms_exactly(nominal):
    pert = Perturbations({"rectus_femoris": 1.2, "vasti": 0.8},
                         {"rectus_femoris": 1.1, "vasti.knee": 0.9})
    true = perturb_model(nominal, pert)
    i, j = nominal.index("rectus_femoris"), nominal.index("vasti")
    assert true.f_max[i] == pytest.approx(1.2 * nominal.f_max[i])
    assert true.f_max[j] == pytest.approx(0.8 * nominal.f_max[j])
    for q in ([0.3, -1.2, 0.0], [1.5, -0.8, 0.1]):
        a0, a1 = nominal.moment_arms(q), true.moment_arms(q)
        assert a1[:, i] == pytest.approx(1.1 * a0[:, i])
        assert a1[1, j] == pytest.approx(0.9 * a0[1, j])
        other = [k for k in range(len(nominal.names)) if k not in (i, j)]
        assert np.array_equal(a1[:, other], a0[:, other])
    assert perturb_model(nominal, Perturbations()) is nominal
    with pytest.raises(ConfigError, match="unknown muscle"):
        perturb_model(nominal, Perturbations({"quadriceps": 1.1}))


def test_generate_subjects_deterministic_and_distinct():
    a = generate_subjects(4, seed=7)
    b = generate_subjects(4, seed=7)
    c = generate_subjects(4, seed=8)
    assert [s.name for s in a] == ["S01", "S02", "S03", "S04"]
    assert a == b
    assert a != c
    assert len({s.seed for s in a}) == 4
    assert len({s.body.height_m for s in a}) == 4
    assert all(not s.perturbations.is_identity for s in a)


def test_true_model_differs_from_the_controllers(sim_rig, nominal):
    vs = VirtualSubject(perturbations=Perturbations({"vasti": 0.5}))
    p = SimPlant(sim_rig, vs, PlantConfig(emg_muscles=()))
    assert p.true_model.f_max[nominal.index("vasti")] == pytest.approx(2600.0)
    assert p.nominal_model.f_max[nominal.index("vasti")] == pytest.approx(5200.0)


# ---------------------------------------------------------------------- intent
def test_stroke_profile_smooth_and_bounded():
    s = Stroke(1.0, -math.pi / 2, -math.pi / 4, 0.35, 0.3)
    ts = np.linspace(0.9, 1.0 + s.duration + 0.1, 3001)
    q, v, a = np.array([s.at(float(t)) for t in ts]).T
    assert q[0] == -math.pi / 2 and q[-1] == -math.pi / 4
    assert np.all(np.diff(q) >= -1e-12)
    assert v.max() == pytest.approx(0.35, rel=1e-6)
    assert np.max(np.abs(np.diff(q))) < 0.36 * (ts[1] - ts[0]) + 1e-12
    assert np.allclose(np.gradient(q, ts)[5:-5], v[5:-5], atol=2e-3)


def test_intent_hook_phases():
    ic = IntentControl(IntentParams(autostart_s=None, repetitions=2), np.random.default_rng(0))
    ic.update(0.0, -math.pi / 2)
    assert ic.phase is Phase.HOLD
    ic.engage()
    ic.update(0.1, -math.pi / 2)
    assert ic.phase is Phase.ENGAGE and ic.engage_effort(0.85) == pytest.approx(20.0)
    ic.start()
    ic.update(0.2, -math.pi / 2)
    assert ic.phase is Phase.MOVING and ic.repetitions_target == 2
    t = 0.2
    while ic.phase is Phase.MOVING and t < 60:
        t += 0.005
        ic.update(t, ic.reference(t)[0])
    assert ic.repetitions_done == 2 and ic.done
    assert ic.reference(t)[0] == pytest.approx(-math.pi / 2)
    ic.start(1)
    ic.update(t + 0.01, -math.pi / 2)
    ic.stop()
    ic.update(t + 0.5, -1.4)
    assert ic.phase is Phase.HOLD and ic.reference(t + 0.6)[0] == -1.4
    ic.relax()
    ic.update(t + 0.7, -1.4)
    assert ic.phase is Phase.RELAXED


def test_intent_waits_for_a_blocked_limb():
    ic = IntentControl(IntentParams(autostart_s=0.0, max_lead_rad=0.1), np.random.default_rng(0))
    t = 0.0
    for _ in range(400):                  # 2 s with the knee blocked at the start
        t += 0.005
        ic.update(t, -math.pi / 2, -math.pi / 2)
        ic.reference(t)
    q_int = ic.reference(t)[0]
    assert q_int - (-math.pi / 2) <= 0.1 + 0.35 * 0.005 + 1e-9


def test_plant_intent_hook_and_emg_threshold_wait(sim_rig):
    """The thesis sequence: engage (isometric, machine holding), EMG rises, then move."""
    vs = VirtualSubject(intent=IntentParams(autostart_s=None, repetitions=1))
    p = SimPlant(sim_rig, vs, PlantConfig(initial_spool_V=5.0, initial_pressure_a_Pa=4e5,
                                          initial_pressure_b_Pa=4e5))
    assert p.intent.phase is Phase.HOLD
    for _ in range(300):
        p.step(Command(5.0, 5.0), 1e-3)       # valves closed: the air springs hold the rod
    a0 = p.activation("rectus_femoris")
    p.intent.engage()
    for _ in range(1500):
        p.step(Command(5.0, 5.0), 1e-3)
    a1 = p.activation("rectus_femoris")
    assert a1 > a0 + 0.01
    assert abs(p.knee_angle_rad + math.pi / 2) < 0.1   # still (isometric)
    p.intent.start()
    for _ in range(8000):
        p.step(Command(0.0, 0.0), 1e-3)
        if p.intent.done:
            break
    assert p.intent.repetitions_done == 1
    assert SimPlant(sim_rig, None, PlantConfig()).intent is None


def test_emg_leads_force_by_the_electromechanical_delay(sim_rig):
    vs = VirtualSubject(motor=MotorParams(electromechanical_delay_s=0.05))
    p = SimPlant(sim_rig, vs, PlantConfig(emg_muscles=()))
    act, force = [], []
    for _ in range(4000):
        p.step(Command(0.0, 0.0), 1e-3)
        act.append(p.activation("rectus_femoris"))
        force.append(p.muscle_force("rectus_femoris") / p.true_model.f_max[
            p.true_model.index("rectus_femoris")])
    act, force = np.array(act), np.array(force)
    lag = 50
    assert np.allclose(force[lag + 5:], act[5:-lag], atol=0.02)


# ---------------------------------------------------------------------- must-show (d)
@pytest.fixture(scope="module")
def ten_reps(sim_rig):
    return [subject_run(sim_rig, VirtualSubject(), resist_force_N=f, repetitions=10,
                        record_every=20) for f in (100.0, 300.0)]


def test_subject_does_ten_reps_and_reaches_the_range(ten_reps):
    for r in ten_reps:
        assert r.repetitions_done == 10
        assert r.knee_min_rad <= -math.pi / 2 + 0.05
        assert r.knee_max_rad >= -math.pi / 4 - 0.05
        assert r.knee_max_rad <= -math.pi / 4 + 0.2 and r.knee_min_rad >= -math.pi / 2 - 0.2
        err = (r.knee_rad - r.intended_rad)[r.moving]
        assert np.sqrt(np.mean(err ** 2)) < 0.08


def test_target_muscle_emg_rises_with_the_resistance(ten_reps):
    low, high = ten_reps
    assert high.mean_envelope_mvc > 1.8 * low.mean_envelope_mvc
    assert high.mean_target_force_N > 1.8 * low.mean_target_force_N
    # the envelope tracks the true force of the target muscle (normalized EMG ~ activation)
    f_max = 1000.0
    assert high.mean_envelope_mvc == pytest.approx(high.mean_target_force_N / f_max, rel=0.3)


def test_subject_config_errors(sim_rig):
    with pytest.raises(ConfigError, match="no leg"):
        SimPlant(sim_rig, VirtualSubject(), PlantConfig(mechanics="clamped"))
    with pytest.raises(ConfigError):
        MotorParams(kp_Nm_rad=-1.0)
    with pytest.raises(ConfigError):
        IntentParams(repetitions=-1)
    with pytest.raises(ConfigError):
        VirtualSubject(name="")
    with pytest.raises(ConfigError, match="unknown EMG muscle"):
        SimPlant(sim_rig, VirtualSubject(), PlantConfig(emg_muscles=("quads",)))


def test_leg3_subject_holds_hip_and_ankle(sim_rig):
    vs = VirtualSubject(intent=dataclasses.replace(IntentParams(), repetitions=1))
    p = SimPlant(sim_rig, vs, PlantConfig(mechanics="leg3", emg_muscles=()))
    for _ in range(3000):
        p.step(Command(0.0, 0.0), 1e-3)
    hip, knee, ankle = p.q
    assert abs(hip - math.pi / 2) < 0.15 and abs(ankle) < 0.3
    assert -math.pi / 2 - 0.2 < knee < -math.pi / 4 + 0.2


@pytest.mark.parametrize("kernel", [True, False])
def test_intrinsic_impedance_follows_a_continuous_intended_trajectory(sim_rig, kernel):
    """The muscles' intrinsic stiffness acts about the intended trajectory, which moves
    continuously: between two 200 Hz nervous-system updates its rest point advances with
    the intended velocity. (It was held as a 200 Hz staircase: at 0.6 rad/s and ~450 N m/rad
    the impedance torque then jumped ~1.3 N m every 5 ms, a +-20 N sawtooth on the rectus
    femoris' true force.)"""
    vs = VirtualSubject(intent=IntentParams(velocity_rad_s=0.6, repetitions=1))
    p = SimPlant(sim_rig, vs, PlantConfig(emg_muscles=()), use_kernel=kernel)
    imp, q_ref, q_int = [], [], []
    for _ in range(2500):
        p.step(Command(0.0, 0.0), 1e-3)
        p._sync()
        imp.append(p.impedance_torque_Nm)
        q_ref.append(p.mech.q_ref[1])
        q_int.append(p.ns.intent.reference(p.t)[0])
    imp, q_ref, q_int = np.array(imp), np.array(q_ref), np.array(q_int)
    cruise = slice(1300, 2100)                 # mid-stroke: the intent moves at ~0.6 rad/s
    dq = np.diff(q_int[cruise])
    assert dq.mean() > 0.5e-3                  # it does move
    # the rest point tracks the intent within a millisecond's travel (was up to 5 ms')
    assert np.max(np.abs(q_ref[cruise] - q_int[cruise])) < 1.5e-3
    # and the impedance torque changes smoothly from one ms to the next
    assert np.max(np.abs(np.diff(imp[cruise]))) < 0.2


def test_the_plant_applies_the_subjects_passive_joint_viscosity(sim_rig):
    from exoapp.model.subject import load_subject
    body = dataclasses.replace(load_subject(), joint_damping_Nms_rad=0.7)
    assert SimPlant(sim_rig, VirtualSubject(body=body), PlantConfig()).mech.damping == 0.7
    assert SimPlant(sim_rig, VirtualSubject(body=body),
                    PlantConfig(joint_damping_Nms_rad=0.1)).mech.damping == 0.1
    assert SimPlant(sim_rig, None, PlantConfig()).mech.damping == 0.3   # the shipped subject
    with pytest.raises(ConfigError, match="joint_damping_Nms_rad"):
        PlantConfig(joint_damping_Nms_rad=-1.0)
