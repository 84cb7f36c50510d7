"""Safety supervisor: every trigger -> vented in the same (or next) tick, latched, logged."""

from __future__ import annotations

import dataclasses
import math
import signal
import sys
import time

import numpy as np
import pytest

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import COL
from exoapp.control.reference import ConstantReference
from exoapp.control.safety import (CAUSES, SafetyLimits, SafetySupervisor, cause_code)
from exoapp.errors import BackendIOError, ConfigError, SafetyFault
from exoapp.io.bus import BusState
from exoapp.io.channels import Command, Sample
from tests.control.helpers import FakeClock, InjectingBackend, ScriptedController

INJECT_AT = 0.1            # s: injection time (tick 100 at 1 kHz)
RUN = dict(duration_s=0.25)


def _run(action=None, on_step=None, limits=None, lockstep=True, clock=None, **cfg):
    b = InjectingBackend().configure({"at_s": INJECT_AT, "action": action})
    c = ScriptedController(on_step)
    loop_cfg = LoopConfig(lockstep=lockstep, watchdog_s=cfg.pop("watchdog_s", None), **cfg)
    sup = SafetySupervisor(limits or SafetyLimits())
    kw = {"clock": clock} if clock else {}
    loop = ControlLoop(b, c, ConstantReference(150.0), supervisor=sup, config=loop_cfg, **kw)
    res = loop.run(**RUN)
    return b, loop, res


def _assert_vented_within_one_tick(b, res, cause, max_ticks_after=1):
    d = res.log.data
    assert res.fault is not None and res.fault.cause == cause, res.fault
    # nothing recorded lost: one row per tick, contiguous
    assert len(d) == res.ticks and np.array_equal(d[:, COL["tick"]], np.arange(res.ticks))
    fault_rows = np.flatnonzero(d[:, COL["fault"]] == cause_code(cause))
    first = fault_rows[0]
    first_injected = int(round(INJECT_AT * 1000))
    assert first_injected <= first <= first_injected + max_ticks_after, (first, cause)
    # before: the controller's commands went out; from the fault on: vented, every tick
    assert not np.all(d[first - 1, [COL["out_a_V"], COL["out_b_V"]]] == 0.0)
    assert np.all(d[first:, COL["out_a_V"]] == 0.0) and np.all(d[first:, COL["out_b_V"]] == 0)
    assert np.all(d[first:, COL["fault"]] == cause_code(cause))
    assert b.cmd.is_safe() and b.state is BusState.CONFIGURED


def _override(**kw):
    return lambda b: b.overrides.update(kw)


@pytest.mark.parametrize("cause, action, limits", [
    ("sensor_nonfinite", _override(force_N=math.nan), None),
    ("sensor_nonfinite", _override(pressure_b_Pa=math.inf), None),
    # every channel the supervisor requires finite (it tests them by name per tick)
    ("sensor_nonfinite", _override(pressure_a_Pa=math.nan), None),
    ("sensor_nonfinite", _override(rod_position_m=-math.inf), None),
    ("sensor_nonfinite", _override(t_s=math.nan), None),
    ("sensor_range", _override(pressure_a_Pa=2.0e6), None),
    ("sensor_range", _override(force_N=-5000.0), None),
    ("force_limit", _override(force_N=500.0), None),
    ("pressure_limit", _override(pressure_a_Pa=9.0e5), None),
    ("range_of_motion", _override(rod_position_m=0.3), None),
    ("range_of_motion", _override(knee_angle_rad=0.5), None),
    ("velocity_limit", lambda b: setattr(b, "rod_m", b.rod_m + 0.01), None),
    ("sensor_stale", lambda b: setattr(b, "freeze", True), None),
])
def test_sensor_triggers_vent_in_the_same_tick(cause, action, limits):
    b, loop, res = _run(action, limits=limits)
    _assert_vented_within_one_tick(b, res, cause, max_ticks_after=1)


