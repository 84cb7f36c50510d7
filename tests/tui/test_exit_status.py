"""What ``exoapp tui`` exits with: 4 when a session it ran ended in a fault (as ``exoapp
run`` does), 0 after clean sessions (completed, or aborted by the operator)."""

from __future__ import annotations

from exoapp.session.codes import State
from exoapp.tui.screens.summary import SummaryScreen
from tests.tui.conftest import run_async, tracking_fake
from tests.tui.fakes import rows

FAULT = {"outcome": "fault", "directory": "/data/sessions/S01", "sim_time_s": 12.0,
         "faults": [{"cause": "external", "reason": "external: operator emergency stop"}]}
CLEAN = {"outcome": "completed", "directory": "/data/sessions/S01", "faults": [],
         "sim_time_s": 25.4}


async def _until(pilot, cond, n=60):
    for _ in range(n):
        await pilot.pause(0.05)
        if cond():
            return True
    return False


async def _session(app, pilot, fake, result):
    await pilot.press("s")
    await _until(pilot, lambda: not app.view.empty)
    fake.finish(result)
    assert await _until(pilot, lambda: isinstance(app.screen, SummaryScreen))


@run_async
async def test_quit_after_a_fault_session_exits_4(make_app):
    app, fake = make_app("session", fake=tracking_fake())
    async with app.run_test(size=(80, 24)) as pilot:
        await _session(app, pilot, fake, FAULT)
        await pilot.press("q")
        await pilot.pause(0.2)
    assert app.exit_status == 4


@run_async
async def test_quit_after_a_clean_session_exits_0(make_app):
    for result in (CLEAN, {"outcome": "aborted", "directory": None, "faults": [
            {"cause": "external", "reason": "reset, then aborted"}]}):
        app, fake = make_app("session", fake=tracking_fake())
        async with app.run_test(size=(80, 24)) as pilot:
            await _session(app, pilot, fake, result)
            await pilot.press("q")
            await pilot.pause(0.2)
        assert app.exit_status == 0, result


@run_async
async def test_a_fault_session_then_a_clean_one_still_exits_4(make_app):
    fakes = [tracking_fake(), tracking_fake()]
    app, _ = make_app("session", fake=fakes[0])
    app.session_factory = lambda spec: fakes.pop(0)
    async with app.run_test(size=(80, 24)) as pilot:
        first = fakes[0]
        await _session(app, pilot, first, FAULT)
        await pilot.press("n")                        # new session: set-up, then on
        await pilot.pause(0.2)
        from exoapp.tui.screens.session import SessionScreen

        app.switch_to(SessionScreen())
        await pilot.pause(0.2)
        await _session(app, pilot, fakes[0], CLEAN)
        await pilot.press("q")
        await pilot.pause(0.2)
    assert app.session_faults == 1 and app.exit_status == 4


@run_async
async def test_quit_while_faulted_exits_4(make_app):
    # the quit stops the session in FAULT: its result (outcome fault) is the stop's
    f = tracking_fake()
    f.feed(rows(State.FAULT, 30.0, 1.0, rep=1, fault_code=14))
    app, fake = make_app("session", fake=f)

    def stop(timeout=10.0, reason=None):
        fake.stopped = True
        if fake._alive:
            fake.finish(dict(FAULT))
        return fake._result
    fake.stop = stop
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        await _until(pilot, lambda: app.view.state is State.FAULT)
        await pilot.press("ctrl+q")
        await pilot.pause(0.1)
        await pilot.press("y")
        await pilot.pause(0.5)
    assert fake.stopped and app.exit_status == 4
