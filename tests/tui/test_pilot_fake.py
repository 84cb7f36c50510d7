"""Console behaviour with a fake session (fast, deterministic): keys, e-stop everywhere,
confirmations, set-up validation in place, summary."""

from __future__ import annotations

import numpy as np
import pytest

from exoapp.session.codes import State
from exoapp.session.process import TCOL
from exoapp.tui.screens.confirm import ConfirmScreen
from exoapp.tui.screens.help import HelpScreen
from exoapp.tui.screens.setup import SetupScreen
from exoapp.tui.screens.session import SessionScreen
from exoapp.tui.screens.summary import SummaryScreen
from tests.tui.conftest import run_async, tracking_fake
from tests.tui.fakes import FakeSession, SlowCalibration, rows


async def _settle(pilot, n=3):
    for _ in range(n):
        await pilot.pause(0.06)


@run_async
async def test_start_pause_resume_skip_reset_abort_keys(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")                      # starts the session process
        await _settle(pilot)
        assert fake.started and app.view.state is State.TRACK
        scr = app.screen
        assert isinstance(scr, SessionScreen)
        await pilot.press("p")
        assert fake.sent[-1] == "pause"
        fake.feed(rows(State.PAUSED, 30.0, 0.5))
        await _settle(pilot)
        await pilot.press("p")
        assert fake.sent[-1] == "resume"
        await pilot.press("n")                      # not resting: refused, nothing sent
        assert fake.sent[-1] == "resume"
        fake.feed(rows(State.REST, 30.5, 0.5, rep=1, rest_s=0.6))
        await _settle(pilot)
        assert "rest 0." in str(scr.query_one("#progress-panel").render())
        await pilot.press("n")
        assert fake.sent[-1] == "skip_rest"
        await pilot.press("r")                      # no fault: refused
        assert fake.sent[-1] == "skip_rest"
        swing = rows(State.FAULT, 31.0, 1.0, fault_code=14)   # vented: the leg swings
        t = swing[:, TCOL["t_s"]]
        swing[:, TCOL["knee_angle_rad"]] = -1.3 + 0.3 * np.sin(2 * np.pi * t / 1.5)
        fake.feed(swing)
        fake.transition("fault", "rest", "fault", "EMG lost", 31.0, cause="emg", faults=1)
        fake.fault("external: operator emergency stop", 31.0, cause="external", faults=2)
        await _settle(pilot)                        # the newest fault is the one shown
        assert "FAULT (external)" in str(scr.query_one("#safety-panel").render())
        await pilot.press("r")                      # a reset now would fault again
        assert fake.sent[-1] == "skip_rest"
        assert any("still swinging" in n.message and "r again" in n.message
                   for n in app._notifications)
        fake.feed(rows(State.FAULT, 32.0, 1.2, fault_code=14))   # settled
        await _settle(pilot)
        await pilot.press("r")
        assert fake.sent[-1] == "reset"
        assert fake.reset_faults_seen == 2          # the reset is for the faults shown
        fake._events.append({"kind": "refused", "trigger": "reset", "state": "fault",
                             "faults": 3, "cause": "position",
                             "fault_reason": "position: rod out of range"})
        await _settle(pilot)                        # a newer fault: refused, and told so
        assert any("reset refused" in n.message and "rod out of range" in n.message
                   for n in app._notifications)
        assert app.view.faults_seen == 3
        idle = rows(State.IDLE, 33.2, 1.2)          # the relaxed leg swings again
        t = idle[:, TCOL["t_s"]]
        idle[:, TCOL["knee_angle_rad"]] = -1.3 + 0.3 * np.sin(2 * np.pi * t / 1.5)
        fake.feed(idle)
        await _settle(pilot)
        await pilot.press("s")                      # a restart now would fault again
        assert fake.sent[-1] == "reset"
        assert any("still swinging" in n.message for n in app._notifications)
        fake.feed(rows(State.IDLE, 34.4, 1.2))      # settled
        await _settle(pilot)
        await pilot.press("s")                      # restart the set after the reset
        assert fake.sent[-1] == "start"
        await pilot.press("a")                      # abort asks first
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("n")
        await pilot.pause()
        assert isinstance(app.screen, SessionScreen) and "abort" not in fake.sent
        await pilot.press("a")
        await pilot.pause()
        await pilot.press("y")
        assert fake.sent[-1] == "abort"


@pytest.mark.parametrize("key", ["ctrl+e", "exclamation_mark"])
@run_async
async def test_estop_works_on_every_screen_and_modal(make_app, key):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        await pilot.press(key)
        assert fake.estops == 1
        await pilot.press("a")                      # inside the confirmation dialog
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press(key)
        assert fake.estops == 2
        await pilot.press("escape")
        await pilot.press("question_mark")          # inside the help screen
        await pilot.pause()
        assert isinstance(app.screen, HelpScreen)
        await pilot.press(key)
        assert fake.estops == 3
        assert "E-STOP" in str(app.screen_stack[1].query_one("#safety-panel").render())


@run_async
async def test_estop_on_setup_with_a_text_field_focused(make_app):
    app, fake = make_app("setup")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        assert app.focused.id == "subject"
        await pilot.press("ctrl+e")                 # not the Input's "end of line"
        assert app.estop_count == 1
        await pilot.press("!")                      # a text field consumes printables
        assert app.estop_count == 1
        assert app.screen.query_one("#subject").value.endswith("!")
        await pilot.press("tab", "tab")             # off the text fields: ! is e-stop
        await pilot.press("!")
        assert app.estop_count == 2


@run_async
async def test_estop_stops_a_running_calibration(make_app):
    app, _ = make_app("calibration")
    app.calibration_factory = SlowCalibration
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("3")
        await pilot.pause()
        assert app.cal_job is not None
        await pilot.press("ctrl+e")
        await _settle(pilot, 4)
        assert app.cal_job is None
        assert "stopped" in str(app.screen.query_one("#status-valve").render())


@run_async
async def test_calibration_shows_fit_and_continues(make_app, tmp_path):
    app, fake = make_app("calibration", out_dir=str(tmp_path))
    async with app.run_test(size=(160, 48)) as pilot:
        for k in ("1", "2", "3"):
            await pilot.press(k)
            await _settle(pilot, 2)
        assert set(app.calibration) == {"stiction", "viscous", "valve"}
        assert "62.0 N" in str(app.screen.query_one("#numbers-stiction").render())
        assert "199.2 N s/m" in str(app.screen.query_one("#numbers-viscous").render())
        await pilot.click("#use-cal")
        await pilot.press("w")
        await _settle(pilot, 3)
        assert app.calibration_file and app.calibration_file.startswith(str(tmp_path))
        await pilot.press("c")
        await _settle(pilot)
        assert isinstance(app.screen, SessionScreen)
        assert app.session_spec().calibration == app.calibration_file


@run_async
async def test_calibration_results_belong_to_the_device_they_were_measured_on(make_app,
                                                                            tmp_path):
    # back to the set-up, another device: the earlier results (and the file handed to
    # the session, the 'use' tick) are dropped, not shown or written under its name
    import dataclasses

    from exoapp.tui.screens.calibration import CalibrationScreen

    app, fake = make_app("calibration", out_dir=str(tmp_path))
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("1")
        await _settle(pilot, 2)
        await pilot.click("#use-cal")
        await pilot.press("w")
        await _settle(pilot, 3)
        assert app.calibration and app.calibration_file and app.use_calibration
        app.protocol = dataclasses.replace(app.protocol, device_name="sim_rig_pfc")
        app.switch_to(CalibrationScreen())
        await _settle(pilot, 2)
        assert app.calibration == {} and app.calibration_file is None
        assert not app.use_calibration
        assert "not run" in str(app.screen.query_one("#status-stiction").render())
        assert app.screen.query_one("#use-cal").disabled


@run_async
async def test_write_waits_for_a_running_calibration(make_app, tmp_path):
    app, _ = make_app("calibration", out_dir=str(tmp_path))
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("1")
        await _settle(pilot, 2)
        app.calibration_factory = SlowCalibration
        await pilot.press("2")
        await pilot.pause()
        await pilot.press("w")
        await _settle(pilot, 2)
        assert app.calibration_file is None       # not written meanwhile
        assert any("wait for the viscous" in n.message for n in app._notifications)
        await pilot.press("ctrl+e")               # ends the slow one
        await _settle(pilot, 4)
        assert app.cal_job is None


@run_async
async def test_setup_errors_in_place(make_app, tmp_path):
    app, _ = make_app("setup")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nbackend = "sim"\n')
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        inp = app.screen.query_one("#subject")
        inp.value = "bad name!"
        await pilot.press("enter")
        await pilot.pause()
        err = app.screen.query_one("#error-subject")
        assert err.has_class("shown") and "letters, digits" in str(err.render())
        inp.value = "S02"
        app.screen.query_one("#protocol").value = str(bad)
        await pilot.press("enter")
        for _ in range(40):
            await pilot.pause(0.05)
            if app.screen.query_one("#error-protocol").has_class("shown"):
                break
        text = str(app.screen.query_one("#error-protocol").render())
        assert "bad.toml" in text and "key '" in text
        assert not app.screen.query_one("#error-subject").has_class("shown")


@run_async
async def test_setup_refuses_a_hardware_backend_without_its_driver(make_app, monkeypatch):
    # as `exoapp run` does: no calibration screen for a backend that cannot be built, and
    # the whole message (its install hint) readable at 80 columns: the error line wraps
    from exoapp.errors import BackendUnavailable
    from exoapp.io import registry

    def unavailable():
        raise BackendUnavailable("backend 'nidaq' needs the nidaqmx driver: install the "
                                 "NI-DAQmx runtime and the Python driver with: pip install "
                                 "'exoapp[nidaq]'")
    monkeypatch.setitem(registry._RUNTIME, "nidaq", unavailable)
    app, _ = make_app("setup", backend="nidaq")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        await pilot.press("enter")
        err = app.screen.query_one("#error-backend")
        for _ in range(40):
            await pilot.pause(0.05)
            if err.has_class("shown"):
                break
        assert err.has_class("shown") and isinstance(app.screen, SetupScreen)
        assert "exoapp[nidaq]" in str(err.render())
        assert err.region.right <= 80 and err.size.height >= 2      # wrapped, not cut


@run_async
async def test_quit_while_running_asks_and_stops_cleanly(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        await pilot.press("q")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("y")
        await _settle(pilot, 4)
    assert fake.stopped


@run_async
async def test_ctrl_c_says_which_keys_stop_things(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        await pilot.press("ctrl+c")
        await pilot.pause()
        assert any("ctrl+e" in n.message and "ctrl+q" in n.message
                   for n in app._notifications)
        assert fake.alive and not fake.stopped and fake.estops == 0


@run_async
async def test_sigterm_to_the_console_stops_the_session_with_that_reason(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        app._on_terminate()                       # what the SIGTERM handler runs
        await _settle(pilot, 4)
    assert fake.stopped and fake.stop_reasons[0] == "SIGTERM to the console"


@run_async
async def test_session_end_shows_summary(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        fake.finish({"outcome": "completed", "directory": "/data/sessions/S01",
                     "faults": [], "sim_time_s": 25.4})
        for _ in range(40):
            await pilot.pause(0.05)
            if isinstance(app.screen, SummaryScreen):
                break
        await _settle(pilot, 2)
        scr = app.screen
        assert isinstance(scr, SummaryScreen)
        table = scr.query_one("#sets-table")
        assert table.row_count == 2
        assert "exoapp export /data/sessions/S01 --format csv" in \
            str(scr.query_one("#export").render())
        assert "force_by_set.png" in str(scr.query_one("#figures").render())


@run_async
async def test_estop_before_the_session_loop_runs_raises_the_flag_only(make_app):
    """Before any telemetry (the child starting, or in its in-session stiction test) the
    e-stop is the flag, as later: each of the child's loops reads it every tick. (A
    SIGTERM there killed a child still starting: no recording, and the summary then
    showed an older session's.)"""
    app, fake = make_app("session", fake=FakeSession())
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        assert fake.started and app.view.empty
        await pilot.press("ctrl+e")
        assert fake.estops == 1 and fake.alive
        fake.started = False                    # still being spawned: the flag too (it
        await pilot.press("ctrl+e")             # said "nothing is actuating")
        assert fake.estops == 2
        fake.started = True
        fake.feed(rows(State.FAULT, 0.0, 0.1, fault_code=14))
        await _settle(pilot)
        await pilot.press("ctrl+e")
        assert fake.estops == 3


@run_async
async def test_resizing_keeps_the_session_screen_whole(make_app):
    from exoapp.tui.widgets.chart import Chart

    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        for w, h in ((80, 24), (200, 60), (100, 30), (60, 20), (160, 48)):
            await pilot.resize_terminal(w, h)
            fake.feed(rows(State.TRACK, 40.0 + w, 0.1, rep=1))
            await _settle(pilot, 2)
            charts = list(app.screen.query(Chart))
            assert sum(c.size.width for c in charts) // 2 <= w
            for c in charts:
                lines = [c.render_line(y) for y in range(c.size.height)]
                assert all(line.cell_length == c.size.width for line in lines)
        assert isinstance(app.screen, SessionScreen)


@run_async
async def test_an_estop_of_the_last_session_is_not_shown_in_the_next(make_app):
    """E-stop, the session ends in FAULT, a new one starts: its safety panel said 'E-STOP
    raised: venting' through the whole next session (the flag was cleared by a reset
    only)."""
    from exoapp.tui.screens.session import SessionScreen

    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        await pilot.press("ctrl+e")
        await _settle(pilot)
        assert "E-STOP raised" in str(app.screen.query_one("#safety-panel").render())
        fake.finish({"outcome": "fault", "directory": "/data/sessions/S01",
                     "faults": [{"cause": "external", "reason": "operator e-stop"}],
                     "sim_time_s": 3.0})
        for _ in range(40):
            await pilot.pause(0.05)
            if isinstance(app.screen, SummaryScreen):
                break
        assert isinstance(app.screen, SummaryScreen)
        second = tracking_fake()
        app.session_factory = lambda spec: second
        await pilot.press("n")                      # a new session: set-up, then ...
        await _settle(pilot)
        app.switch_to(SessionScreen())              # ... its session screen
        await _settle(pilot)
        await pilot.press("s")
        await _settle(pilot)
        assert second.started
        text = str(app.screen.query_one("#safety-panel").render())
        assert "E-STOP" not in text and "OK" in text, text


@run_async
async def test_the_unloading_after_the_last_set_is_not_called_a_rest(make_app):
    """After the last set the session unloads, then DONE (no rest): the screen said 'rest
    after set 2: 0.8 s left', and n there was refused with no word."""
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await _settle(pilot)
        fake.feed(rows(State.REST, 40.0, 0.3, set_index=1, n_sets=2, rep=1, rest_s=0.8))
        await _settle(pilot)
        scr = app.screen
        state = str(scr.query_one("#state-panel").render())
        assert "unloading after the last set" in state and "rest after" not in state
        assert "unload 0." in str(scr.query_one("#progress-panel").render())
        sent = list(fake.sent)
        await pilot.press("n")
        assert fake.sent == sent                     # nothing to skip: not sent, said
        assert any("no rest after the last set" in n.message for n in app._notifications)
