"""The session's motion safety on the simulator: the force planner's way back (a profile
that grows toward flexion is followed no faster than the set's knee speed asks; Table 4 set
8 no longer pulls the leg into flexion), planning one tick ahead, and REST unloading before
the subject lets go."""

from __future__ import annotations

import dataclasses
import math
import warnings

import pytest

from exoapp.model.device import load_device
from exoapp.model.leg import LegModel
from exoapp.model.muscles import ModelWarning, load_model
from exoapp.model.subject import load_subject
from exoapp.optimize.inverse import InverseSolver
from exoapp.session.codes import Direction, State
from exoapp.session.engine import SEATED_HIP_RAD
from exoapp.session.planner import ForcePlanner
from exoapp.session.protocol import load_protocol


@pytest.fixture(scope="module")
def table4():
    p = load_protocol("thesis_table4")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(p.model)
    leg = LegModel(load_subject(p.subject))
    planner = ForcePlanner(p, model=model, leg=leg, linkage=load_device(p.device).linkage,
                           inverse=InverseSolver(model, leg,
                                                 constrained_joints=p.constrained_joints),
                           posture=(SEATED_HIP_RAD, 0.0))
    return p, planner


def test_return_rate_is_the_profile_slope_at_the_set_speed(table4):
    p, planner = table4
    set3, set8 = p.sets[2], p.sets[7]          # 375 N constant; 650 - 600 s
    assert planner.return_rate(set3) == pytest.approx(0.0, abs=1e-9)
    slope = 600.0 / (math.pi / 4)              # N per rad
    assert planner.return_rate(set8) == pytest.approx(slope * set8.knee_velocity_rad_s,
                                                      rel=1e-6)


def test_a_rise_on_the_way_back_is_rate_limited_extension_is_not(table4):
    p, planner = table4
    cs = p.sets[7]
    rate = planner.return_rate(cs)
    lo, hi = cs.range_rad
    # the knee flexes from the end of the range 4x faster than the set's speed
    planner.restart()
    v = -4 * cs.knee_velocity_rad_s
    t, prev = 0.0, None
    for k in range(200):
        knee = hi + v * t
        plan = planner.plan(cs, knee, v, direction=Direction.FLEXING, now_s=t)
        assert plan.muscle_desired_N == pytest.approx(planner.profile_force(cs, knee))
        if prev is not None:     # the planned (predicted) force rises at most at the rate
            assert plan.muscle_predicted_N - prev <= rate * 2e-3 + 1e-6
        prev = plan.muscle_predicted_N
        t += 2e-3
    assert prev < plan.muscle_desired_N - 100.0     # it lags the fast collapse
    # extending: the profile at once, even right after a limited stretch
    plan = planner.plan(cs, lo + 0.1, 0.6, direction=Direction.EXTENDING, now_s=t)
    assert plan.muscle_predicted_N == pytest.approx(plan.muscle_desired_N, rel=1e-9)
    # a fall on the way back is followed at once too
    planner.restart()
    planner.plan(cs, lo, -0.6, direction=Direction.FLEXING, now_s=0.0)
    plan = planner.plan(cs, hi, -0.6, direction=Direction.FLEXING, now_s=0.002)
    assert plan.muscle_predicted_N == pytest.approx(plan.muscle_desired_N, rel=1e-9)


def _after_each_tick(fn):
    """A ``run_session`` wrap_hook that calls ``fn(engine)`` after every tick."""
    def wrap(hook, engine, supervisor):
        class Watch:
            def __getattr__(self, name):
                return getattr(hook, name)

            def after(self, *args):
                hook.after(*args)
                fn(engine)
        return Watch()
    return wrap


def _set8_peak_flexion_speed(monkeypatch, limited: bool) -> tuple[str, float]:
    from exoapp.session.run import run_session

    p = load_protocol("thesis_table4")
    p = dataclasses.replace(p, sets=(dataclasses.replace(p.sets[7], index=0,
                                                         repetitions=3),))
    if not limited:
        monkeypatch.setattr(ForcePlanner, "return_rate", lambda self, cs: math.inf)
        monkeypatch.setattr(ForcePlanner, "_max_rise", lambda self, cs: math.inf)
    peak = {"v": 0.0, "step": 0.0, "prev": None, "reps": 0}

    def tick(engine):
        if engine.state is not State.TRACK:
            peak["prev"] = None
            return
        peak["v"] = min(peak["v"], engine.plant.knee_velocity_rad_s)
        f, prev = engine.f_pred, peak["prev"]
        if prev is not None and engine.direction != Direction.EXTENDING:
            peak["step"] = max(peak["step"], f - prev)
        peak["reps"] = max(peak["reps"], engine.ctx.rep)
        peak["prev"] = f

    res = run_session(p, seed=0, record=False, wrap_hook=_after_each_tick(tick))
    return res.outcome, peak["v"], peak["step"], peak["reps"]


