"""Control loop: pacing, lockstep, measured dt, records, signals and the loop process."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import COL, FIELDS
from exoapp.control.reference import ConstantReference, SineReference, make_reference
from exoapp.control.runner import LoopProcess, RunSpec
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.control.telemetry import SharedRing
from exoapp.errors import ConfigError
from tests.control.helpers import ScriptedController
from tests.doubles import FirstOrderBackend

ROOT = Path(__file__).resolve().parents[2]
LAX = SafetyLimits(max_lateness_s=None, plugin_budget_s=None)


def _loop(**cfg):
    b = FirstOrderBackend().configure({})
    ctrl = ScriptedController()
    return b, ctrl, ControlLoop(b, ctrl, SineReference(50, 250, 1.0),
                                supervisor=SafetySupervisor(LAX), config=LoopConfig(**cfg))


def test_lockstep_runs_virtual_time_fast_and_tracks():
    b, ctrl, loop = _loop(lockstep=True)
    t = time.perf_counter()
    res = loop.run(duration_s=3.0)
    assert time.perf_counter() - t < 3.0            # faster than real time
    d = res.log.data
    assert res.ticks == 3000 and res.stopped_by == "duration" and res.fault is None
    assert np.allclose(d[:, COL["dt_s"]], 1e-3)
    assert np.allclose(d[:, COL["t_sample_s"]], d[:, COL["deadline_s"]])
    assert np.allclose(np.diff(d[:, COL["deadline_s"]]), 1e-3)
    err = d[1000:, COL["force_ref_N"]] - d[1000:, COL["force_N"]]
    assert np.sqrt(np.mean(err ** 2)) < 40.0            # a P-only controller
    assert b.cmd.is_safe()                          # vented on the way out


def test_lockstep_time_does_not_depend_on_the_wall_clock():
    """A lockstep run's tick times are k periods exactly, whatever the clock reads when it
    starts: with the clock's value in them, their rounding (and so the plant's dt) changed
    from run to run and a seeded batch did not repeat bit for bit."""
    runs = []
    for offset in (0.0, 123456.789, 9.87e6):
        b = FirstOrderBackend().configure({})
        loop = ControlLoop(b, ScriptedController(), SineReference(50, 250, 1.0),
                           supervisor=SafetySupervisor(LAX), config=LoopConfig(lockstep=True),
                           clock=lambda o=offset: o + time.perf_counter())
        runs.append(loop.run(duration_s=0.5).log.data)
    t = runs[0][:, COL["deadline_s"]]
    assert np.array_equal(t, np.arange(len(t)) * 1e-3)
    for d in runs[1:]:
        cols = [COL[k] for k in ("deadline_s", "t_sample_s", "force_N", "out_a_V", "out_b_V")]
        assert np.array_equal(d[:, cols], runs[0][:, cols])


def test_without_a_tick_log_the_telemetry_still_gets_every_row():
    class Rows:
        def __init__(self):
            self.rows = []

        def push(self, row):
            self.rows.append(row)

    b = FirstOrderBackend().configure({})
    tele = Rows()
    loop = ControlLoop(b, ScriptedController(), SineReference(50, 250, 1.0),
                       supervisor=SafetySupervisor(LAX), config=LoopConfig(lockstep=True),
                       telemetry=tele, keep_log=False)
    res = loop.run(duration_s=0.2)
    assert res.log is None and loop.log is None
    assert len(tele.rows) == res.ticks == 200
    assert all(len(r) == len(FIELDS) for r in tele.rows)
    assert [r[COL["tick"]] for r in tele.rows] == list(range(200))
    assert b.cmd.is_safe()


def test_realtime_pacing_measured_dt_and_timing_record():
    b, ctrl, loop = _loop(rate_hz=500.0)
    res = loop.run(duration_s=0.5)
    d = res.log.data
    assert res.ticks + res.skipped == 250
    assert set(FIELDS) >= {"deadline_s", "start_s", "end_s"}
    assert np.all(d[:, COL["start_s"]] >= d[:, COL["deadline_s"]])   # never early
    assert np.all(d[:, COL["end_s"]] >= d[:, COL["start_s"]])
    # the controller got the measured dt, close to the 2 ms period
    assert abs(np.median(d[1:, COL["dt_s"]]) - 2e-3) < 2e-4
    np.testing.assert_allclose(d[1:, COL["dt_s"]], np.diff(d[:, COL["start_s"]]), atol=1e-9)
    # deadlines are absolute: k * period (plus skipped ones), no drift
    k = np.round(d[:, COL["deadline_s"]] / 2e-3)
    np.testing.assert_allclose(d[:, COL["deadline_s"]], k * 2e-3, atol=1e-9)


def test_command_poll_ticks_is_validated():
    """0 gave a ZeroDivisionError in the loop."""
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="command_poll_ticks"):
            LoopConfig(command_poll_ticks=bad)


def test_rate_is_configurable_and_validated():
    assert LoopConfig(rate_hz=250).period_s == pytest.approx(4e-3)
    with pytest.raises(ConfigError, match="rate_hz"):
        LoopConfig(rate_hz=0)


def test_time_continues_across_runs_and_messages_are_handled():
    b, ctrl, loop = _loop(lockstep=True, command_poll_ticks=1)
    loop.run(duration_s=0.1)
    loop.post({"op": "reference", "spec": {"kind": "constant", "force_N": 123.0}})
    res = loop.run(duration_s=0.1)
    d = res.log.data
    assert d[-1, COL["deadline_s"]] == pytest.approx(0.199)
    assert d[-1, COL["tick"]] == 199 and d[-1, COL["force_ref_N"]] == 123.0
    loop.post({"op": "stop"})
    res = loop.run(duration_s=10.0)
    assert res.stopped_by == "stop" and res.ticks == 1
    loop.post({"op": "trip", "reason": "stop button"})
    res = loop.run(duration_s=0.01)
    assert res.fault.cause == "external" and b.cmd.is_safe()


def test_references():
    s = SineReference(10, 30, 2.0)
    assert s.value(0) == 20 and s.value(0.125) == pytest.approx(30)
    assert s.rate(0) == pytest.approx(10 * 2 * np.pi * 2)
    assert make_reference(s.spec()) == s
    with pytest.raises(ConfigError, match="reference.kind"):
        make_reference({"kind": "square"})
    assert ConstantReference(5).rate(1) == 0


def test_shared_ring_never_blocks_and_reports_losses():
    ring = SharedRing(8, 3)
    try:
        reader = SharedRing(8, 3, name=ring.name)
        for i in range(5):
            ring.push((i, 0, 0))
        rows, lost = reader.read_new()
        assert rows[:, 0].tolist() == [0, 1, 2, 3, 4] and lost == 0
        for i in range(5, 25):                      # writer laps the reader
            ring.push((i, 0, 0))
        rows, lost = reader.read_new()
        assert rows[:, 0].tolist() == list(range(17, 25)) and lost == 12
        assert reader.latest()[0] == 24
        reader.close()
    finally:
        ring.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_real_signal_to_a_running_loop_leaves_valves_vented(tmp_path, sig):
    """SIGHUP too: a closed terminal or ssh session killed the loop unvented."""
    dump = tmp_path / "last.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "tests.control._signal_child", str(dump)],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.2)                              # valves are commanding now
        p.send_signal(sig)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "stopped_by=signal fault=signal" in out
    data = json.loads(dump.read_text())
    assert data["closed"] and data["last"] == [0.0, 0.0] and data["n_writes"] > 100


def _spec(**kw):
    base = dict(backend="tests.doubles:FirstOrderBackend", controller="pi",
                controller_params={"kp_V_N": 0.02, "ki_V_Ns": 0.1, "plant_tau_s": 0.05},
                reference={"kind": "sine", "low_N": 60.0, "high_N": 240.0, "freq_Hz": 1.0},
                limits=SafetyLimits(max_lateness_s=None, plugin_budget_s=None))
    base.update(kw)
    return RunSpec(**base)


def test_loop_process_telemetry_and_commands():
    lp = LoopProcess(_spec(duration_s=30.0)).start()
    try:
        got = 0
        t_end = time.time() + 20
        while got < 300 and time.time() < t_end:
            rows, lost = lp.read_telemetry()
            got += len(rows)
            time.sleep(0.02)
        assert got >= 300, "no telemetry"
        lp.send({"op": "trip", "reason": "ui stop button"})
        t_end = time.time() + 10
        fault_seen = False
        while time.time() < t_end and not fault_seen:
            rows, _ = lp.read_telemetry()
            fault_seen = bool(len(rows)) and rows[-1, COL["fault"]] > 0
            time.sleep(0.02)
        assert fault_seen and rows[-1, COL["out_a_V"]] == 0.0
        res = lp.stop(timeout=10)
        assert res.stopped_by == "stop" and res.fault.startswith("external")
    finally:
        lp.close()


def test_loop_process_terminated_vents(tmp_path):
    dump = tmp_path / "last.json"
    lp = LoopProcess(_spec(backend_config={"dump_path": str(dump)})).start()
    try:
        t_end = time.time() + 20
        while lp.ring.written < 200 and time.time() < t_end:
            time.sleep(0.02)
        lp.process.terminate()                          # SIGTERM
        res = lp.join(timeout=10)
        assert res.stopped_by == "signal"
    finally:
        lp.close()
    assert json.loads(dump.read_text())["last"] == [0.0, 0.0]


def test_loop_process_reports_build_errors():
    lp = LoopProcess(_spec(controller="nope")).start()
    try:
        res = lp.join(timeout=20)
        assert res.stopped_by == "error" and "unknown controller 'nope'" in res.error
    finally:
        lp.close()


def test_lockstep_refused_on_a_real_time_backend():
    class Hardware(FirstOrderBackend):
        supports_lockstep = False
    b = Hardware().configure({})
    loop = ControlLoop(b, ScriptedController(), ConstantReference(0.0),
                       config=LoopConfig(lockstep=True))
    with pytest.raises(ConfigError, match="real time only"):
        loop.run(duration_s=0.01)


def _signal_in_the_hold(monkeypatch, sig):
    """The first time the way out is about to hold the signals, ``sig`` arrives."""
    from exoapp.control import signals

    real, calls = signals.hold_signals, []

    def hold(old):
        calls.append(sig)
        if len(calls) == 1:
            signal.raise_signal(sig)
        real(old)
    monkeypatch.setattr(signals, "hold_signals", hold)
    return calls


def test_a_second_signal_on_the_way_out_cannot_skip_the_venting(monkeypatch):
    """Ctrl-C stops the loop; a SIGTERM landing as its way out begins (before the signals
    are held) had raised out of it: the valves stayed as the controller left them, the
    backend active. The handlers raise once; the second signal is only noted."""
    from tests.control.helpers import InjectingBackend

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    b = InjectingBackend().configure(
        {"at_s": 0.05, "action": lambda _b: signal.raise_signal(signal.SIGINT)})
    loop = ControlLoop(b, ScriptedController(), SineReference(50, 250, 1.0),
                       supervisor=SafetySupervisor(LAX), config=LoopConfig(lockstep=True))
    calls = _signal_in_the_hold(monkeypatch, signal.SIGTERM)
    res = loop.run(duration_s=1.0)
    assert calls and res.stopped_by == "signal" and res.fault.cause == "signal"
    assert not b.active and (b.last_command.valve_a_V, b.last_command.valve_b_V) == (0, 0)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_first_signal_in_the_way_out_still_vents_then_goes_on(monkeypatch):
    """A SIGTERM that lands in the way out of a loop that ended by itself: the way out
    runs again (the handler spent), vents, and the signal reaches the caller."""
    from exoapp.control.signals import LoopTerminated

    b, _, loop = _loop(lockstep=True)
    _signal_in_the_hold(monkeypatch, signal.SIGTERM)
    with pytest.raises(LoopTerminated):
        loop.run(duration_s=0.2)
    assert not b.active and (b.last_command.valve_a_V, b.last_command.valve_b_V) == (0, 0)


def test_a_first_signal_as_the_way_out_starts_still_vents(monkeypatch):
    """A signal's handler runs as a called function starts: one landing as _shutdown (or
    the helper it calls) starts raised out of the loop unvented, the backend active and
    the spent handlers never restored. The loop's own frame runs the way out again."""
    from exoapp.control.signals import LoopTerminated

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    b, _, loop = _loop(lockstep=True)
    real, calls = ControlLoop._shutdown, []

    def shutdown(self, *a):
        calls.append(1)
        if len(calls) == 1:                   # the handler, at the function's start
            signal.raise_signal(signal.SIGTERM)
        return real(self, *a)
    monkeypatch.setattr(ControlLoop, "_shutdown", shutdown)
    with pytest.raises(LoopTerminated):
        loop.run(duration_s=0.2)
    assert len(calls) == 2 and not b.active
    assert (b.last_command.valve_a_V, b.last_command.valve_b_V) == (0, 0)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_actuating_vents_when_a_first_signal_lands_as_its_way_out_starts(monkeypatch):
    """The same for hw check --move's actuating()."""
    from exoapp.control import signals

    before = signal.getsignal(signal.SIGTERM)
    b = FirstOrderBackend().configure({})
    real, calls = signals.vent_and_restore, []

    def vent_and_restore(old, vent):
        calls.append(1)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGTERM)
        return real(old, vent)
    monkeypatch.setattr(signals, "vent_and_restore", vent_and_restore)
    with pytest.raises(signals.LoopTerminated):
        with signals.actuating(b) as act:
            from exoapp.io.channels import Command
            act.write(Command(7.0, 3.0))
    assert len(calls) == 2 and not b.active
    assert (b.last_command.valve_a_V, b.last_command.valve_b_V) == (0, 0)
    assert signal.getsignal(signal.SIGTERM) is before
