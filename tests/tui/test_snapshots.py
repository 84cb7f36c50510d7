"""Snapshots of every screen at 80x24 and 160x48 (pytest-textual-snapshot).

Live values come from the deterministic fakes (tests/tui/fakes.py). Update after an
intended change with ``pytest tests/tui/test_snapshots.py --snapshot-update`` and review
the SVGs under tests/tui/__snapshots__/."""

from __future__ import annotations

import pytest

from exoapp.session.codes import State
from exoapp.tui.screens.summary import SummaryScreen
from tests.tui.conftest import tracking_fake
from tests.tui.fakes import FakeCalibration, FakeSession, fake_summary, rows

SIZES = [pytest.param((80, 24), id="80x24"), pytest.param((160, 48), id="160x48")]


async def _live(pilot):
    await pilot.press("s")
    for _ in range(40):
        await pilot.pause(0.05)
        if not pilot.app.view.empty:
            break
    await pilot.pause(0.2)


@pytest.mark.parametrize("size", SIZES)
def test_setup(snap_compare, make_app, size):
    app, _ = make_app("setup")
    assert snap_compare(app, terminal_size=size)


@pytest.mark.parametrize("size", SIZES)
def test_calibration(snap_compare, make_app, size):
    app, _ = make_app("calibration")
    app.calibration = {k: dict(v) for k, v in FakeCalibration.RESULTS.items()}
    assert snap_compare(app, terminal_size=size)


@pytest.mark.parametrize("size", SIZES)
def test_session_tracking(snap_compare, make_app, size):
    app, _ = make_app("session", fake=tracking_fake())
    assert snap_compare(app, terminal_size=size, run_before=_live)


@pytest.mark.parametrize("size", SIZES)
def test_session_waiting_for_emg(snap_compare, make_app, size):
    f = FakeSession()
    f.feed(rows(State.WAIT_EMG, 0.0, 3.0))
    f.transition("dither_done", "dither", "wait_emg", "", 0.0)
    app, _ = make_app("session", fake=f)

    async def before(pilot):
        await _live(pilot)
        await pilot.press("s")                  # the operator lets the subject start
        await pilot.pause(0.2)
        assert f.sent == ["start"]
    assert snap_compare(app, terminal_size=size, run_before=before)


@pytest.mark.parametrize("size", SIZES)
def test_session_fault(snap_compare, make_app, size):
    f = tracking_fake()
    f.feed(rows(State.FAULT, 30.0, 1.0, rep=1, fault_code=14))
    f.transition("fault", "track", "fault", "external: operator emergency stop", 30.0,
                 cause="external")
    app, _ = make_app("session", fake=f)
    assert snap_compare(app, terminal_size=size, run_before=_live)


@pytest.mark.parametrize("size", SIZES)
def test_summary(snap_compare, make_app, size):
    result = {"outcome": "completed", "directory": "/data/sessions/20260101-120000_S01",
              "faults": [], "sim_time_s": 25.4}
    scr = SummaryScreen(result, fake_summary(), "/data/sessions/20260101-120000_S01/report")
    app, _ = make_app(scr)
    assert snap_compare(app, terminal_size=size)


@pytest.mark.parametrize("size", SIZES)
def test_help(snap_compare, make_app, size):
    app, _ = make_app("session", fake=tracking_fake())

    async def before(pilot):
        await _live(pilot)
        await pilot.press("question_mark")
        await pilot.pause(0.2)
    assert snap_compare(app, terminal_size=size, run_before=before)


@pytest.mark.parametrize("size", SIZES)
def test_confirm_abort(snap_compare, make_app, size):
    app, _ = make_app("session", fake=tracking_fake())

    async def before(pilot):
        await _live(pilot)
        await pilot.press("a")
        await pilot.pause(0.2)
    assert snap_compare(app, terminal_size=size, run_before=before)