def test_set8_return_no_longer_collapses_into_flexion(monkeypatch):
    """Set 8's force grows as the knee flexes back: unlimited, the simulated knee is pulled
    into flexion beyond the protocol's 3 rad/s (the supervisor stops the session); with
    the way back's limit the set completes and the leg stays well below it."""
    outcome, v, step, reps = _set8_peak_flexion_speed(monkeypatch, limited=True)
    assert outcome == "completed" and v > -2.6, (outcome, v)
    # no force step on the way back, repetition boundaries included (one tick at 500 Hz
    # at the set's rate is ~1 N)
    assert reps >= 2 and step < 5.0, step
    monkeypatch.undo()
    outcome, v, step, _ = _set8_peak_flexion_speed(monkeypatch, limited=False)
    assert outcome == "fault" or v < -3.0, (outcome, v)


def test_lead_plans_ahead_but_reports_the_profile_at_the_knee(table4):
    p, planner = table4
    cs = p.sets[7]                              # 650 - 600 s: the force depends on the knee
    planner.restart()
    knee, v, lead = -1.2, 0.6, 0.002
    now = planner.plan(cs, knee, v)
    ahead = planner.plan(cs, knee, v, lead_s=lead)
    there = planner.plan(cs, knee + v * lead, v)
    assert ahead.muscle_desired_N == pytest.approx(now.muscle_desired_N)
    assert ahead.muscle_predicted_N == pytest.approx(there.muscle_desired_N)
    assert ahead.force_N == pytest.approx(there.force_N)
    assert ahead.force_N != pytest.approx(now.force_N, rel=1e-6)


def test_rest_unloads_before_the_subject_lets_go():
    """At the end of a set the machine's load fades and its hold spring follows the leg
    before the virtual subject relaxes: the knee stays calm in REST (letting go at once,
    under set 6's ~450 N, swung it at 2.4-3.4 rad/s)."""
    from exoapp.session.run import run_session

    p = load_protocol("thesis_table4")
    p = dataclasses.replace(p, sets=(dataclasses.replace(p.sets[5], index=0, repetitions=2),
                                     dataclasses.replace(p.sets[0], index=1, repetitions=1)))
    peak = {"v": 0.0, "rest_ticks": 0}

    def tick(engine):
        if engine.state is State.REST:
            peak["rest_ticks"] += 1
            peak["v"] = max(peak["v"], abs(engine.plant.knee_velocity_rad_s))

    res = run_session(p, seed=0, record=False, wrap_hook=_after_each_tick(tick))
    assert res.outcome == "completed" and peak["rest_ticks"] > 100
    assert peak["v"] < 1.5, peak["v"]


def test_the_plan_models_the_subjects_passive_joint_viscosity(table4):
    """The subject's passive knee viscosity (``joints.damping_Nms_rad``, applied by the
    simulated leg) is in the plan: ``tau_muscle + tau_act + p + c qd = 0``."""
    p, planner = table4
    c = planner.leg.joint_damping_Nms_rad
    assert c == pytest.approx(0.3)                     # the thesis subject file's value
    cs, knee, v = p.sets[2], -1.2, 0.6
    rigid_leg = LegModel(dataclasses.replace(load_subject(p.subject), joint_damping_Nms_rad=0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(p.model)
    rigid = ForcePlanner(p, model=model, leg=rigid_leg, linkage=planner.link,
                         inverse=InverseSolver(model, rigid_leg,
                                               constrained_joints=p.constrained_joints),
                         posture=(SEATED_HIP_RAD, 0.0))
    a, b = planner.plan(cs, knee, v), rigid.plan(cs, knee, v)
    # the same muscle force asked for, the actuator supplies c v less torque (+ = flexion)
    assert a.muscle_predicted_N == pytest.approx(b.muscle_predicted_N, abs=1e-6)
    assert a.torque_Nm - b.torque_Nm == pytest.approx(-c * v, abs=1e-9)
    assert planner.plan(cs, knee, 0.0).torque_Nm == pytest.approx(rigid.plan(cs, knee, 0.0)
                                                                  .torque_Nm, abs=1e-9)
    # the inverse solver's passive side carries it too
    inv = planner.inv
    q, qd = (SEATED_HIP_RAD, knee, 0.0), (0.0, v, 0.0)
    assert inv.passive(q, qd)[1] - rigid.inv.passive(q, qd)[1] == pytest.approx(c * v)


class _Lying:
    """A profile whose force depends on time (so evaluated per tick, not tabulated) and
    leaves the muscle's range late in a repetition (a check before the session sees a
    different time)."""

    def __init__(self, late_N: float):
        self.late_N = late_N

    def uses(self):
        return None

    def desired(self, state, params):
        return {"rectus_femoris": 200.0 if state.time_s < 1.0 else self.late_N}


@pytest.mark.parametrize("late_N", [5000.0, -50.0])
def test_a_desired_force_beyond_the_muscles_range_at_run_time_is_a_profile_error(
        table4, late_N, monkeypatch):
    from exoapp.errors import ProfileError
    p, planner = table4
    cs = dataclasses.replace(p.sets[0], profile_impl=_Lying(late_N), profile="liar",
                             index=99)
    monkeypatch.setitem(planner._tables, 99, False)   # as the planner finds such a profile
    knee = cs.range_rad[0] + 0.1
    assert planner.profile_force(cs, knee, time_s=0.5) == 200.0
    with pytest.raises(ProfileError) as ei:
        planner.profile_force(cs, knee, time_s=2.0, repetition=3)
    msg = str(ei.value)
    assert "profile 'liar'" in msg and f"{late_N:g} N of rectus_femoris" in msg
    assert "f_max" in msg and "repetition 3" in msg