def test_stuck_sensor_trips_after_its_window():
    frozen = {}

    def freeze_values(b):
        frozen.setdefault("v", (b.pa, b.pb, b.force()))
        b.overrides.update(pressure_a_Pa=frozen["v"][0], pressure_b_Pa=frozen["v"][1],
                           force_N=frozen["v"][2])
    lim = SafetyLimits(stuck_ticks=5)
    b, loop, res = _run(freeze_values, limits=lim)
    _assert_vented_within_one_tick(b, res, "sensor_stuck", max_ticks_after=5)


def test_plugin_exception_vents_in_the_same_tick():
    def boom(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            raise ZeroDivisionError("bug in plugin")
    b, loop, res = _run(on_step=boom)
    _assert_vented_within_one_tick(b, res, "plugin_error", max_ticks_after=0)
    assert "ZeroDivisionError" in res.fault.message
    assert np.isnan(res.log.data[100, COL["ctrl_a_V"]])


def test_plugin_sys_exit_is_a_fault_not_an_exit():
    # a plugin calling sys.exit() (a copied CLI helper) must not end the loop as if all
    # were well: it is the plugin's failure, vented in that tick
    def leave(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            sys.exit(0)
    b, loop, res = _run(on_step=leave)
    _assert_vented_within_one_tick(b, res, "plugin_error", max_ticks_after=0)
    assert "SystemExit" in res.fault.message and res.stopped_by == "duration"


class _StepStrings(ScriptedController):
    def step(self, inp):             # past the base class' own checks
        return Command("7", "3") if inp.t_s >= INJECT_AT - 1e-9 else super().step(inp)


def test_non_numeric_command_is_a_fault():
    def strings(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            return Command("7", "3")
    b, loop, res = _run(on_step=strings)       # the base class' step() refuses it
    _assert_vented_within_one_tick(b, res, "plugin_error", max_ticks_after=0)
    assert "non-numeric command ('7' V, '3' V)" in res.fault.message
    # a plugin overriding step() itself: the supervisor refuses it
    b = InjectingBackend().configure({})
    loop = ControlLoop(b, _StepStrings(), ConstantReference(150.0),
                       supervisor=SafetySupervisor(SafetyLimits()),
                       config=LoopConfig(lockstep=True))
    res = loop.run(**RUN)
    _assert_vented_within_one_tick(b, res, "plugin_output", max_ticks_after=0)
    assert "not numbers" in res.fault.message and "'7'" in res.fault.message


class _StepReturns(ScriptedController):
    def __init__(self, value):
        super().__init__()
        self.value = value

    def step(self, inp):             # past the base class' checks, from the injection on
        return self.value if inp.t_s >= INJECT_AT - 1e-9 else super().step(inp)


@pytest.mark.parametrize("value", [Command("seven", "three"), 7.0, "7",
                                   Command(5.0, [1.0])])
def test_a_refused_return_value_is_a_fault_not_a_crash_of_the_record(value):
    # the tick's record holds the controller's command; one the supervisor refused (not
    # a Command, voltages that are not numbers) is NaN there: the run ends normally
    b = InjectingBackend().configure({})
    loop = ControlLoop(b, _StepReturns(value), ConstantReference(150.0),
                       supervisor=SafetySupervisor(SafetyLimits()),
                       config=LoopConfig(lockstep=True))
    res = loop.run(**RUN)
    _assert_vented_within_one_tick(b, res, "plugin_output", max_ticks_after=0)
    assert np.isnan(res.log.data[100:, COL["ctrl_a_V"]]).all()


class _NoClip(Command):
    __slots__ = ()

    def clamped(self):               # a subclass that would skip the bus' 0-10 V clip
        return self


def test_what_the_supervisor_passes_on_is_a_plain_command_of_floats():
    sup = SafetySupervisor(SafetyLimits())
    s = Sample(0.0, 101325.0, 101325.0, 0.0, 0.05, seq=1)
    out = sup.filter(s, _NoClip(1e6, -1e6))
    assert type(out) is Command and sup.fault is None
    assert out == Command(10.0, 0.0)     # what the valves take (and the record shows)
    out = sup.filter(dataclasses.replace(s, t_s=0.001, seq=2), Command(np.float32(6), 4))
    assert type(out) is Command and type(out.valve_a_V) is float and out == Command(6.0, 4.0)
    for bad in (Command(True, 5.0), Command(5.0, np.array([1.0, 2.0]))):
        sup = SafetySupervisor(SafetyLimits())
        assert sup.filter(s, bad).is_safe() and sup.fault.cause == "plugin_output"


class _ResetRaises(ScriptedController):
    def reset(self):                 # fine when built, broken once running
        if getattr(self, "n", 0) > 0:
            raise AttributeError("'_ResetRaises' object has no attribute 'filter_state'")


class _Hold:
    """A session-like hook that overrides the command (holds vented) after INJECT_AT."""
    finished = False

    def before(self, t, s, v):
        return 150.0, 0.0, (Command(0.0, 0.0, source="hold") if t >= INJECT_AT - 1e-9
                            else None)

    def after(self, *a):
        pass


def test_a_controller_reset_that_raises_is_a_fault_not_a_crash():
    # overridden ticks reset the controller (no wind-up): its failure there latches
    b = InjectingBackend().configure({})
    loop = ControlLoop(b, _ResetRaises(), ConstantReference(150.0), hook=_Hold(),
                       supervisor=SafetySupervisor(SafetyLimits()),
                       config=LoopConfig(lockstep=True))
    res = loop.run(**RUN)
    assert res.fault is not None and res.fault.cause == "plugin_error"
    assert "filter_state" in res.fault.message and b.cmd.is_safe()
    # and an operator reset message: the supervisor's latch is cleared, the controller's
    # failure latches again
    b = InjectingBackend().configure({})
    loop = ControlLoop(b, _ResetRaises(), ConstantReference(150.0),
                       supervisor=SafetySupervisor(SafetyLimits()),
                       config=LoopConfig(lockstep=True))
    loop.controller.n = 1
    loop.post({"op": "reset"})
    res = loop.run(**RUN)
    assert res.fault is not None and res.fault.cause == "plugin_error"
    assert "reset()" in res.fault.message and b.cmd.is_safe()


def test_plugin_nan_output_vents():
    def nan_out(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            return Command(math.nan, 5.0)
    b, loop, res = _run(on_step=nan_out)
    _assert_vented_within_one_tick(b, res, "plugin_error", max_ticks_after=0)
    assert "non-finite" in res.fault.message


def test_plugin_over_budget_vents_in_the_same_tick():
    clock = FakeClock()

    def slow(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            clock.jump(0.003)           # 3 ms > 2 ms budget
    b, loop, res = _run(on_step=slow, lockstep=False, clock=clock,
                        limits=SafetyLimits(max_lateness_s=0.5))
    _assert_vented_within_one_tick(b, res, "plugin_budget", max_ticks_after=0)


def test_overrun_vents_on_the_next_tick_without_catch_up_burst():
    clock = FakeClock()
    hit = []

    def stall(b):
        if not hit:
            hit.append(b.t)
            clock.jump(0.0083)          # the loop stalls 8.3 ms inside this tick
    b, loop, res = _run(stall, lockstep=False, clock=clock,
                        limits=SafetyLimits(plugin_budget_s=None))
    d = res.log.data
    _assert_vented_within_one_tick(b, res, "overrun", max_ticks_after=1)
    i = np.flatnonzero(d[:, COL["fault"]])[0]
    # the stalled deadlines were skipped, not replayed: one late tick, then on the grid
    assert d[i, COL["skipped"]] == 7
    assert np.all(np.diff(d[i:, COL["deadline_s"]])[1:] == pytest.approx(1e-3))
    assert np.all(d[i + 1:, COL["lateness_s"]] < 2e-4)


def test_watchdog_vents_while_a_plugin_hangs():
    seen = []
    b_ref = []

    def hang(inp, n):
        if n == 30:
            time.sleep(0.25)             # longer than the 50 ms watchdog
            seen.append(b_ref[0].last_command)
    b = InjectingBackend().configure({})
    b_ref.append(b)
    sup = SafetySupervisor(SafetyLimits(max_lateness_s=None, plugin_budget_s=None))
    loop = ControlLoop(b, ScriptedController(hang), ConstantReference(150.0),
                       supervisor=sup, config=LoopConfig(watchdog_s=0.05))
    res = loop.run(duration_s=0.1)
    assert seen and seen[0].is_safe()    # vented while the plugin was still stuck
    assert res.fault.cause == "watchdog"
    assert b.cmd.is_safe()


def test_latched_until_operator_reset_then_commands_flow_again():
    b = InjectingBackend().configure({"at_s": INJECT_AT, "action": _override(force_N=500.)})
    sup = SafetySupervisor()
    loop = ControlLoop(b, ScriptedController(), ConstantReference(150.0), supervisor=sup,
                       config=LoopConfig(lockstep=True))
    loop.run(duration_s=0.15)
    assert sup.latched and sup.fault.cause == "force_limit"
    b.overrides.clear()
    b.at_s = math.inf
    loop.run(duration_s=0.05)            # still latched: vented although sensors are fine
    assert sup.latched and np.all(loop.log.data[-50:, COL["out_a_V"]] == 0.0)
    loop.post({"op": "reset"})
    loop.config = dataclasses.replace(loop.config, command_poll_ticks=1)
    loop.run(duration_s=0.05)
    assert not sup.latched and loop.log.data[-1, COL["out_a_V"]] > 5.0
    assert [f.cause for f in sup.history] == ["force_limit"]


def test_backend_failure_on_the_way_out_leaves_valves_safe():
    def fail(b):
        b.fail_read = True
    b = InjectingBackend().configure({"at_s": INJECT_AT, "action": fail})
    loop = ControlLoop(b, ScriptedController(), ConstantReference(150.0),
                       config=LoopConfig(lockstep=True))
    with pytest.raises(BackendIOError, match="injected read failure"):
        loop.run(duration_s=0.3)
    assert b.cmd.is_safe() and b.state is BusState.CONFIGURED
    assert loop.supervisor.fault.cause == "backend_io"
    assert len(loop.log) == 100          # every completed tick kept


def test_filter_unit_checks_and_fault_error():
    sup = SafetySupervisor()
    s = Sample(0.0, 2e5, 2e5, 10.0, 0.1, seq=1)
    ok = Command(6.0, 4.0)
    assert sup.filter(s, ok) is ok
    out = sup.filter(dataclasses.replace(s, seq=2, t_s=0.001), None)
    assert out.is_safe() and sup.fault.cause == "plugin_output"
    err = sup.fault.as_error()
    assert isinstance(err, SafetyFault) and err.cause == "plugin_output"
    sup.reset()
    assert sup.filter(dataclasses.replace(s, seq=3, t_s=0.002), ok, lateness_s=0.01).is_safe()
    assert sup.fault.cause == "overrun"
    assert cause_code(None) == 0 and len(set(cause_code(c) for c in CAUSES)) == len(CAUSES)


def test_limits_validation():
    with pytest.raises(ConfigError, match="max_force_N"):
        SafetyLimits(max_force_N=-1.0)
    with pytest.raises(ConfigError, match="bogus"):
        SafetyLimits.from_mapping({"bogus": 1})
    assert SafetyLimits.from_mapping({"pressure_range_Pa": [0, 1e6]}).pressure_range_Pa == (0, 1e6)


def test_knee_checks_use_the_rod_when_the_knee_is_not_measured():
    """A rod position sensor (knee channel NaN): given the device's linkage, the supervisor
    checks the knee the rod gives - range of motion and velocity - as if it were measured;
    without the linkage it can only check the rod."""
    from exoapp.model.device import load_device

    dev = load_device("sim_rig_pfc")
    link = dev.linkage
    lim = SafetyLimits.for_device(dev, max_knee_velocity_rad_s=3.0, max_rod_velocity_m_s=None)
    ok = Command(6.0, 4.0)

    def sample(k, knee, t):
        return Sample(t, 2e5, 2e5, 10.0, link.rod_length(knee), seq=k)

    # beyond the knee range (the device's -0.20 rad plus the 0.05 margin), the rod still
    # within its stroke
    assert lim.rod_min_m < link.rod_length(-0.1) < lim.rod_max_m
    sup = SafetySupervisor(lim, linkage=link)
    assert sup.filter(sample(1, -1.0, 0.0), ok) is ok
    assert sup.filter(sample(2, -0.1, 0.001), ok).is_safe()
    assert sup.fault.cause == "range_of_motion" and "rod_position_m" in sup.fault.message
    no_link = SafetySupervisor(lim)
    assert no_link.filter(sample(1, -1.0, 0.0), ok) is ok
    assert no_link.filter(sample(2, -0.1, 0.001), ok) is ok
    # a knee flexing at 4 rad/s: the velocity limit trips within its filter's time
    sup = SafetySupervisor(lim, linkage=link)
    tripped = None
    for k in range(200):
        t = k * 1e-3
        out = sup.filter(sample(k + 1, -0.8 - 4.0 * max(0.0, t - 0.05), t), ok)
        if out.is_safe():
            tripped = t
            break
    assert tripped is not None and sup.fault.cause == "velocity_limit"
    assert tripped - 0.05 < 3 * lim.velocity_filter_s


class _Boom(BaseException):
    """Neither an Exception nor a signal's: a plugin's own BaseException."""


@pytest.mark.parametrize("exc", [KeyboardInterrupt, _Boom, GeneratorExit])
def test_a_plugins_base_exception_is_its_fault_not_a_signal_or_a_crash(exc):
    # a KeyboardInterrupt no signal raised (a plugin's own) is the plugin's failure: on
    # record as plugin_error, not as an operator's Ctrl-C
    def boom(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            raise exc("from the plugin")
    b, loop, res = _run(on_step=boom)
    _assert_vented_within_one_tick(b, res, "plugin_error", max_ticks_after=0)
    assert res.stopped_by == "duration" and exc.__name__ in res.fault.message
    assert res.fault.message.startswith("controller raised")


def test_a_real_signal_a_plugin_turned_into_another_exception_still_stops_the_loop():
    # the plugin catches the Ctrl-C's KeyboardInterrupt and raises its own error: the
    # loop stops as for the signal (not a plugin fault the session would run on after)
    def convert(inp, n):
        if inp.t_s >= INJECT_AT - 1e-9:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                raise RuntimeError("plugin wrapped it") from None
    b, loop, res = _run(on_step=convert)
    assert res.stopped_by == "signal" and res.signum == signal.SIGINT
    assert b.cmd.is_safe()


def test_a_real_signal_a_plugin_swallowed_still_stops_the_loop():
    def swallow(inp, n):
        if n == 100:
            try:
                signal.raise_signal(signal.SIGTERM)
            except BaseException:
                pass
    b, loop, res = _run(on_step=swallow)
    assert res.stopped_by == "signal" and res.signum == signal.SIGTERM
    assert res.ticks <= 100 + LoopConfig().command_poll_ticks and b.cmd.is_safe()


def test_a_session_hooks_failure_names_the_planner_or_profile_not_the_controller():
    class Raising(_Hold):
        def before(self, t, s, v):
            if t >= INJECT_AT - 1e-9:
                raise ValueError("profile broke")
            return 150.0, 0.0, None
    b = InjectingBackend().configure({})
    loop = ControlLoop(b, ScriptedController(), ConstantReference(150.0), hook=Raising(),
                       supervisor=SafetySupervisor(SafetyLimits()),
                       config=LoopConfig(lockstep=True))
    res = loop.run(**RUN)
    assert res.fault.cause == "plugin_error" and b.cmd.is_safe()
    assert res.fault.message == ("the tick hook (a session's planner or profile) raised "
                                 "ValueError: profile broke")


def _charging_run(pressure_a, cmd_a=10.0, seconds=0.7, **lim):
    sup = SafetySupervisor(SafetyLimits(no_pressure_s=0.5, **lim))
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        s = Sample(t, pressure_a(t), 101325.0, 0.0, 0.05, seq=k + 1)
        out = sup.filter(s, Command(cmd_a(t) if callable(cmd_a) else cmd_a, 0.0))
        if sup.fault is not None:
            return sup, t, out
    return sup, None, None


def test_a_valve_charging_a_chamber_that_stays_at_atmosphere_is_a_fault():
    # a dead pressure sensor (and a dead load cell: the controller holds the valve open)
    # or no supply: before, nothing tripped while the valve sat at 10 V for seconds
    sup, t, out = _charging_run(lambda t: 101325.0 + 50.0)
    assert sup.fault.cause == "no_pressure" and out.is_safe()
    assert t == pytest.approx(0.5, abs=2e-3)
    assert "valve a" in sup.fault.message and "pressure_a_Pa" in sup.fault.message
    # a chamber that fills: no fault, however long the valve stays open
    sup, t, _ = _charging_run(lambda t: 101325.0 + 4e5 * min(1.0, t / 0.1))
    assert sup.fault is None
    # a valve that stops charging restarts the clock
    sup, t, _ = _charging_run(lambda t: 101325.0, cmd_a=lambda t: 10.0 if t % 0.4 < 0.3
                              else 5.0, seconds=2.0)
    assert sup.fault is None
    # off unless asked (the generic supervisor); a session's asks (0.5 s)
    sup = SafetySupervisor(SafetyLimits())
    for k in range(1000):
        sup.filter(Sample(k * 1e-3, 101325.0, 101325.0, 0.0, 0.05, seq=k + 1),
                   Command(10.0, 0.0))
    assert sup.fault is None


def test_a_sessions_supervisor_checks_the_pressure_response():
    from exoapp.model.device import load_device
    from exoapp.control.safety import NO_PRESSURE_S
    from exoapp.session.assemble import session_supervisor
    from exoapp.session.protocol import load_protocol
    p = load_protocol("quick_demo")
    dev = load_device(p.device)
    sup = session_supervisor(p, dev)
    assert sup.limits.no_pressure_s == NO_PRESSURE_S > 0
    assert sup.limits.atmosphere_Pa == dev.supply.atmosphere_Pa


def test_a_plugin_stuck_for_good_is_broken_out_of_after_the_vent(monkeypatch):
    # the watchdog vented, but the process stayed in the plugin's endless loop: the
    # session never ended and nothing was said until someone killed it
    import exoapp.control.watchdog as watchdog_mod
    monkeypatch.setattr(watchdog_mod, "STALL_INTERRUPT_S", 0.3)

    def forever(inp, n):
        if n == 30:
            while True:
                pass
    b = InjectingBackend().configure({})
    sup = SafetySupervisor(SafetyLimits(max_lateness_s=None, plugin_budget_s=None))
    loop = ControlLoop(b, ScriptedController(forever), ConstantReference(150.0),
                       supervisor=sup, config=LoopConfig(watchdog_s=0.05,
                                                         stop_on_fault=True))
    t0 = time.monotonic()
    res = loop.run(duration_s=5.0)
    assert time.monotonic() - t0 < 3.0
    assert res.fault.cause == "watchdog" and res.stopped_by == "fault"
    assert b.cmd.is_safe()
