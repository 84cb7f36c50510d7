"""Controller plugins: base contract, PI split/anti-windup/options, feedforward inversion,
registry, and Fig. 9 tracking on the simulator (short runs; the full table is
benchmarks/bench_tracking.py)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from exoapp.control.controller import (Controller, ControllerError, ControllerInput,
                                       available_controllers, controller_class,
                                       load_controller)
from exoapp.control.tracking import run_tracking
from exoapp.errors import ConfigError
from exoapp.io.channels import Command
from exoapp.model.device import load_device
from exoapp.model.pneumatics import chamber_volumes, piston_force_rate, pressure_derivatives
from exoapp.model.valve import valve_mass_flow
from plugins.feedforward_pi import FeedforwardPIController
from plugins.pi import PIController, PIParams

P_ATM = 101325.0


def _inp(ref=100.0, force=0.0, dt=1e-3, t=0.0, v=0.0, pa=3e5, pb=3e5, x=0.16,
         rate=math.nan):
    return ControllerInput(t, dt, ref, force, pa, pb, x, v, rate)


def _pi(**kw):
    kw.setdefault("kp_V_N", 0.01)
    kw.setdefault("ki_V_Ns", 0.05)
    kw.setdefault("plant_tau_s", 0.1)
    return PIController(**kw)


def test_pi_two_valve_split_around_centre():
    c = _pi()
    up = c.step(_inp(ref=100, force=0))           # positive effort: charge A, vent B
    assert up.valve_a_V > 5 > up.valve_b_V
    assert up.valve_a_V - 5 == pytest.approx(5 - up.valve_b_V)
    c.reset()
    down = c.step(_inp(ref=0, force=100))
    assert down.valve_a_V < 5 < down.valve_b_V
    c.reset()
    assert c.step(_inp(ref=50, force=50)) == Command(5.0, 5.0)


def test_pi_output_limit_and_anti_windup():
    c = _pi(effort_limit_V=2.0)
    for _ in range(5000):                         # 5 s saturated
        cmd = c.step(_inp(ref=1000, force=0))
    assert cmd.valve_a_V == pytest.approx(7.0) and cmd.valve_b_V == pytest.approx(3.0)
    assert abs(c.state.integral_V) <= 2.0 + 1e-12
    # the error reverses: the output leaves saturation at once (no wound-up integral)
    cmd = c.step(_inp(ref=0, force=250))
    assert cmd.valve_a_V < 5.0


def test_pi_dither_and_viscous_compensation():
    c = _pi(dither_amplitude_N=10.0, dither_frequency_Hz=5.0)
    assert c.effective_reference(_inp(ref=100, t=0.05)) == pytest.approx(110.0)
    c = _pi(viscous_coefficient_N_s_m=200.0)
    assert c.effective_reference(_inp(ref=100, v=0.1)) == pytest.approx(120.0)


def test_pi_dither_fades_with_rod_speed():
    c = _pi(dither_amplitude_N=10.0, dither_frequency_Hz=5.0, dither_fade_speed_m_s=0.02)
    assert c.effective_reference(_inp(ref=100, t=0.05, v=0.0)) == pytest.approx(110.0)
    assert c.effective_reference(_inp(ref=100, t=0.05, v=-0.01)) == pytest.approx(105.0)
    assert c.effective_reference(_inp(ref=100, t=0.05, v=0.05)) == pytest.approx(100.0)
    with pytest.raises(ConfigError, match="dither_fade_speed_m_s"):
        _pi(dither_fade_speed_m_s=-1.0)


def test_pi_refuses_unstable_gains_and_bad_params():
    with pytest.raises(ConfigError, match="unstable PI gains"):
        PIController(kp_V_N=0.01, ki_V_Ns=0.2, plant_tau_s=0.1)   # Ki/Kp = 20 > 10
    with pytest.raises(ConfigError, match="effort_limit_V"):
        _pi(effort_limit_V=7.0)
    with pytest.raises(ConfigError, match=r"unknown parameter 'bogus' \(known: kp_V_N, "):
        load_controller("pi", bogus=1)
    with pytest.raises(ConfigError, match="kp_V_N.*must be a number"):
        load_controller("pi", kp_V_N="abc")
    with pytest.raises(ConfigError, match="crossover_rad_s.*> 0") as e:
        load_controller("pi", crossover_rad_s="fast")
    assert e.value.key == "crossover_rad_s"
    with pytest.raises(ConfigError) as e:
        load_controller("pi", kp_V_N=-1.0)
    assert e.value.key == "kp"                   # the gain at fault, not Ki


def test_pi_automatic_gains_follow_the_device():
    a, b = PIParams(), PIParams(device="thesis_rig")
    assert a.ki_V_Ns / a.kp_V_N == pytest.approx(7.5)
    assert b.kp_V_N > 5 * a.kp_V_N                # smaller cylinder -> higher V/N
    # the lag of the stability check is the spool's (5 ms for the thesis rig's M5 valve),
    # not the thesis' ~0.1 s apparent lag (the chamber filling: control/plant.py)
    assert b.plant_tau_s == pytest.approx(0.005)


def test_base_owns_step_and_checks_output():
    class Bad(Controller):
        name = "bad"
        Params = PIParams

        def _step(self, inp):
            return (5.0, 5.0)

    class Wild(Bad):
        def _step(self, inp):
            return Command(14.0, -2.0)
    with pytest.raises(ControllerError, match="not a Command"):
        Bad().step(_inp())
    assert Wild().step(_inp()) == Command(10.0, 0.0)
    with pytest.raises(ControllerError, match="dt_s"):
        _pi().step(_inp(dt=0.0))


def test_registry_builtins_entry_points_and_paths():
    assert {"pi", "feedforward_pi"} <= set(available_controllers())
    assert controller_class("pi") is PIController
    assert controller_class("plugins.feedforward_pi:FeedforwardPIController") \
        is FeedforwardPIController
    from importlib import metadata
    eps = {ep.name: ep.value for ep in metadata.entry_points(group="exoapp.controllers")}
    assert eps.get("pi") == "plugins.pi:PIController"
    with pytest.raises(ControllerError, match="unknown controller"):
        controller_class("nope")


_BROKEN = '''
import sys
from plugins.pi import PIController
if "{mode}" == "import":
    sys.exit(0)
if "{mode}" == "import_error":
    raise ValueError("no calibration table")


class Broken(PIController):
    def __init__(self, **kw):
        if "{mode}" == "init":
            sys.exit(3)
        raise RuntimeError("needs a licence key")
'''


@pytest.mark.parametrize("mode, needle", [
    ("import", "importing .* failed: SystemExit: 0"),
    ("import_error", "importing .* failed: ValueError: no calibration table"),
    ("init", r"Broken\(\) failed: SystemExit: 3"),
    ("other", r"Broken\(\) failed: RuntimeError: needs a licence key"),
])
def test_a_plugin_failing_to_load_is_a_controller_error(tmp_path, monkeypatch, mode, needle):
    # not an exit of the whole program (sys.exit) nor an internal error
    mod = f"broken_ctrl_{mode}"
    (tmp_path / f"{mod}.py").write_text(_BROKEN.format(mode=mode))
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ControllerError, match=needle) as ei:
        load_controller(f"{mod}:Broken")
    assert "\n" not in str(ei.value)


def test_feedforward_inverts_the_chamber_model():
    dev = load_device()
    c = FeedforwardPIController()
    cyl = dev.cylinder
    for want, pa, pb, x, v in [(2000.0, 3e5, 4e5, 0.1, 0.0), (-1500.0, 5e5, 2e5, 0.2, 0.05),
                               (500.0, 2e5, 2e5, 0.16, -0.1)]:
        f = c.opening_for_rate(want, pa, pb, x, v)
        assert -1 < f < 1
        # apply that opening (two-valve split) to the model: the force rate is the wanted one
        from exoapp.model.valve import voltage_for_opening
        ua = voltage_for_opening(dev.valve_a, f)
        ub = voltage_for_opening(dev.valve_b, -f)
        ps = dev.supply.pressure_Pa
        ma = valve_mass_flow(dev.valve_a, ua, pa, ps)
        mb = valve_mass_flow(dev.valve_b, ub, pb, ps)
        dpa, dpb = pressure_derivatives(cyl, x, v, pa, pb, ma, mb)
        assert piston_force_rate(cyl, dpa, dpb) == pytest.approx(want, rel=1e-6)
    assert chamber_volumes(cyl, 0.1)[0] > 0


def test_feedforward_params_inherit_pi_and_validate():
    c = FeedforwardPIController(feedforward_gain=0.5)
    assert c.params.feedforward_gain == 0.5 and c.params.kp_V_N > 0
    with pytest.raises(ConfigError, match="feedforward_gain"):
        FeedforwardPIController(feedforward_gain=-1)
    p = dataclasses.replace(c.params, spool_lead_s=0.0)
    assert FeedforwardPIController(p)._lead == 0.0


@pytest.mark.parametrize("freq", [0.25, 1.0])
def test_fig9_pi_tracks_up_to_1hz_in_simulation(freq):
    r = run_tracking(freq, 0.2, 0.8, controller="pi")
    assert r.fault is None
    assert abs(r.gain_dB) < 1.5 and r.phase_lag_deg < 20.0


def test_fig9_feedforward_pi_tracks_2hz():
    r = run_tracking(2.0, 0.2, 0.8, controller="feedforward_pi")
    assert r.fault is None
    assert r.gain_dB > -3.0 and r.phase_lag_deg < 45.0


def test_feedforward_velocity_lead_follows_an_accelerating_rod():
    """With the lead, the volume-change term sees the rod velocity ``lead`` seconds ahead
    (its filtered derivative added back): an accelerating rod moves the valves earlier."""
    plain, ahead = load_controller("feedforward_pi"), load_controller("feedforward_pi")
    lead = load_controller("feedforward_pi", velocity_lead_s=0.02)
    acc = 0.5                                   # m/s^2, from rest
    for k in range(300):
        t = k * 1e-3
        up = plain.step(_inp(ref=0.0, force=0.0, t=t, v=acc * t, rate=0.0))
        ul = lead.step(_inp(ref=0.0, force=0.0, t=t, v=acc * t, rate=0.0))
        ua = ahead.step(_inp(ref=0.0, force=0.0, t=t, v=acc * (t + 0.02), rate=0.0))
    assert abs(ul.valve_a_V - up.valve_a_V) > 1e-3
    assert ul.valve_a_V == pytest.approx(ua.valve_a_V, abs=1e-4)
    with pytest.raises(ConfigError, match="velocity_lead_s"):
        load_controller("feedforward_pi", velocity_lead_s=-0.01)


def test_fast_input_and_command_factories_equal_constructors():
    from exoapp.control.controller import ControllerInput, make_input
    from exoapp.io.channels import Command, _make_command
    args = (0.5, 0.002, 120.0, 118.5, 3e5, 2e5, 0.03, -0.01, 40.0)
    assert make_input is not ControllerInput      # the fast path is in use
    assert make_input(*args) == ControllerInput(*args)
    c = _make_command(6.5, 3.5, "pi")
    assert c == Command(6.5, 3.5, source="pi") and c.source == "pi"
    assert Command.from_effort(1.5, source="pi") == Command(6.5, 3.5, source="pi")


def test_a_plugin_whose_params_is_no_dataclass_has_no_parameters_not_a_crash():
    # Params = type(None): `exoapp run` gave "internal error: TypeError: must be called
    # with a dataclass type or instance"
    from exoapp.control.controller import Controller

    class NoParams(Controller):
        name = "no_params"
        Params = type(None)

    assert NoParams.parameter_names() == ()
    assert NoParams().params is None
