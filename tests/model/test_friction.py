"""Seal friction: Karnopp (thesis Eq. 12) and LuGre, driven as the simulator must."""

import math

import pytest

from exoapp.errors import ConfigError
from exoapp.model.friction import (
    REST, FrictionState, KarnoppFriction, LuGreFriction, friction_force, friction_step,
)

FS = 15.0
KARNOPP = KarnoppFriction(stiction_N=FS, viscous_N_s_m=40.0)
LUGRE = LuGreFriction(stiction_N=FS, coulomb_N=10.0, viscous_N_s_m=40.0,
                      stribeck_velocity_m_s=0.01, bristle_stiffness_N_m=1e5,
                      bristle_damping_N_s_m=300.0)
MASS = 0.2
DT = 1e-4


def run(model, applied, t_end, mass=MASS, dt=DT):
    """Drive a mass with applied(t); return (times, positions, velocities)."""
    x = v = t = 0.0
    st = REST
    xs, vs, ts = [], [], []
    while t < t_end:
        x, v, _, st = friction_step(model, x, v, applied(t), mass, dt, st)
        t += dt
        ts.append(t)
        xs.append(x)
        vs.append(v)
    return ts, xs, vs


def breakaway_mean_force(model, amplitude=0.0, freq=20.0, ramp_N_s=10.0, moved=1e-3):
    """Slow ramp of the mean force (plus optional dither); mean force when x > moved."""
    def applied(t):
        return ramp_N_s * t + amplitude * math.sin(2 * math.pi * freq * t)
    ts, xs, _ = run(model, applied, 3.0 * FS / ramp_N_s)
    for t, x in zip(ts, xs):
        if abs(x) > moved:
            return ramp_N_s * t
    return math.inf


def test_karnopp_at_rest_balances_applied_up_to_stiction():
    for fa in (-FS, -7.0, 0.0, 3.0, FS):
        f, st = friction_force(KARNOPP, 0.0, fa, REST)
        assert f == pytest.approx(-fa) and st.stuck
    f, st = friction_force(KARNOPP, 0.0, FS + 1, REST)
    assert f == pytest.approx(-FS) and not st.stuck
    f, st = friction_force(KARNOPP, 0.0, -FS - 1, REST)
    assert f == pytest.approx(FS) and not st.stuck


def test_karnopp_viscous_when_moving():
    for v in (-0.3, -0.01, 0.002, 0.1, 1.0):
        f, st = friction_force(KARNOPP, v, 1000.0, REST)
        assert f == pytest.approx(-40.0 * v) and not st.stuck
    withc = KarnoppFriction(stiction_N=FS, viscous_N_s_m=40.0, coulomb_N=5.0)
    assert friction_force(withc, 0.1, 0.0)[0] == pytest.approx(-(4.0 + 5.0))
    assert friction_force(withc, -0.1, 0.0)[0] == pytest.approx(4.0 + 5.0)


@pytest.mark.parametrize("fa", [0.5 * FS, 0.99 * FS, -0.99 * FS])
def test_karnopp_rod_stays_still_below_stiction(fa):
    _, xs, vs = run(KARNOPP, lambda t: fa, 1.0)
    assert max(map(abs, xs)) == 0.0 and max(map(abs, vs)) == 0.0


def test_karnopp_rod_moves_above_stiction_at_viscous_speed():
    fa = 2 * FS
    _, xs, vs = run(KARNOPP, lambda t: fa, 1.0)
    assert xs[-1] > 0.1
    assert vs[-1] == pytest.approx(fa / 40.0, rel=1e-3)   # steady: Fa = Cv v


def test_karnopp_breakaway_at_stiction_on_a_slow_ramp():
    # thesis Sec. 5.4: slow saw-tooth force ramp until the rod moves
    assert breakaway_mean_force(KARNOPP) == pytest.approx(FS, rel=0.02)


