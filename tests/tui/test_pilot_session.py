"""A whole short session driven through the console on the simulator (quick_demo):
set-up, calibration, start, EMG wait, pause, resume, tracking, e-stop, reset, abort,
summary. The session process runs in lockstep (faster than real time); every wait is on
a state, so the test does not depend on the machine's speed."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from exoapp.control.safety import cause_code
from exoapp.session.codes import State
from exoapp.session.samples import read_session
from exoapp.tui.app import ConsoleApp, ConsoleConfig
from exoapp.tui.screens.calibration import CalibrationScreen
from exoapp.tui.screens.confirm import ConfirmScreen
from exoapp.tui.screens.session import SessionScreen
from exoapp.tui.screens.summary import SummaryScreen
from exoapp.tui.widgets.chart import Chart
from tests.tui.conftest import long_quick_demo, run_async


async def wait_for(pilot, cond, timeout: float, what: str):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            app = pilot.app
            trail = [(e.get("trigger"), e.get("reason")) for e in app.view.events][-6:]
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}; "
                                 f"state {app.view.state!r}, transitions {trail}, "
                                 f"result {app.session_result}")
        await pilot.pause(0.05)
    return time.monotonic() - t0


@run_async
async def test_whole_session_on_the_simulator(tmp_path):
    proto = long_quick_demo(tmp_path)
    data = tmp_path / "data"
    app = ConsoleApp(ConsoleConfig(protocol=str(proto), subject="T01", out_dir=str(data),
                                   realtime=False))
    st = lambda: app.view.state  # noqa: E731

    def seen(trigger):
        return any(e.get("trigger") == trigger for e in app.view.events)

    async with app.run_test(size=(160, 48)) as pilot:
        # set-up -> calibration (the protocol is validated in a worker)
        await pilot.pause()
        assert app.screen.query_one("#protocol").value == str(proto)
        await pilot.press("enter")
        await wait_for(pilot, lambda: isinstance(app.screen, CalibrationScreen), 30,
                       "the calibration screen")
        await pilot.press("3")                          # valve step, in its own process
        await wait_for(pilot, lambda: "valve" in app.calibration, 60, "the valve fit")
        assert "ms" in str(app.screen.query_one("#numbers-valve").render())
        await pilot.press("c")
        await wait_for(pilot, lambda: isinstance(app.screen, SessionScreen), 10,
                       "the session screen")
        scr = app.screen
        # start: stiction test, dither, then the start position is held for the operator
        await pilot.press("s")
        await wait_for(pilot, lambda: st() is State.WAIT_EMG, 60, "WAIT_EMG")
        assert "s: let the subject start" in app.view.reason()
        await pilot.press("p")
        await wait_for(pilot, lambda: st() is State.PAUSED, 10, "PAUSED")
        assert "paused" in str(scr.query_one("#state-panel").render())
        await pilot.press("p")
        await wait_for(pilot, lambda: st() is State.WAIT_EMG, 10, "resumed WAIT_EMG")
        # let the subject start: the EMG gate opens, tracking, a first repetition
        await pilot.press("s")
        await wait_for(pilot, lambda: seen("emg_ok"), 30, "EMG above the threshold")
        await wait_for(pilot, lambda: seen("rep_done"), 30, "a repetition")
        # emergency stop -> FAULT (external), vented
        await pilot.press("ctrl+e")
        await wait_for(pilot, lambda: st() is State.FAULT, 10, "FAULT after the e-stop")
        # the state comes with the telemetry, the cause with the transition event (another
        # channel): wait for both
        await wait_for(pilot, lambda: app.view.fault_cause == "external", 10,
                       "the e-stop's fault event")
        assert "external" in str(scr.query_one("#safety-panel").render())
        # plots stay live while telemetry streams (the >= 10 Hz requirement is checked with
        # a steady fake stream in test_refresh.py; here the lockstep child competes)
        chart = scr.query_one("#plot-force", Chart)
        n0, t0 = chart.updates, time.monotonic()
        await pilot.pause(1.0)
        rate = (chart.updates - n0) / (time.monotonic() - t0)
        assert rate >= 2, f"plots refreshed {rate:.1f} times a second"
        # operator reset -> IDLE (refused while the vented leg still swings: press again)
        t_r = time.monotonic()
        while st() is not State.IDLE:
            assert time.monotonic() - t_r < 20, f"no IDLE after the reset: {st()!r}"
            await pilot.press("r")
            await pilot.pause(0.5)
        assert app.view.safety()[0]
        # abort (asks first) -> the session ends -> report -> summary
        await pilot.press("a")
        await wait_for(pilot, lambda: isinstance(app.screen, ConfirmScreen), 5, "confirm")
        await pilot.press("y")
        await wait_for(pilot, lambda: isinstance(app.screen, SummaryScreen), 90,
                       "the summary screen")
        await pilot.pause(0.2)
        summ = app.screen
        res = app.session_result
        assert res["outcome"] == "aborted"
        d = Path(res["directory"])
        assert d.parent == data
        assert summ.query_one("#sets-table").row_count >= 1
        assert f"exoapp export {d} --format csv" in str(summ.query_one("#export").render())
        figs = (summ.summary or {}).get("figures") or []
        assert figs, "no figures in the report"
        assert all((Path(summ.report_dir) / f).is_file() for f in figs)
        assert "force_by_set.png" in str(summ.query_one("#figures").render())
    # the e-stop vented in the very tick that saw it
    s = read_session(d)
    flags = s.column("safety_flags")
    hit = np.flatnonzero(flags == cause_code("external"))
    assert len(hit), "no tick recorded the external (e-stop) fault"
    k = int(hit[0])
    assert s.column("valve_a_V")[k] == 0.0 and s.column("valve_b_V")[k] == 0.0
    assert s.column("state")[k - 1] != State.FAULT
    assert s.column("valve_a_V")[k - 1] != 0.0 or s.column("valve_b_V")[k - 1] != 0.0
    # the fault on record says when: the session time of that tick
    fault = next(f for f in s.manifest["faults"] if f["cause"] == "external")
    assert f"session t={s.column('t_s')[k]:.3f} s" in fault["reason"], fault