def test_karnopp_dither_breaks_stiction_at_lower_mean_force():
    plain = breakaway_mean_force(KARNOPP)
    dithered = breakaway_mean_force(KARNOPP, amplitude=5.0)
    assert dithered < plain - 3.0
    assert dithered == pytest.approx(FS - 5.0, abs=1.5)  # peak force reaches Fs


def test_karnopp_sticks_again_at_velocity_zero_crossing():
    """A light, fast-moving rod released with no load decelerates and sticks (the
    zero-crossing rule), even when one step's velocity change spans the stick band."""
    x, v, st = 0.0, 0.5, REST
    for _ in range(20000):
        x, v, _, st = friction_step(KARNOPP, x, v, 0.0, 0.01, 1e-3, st)
    assert v == 0.0 and st.stuck
    x_stuck = x
    for _ in range(100):
        x, v, _, st = friction_step(KARNOPP, x, v, 0.9 * FS, 0.01, 1e-3, st)
    assert x == x_stuck


def test_lugre_holds_below_stiction_with_presliding_only():
    """A load ramped up to 0.8 Fs (above Fc) is held. (A *step* to a load between Fc and
    Fs can break a light rod free: the transient overshoots the Stribeck velocity.)"""
    fa = 0.8 * FS
    _, xs, vs = run(LUGRE, lambda t: fa * min(1.0, t / 0.5), 1.5)
    assert abs(xs[-1]) < 5e-4                   # sub-mm pre-sliding (bristles)
    assert abs(vs[-1]) < 1e-5
    assert xs[-1] == pytest.approx(xs[-2000], abs=2e-6)  # not creeping


def test_lugre_slides_above_stiction_and_steady_force():
    _, xs, vs = run(LUGRE, lambda t: 1.5 * FS, 1.0)
    assert xs[-1] > 0.05
    v = vs[-1]
    g = 10.0 + 5.0 * math.exp(-(v / 0.01) ** 2)
    st = FrictionState(False, g / 1e5)
    f, _ = friction_force(LUGRE, v, 0.0, st, 1e-3)
    assert f == pytest.approx(-(g + 40.0 * v), rel=1e-6)
    assert v == pytest.approx((1.5 * FS - 10.0) / 40.0, rel=0.02)


def test_lugre_breakaway_and_dither():
    plain = breakaway_mean_force(LUGRE)
    assert plain == pytest.approx(FS, rel=0.1)
    dithered = breakaway_mean_force(LUGRE, amplitude=5.0)
    assert dithered < plain - 3.0


def test_lugre_state_update_is_exact_and_stable():
    st = REST
    # a huge step relaxes the bristles to the steady deflection, no overshoot
    f, st2 = friction_force(LUGRE, 0.5, 0.0, st, 10.0)
    g = 10.0 + 5.0 * math.exp(-(0.5 / 0.01) ** 2)
    assert st2.z_m == pytest.approx(g / 1e5)
    assert not st2.stuck
    # evaluation without advancing (dt = 0) keeps the state
    _, st3 = friction_force(LUGRE, 0.5, 0.0, st2, 0.0)
    assert st3.z_m == st2.z_m


def test_unknown_model():
    with pytest.raises(TypeError):
        friction_force(object(), 0.0, 0.0)


@pytest.mark.parametrize("cls, kwargs, key", [
    (KarnoppFriction, {"stiction_N": -1.0, "viscous_N_s_m": 1.0}, "stiction_N"),
    (KarnoppFriction, {"stiction_N": 5.0, "viscous_N_s_m": 1.0, "coulomb_N": 6.0},
     "coulomb_N"),
    (KarnoppFriction, {"stiction_N": 5.0, "viscous_N_s_m": 1.0,
                       "velocity_threshold_m_s": 0.0}, "velocity_threshold_m_s"),
    (LuGreFriction, {"stiction_N": 5.0, "coulomb_N": 1.0, "viscous_N_s_m": 1.0,
                     "bristle_stiffness_N_m": 0.0}, "bristle_stiffness_N_m")])
def test_validation(cls, kwargs, key):
    with pytest.raises(ConfigError) as ei:
        cls(**kwargs)
    assert ei.value.key == key
