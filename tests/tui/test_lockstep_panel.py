"""The loop panel in lockstep (``exoapp tui --lockstep``): no wall-clock pacing, so no
rate or lateness that would look like real time; how fast session time runs instead, and
that it runs at wall speed while the session waits on the operator."""

from __future__ import annotations

import math

from exoapp.session.codes import State
from exoapp.tui.screens.session import health_text, lockstep_text
from exoapp.tui.view import TelemetryView
from tests.tui.conftest import run_async
from tests.tui.fakes import FakeSession, rows


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _feed(v: TelemetryView, clock: Clock, state: State, t0: float, sim_s: float,
          wall_s: float, polls: int = 20) -> None:
    for k in range(polls):
        v.push(rows(state, t0 + k * sim_s / polls, sim_s / polls))
        clock.t += wall_s / polls


def test_speed_is_session_time_per_wall_second():
    clock = Clock()
    v = TelemetryView(nominal_Hz=500, clock=clock)
    assert math.isnan(v.speed())
    _feed(v, clock, State.TRACK, 0.0, 10.0, 1.0)         # 10 s of session time in 1 s
    assert abs(v.speed() - 10.0) < 0.6
    _feed(v, clock, State.TRACK, 10.0, 3.0, 3.0)         # then real time: older pushes go
    assert abs(v.speed() - 1.0) < 0.1


def test_lockstep_panel_text():
    clock = Clock()
    v = TelemetryView(nominal_Hz=500, clock=clock)
    assert lockstep_text(v) == "lockstep 500 Hz\n--x real time\nnot wall-paced"
    _feed(v, clock, State.TRACK, 0.0, 10.0, 1.0)
    text = health_text(v, lockstep=True)
    assert text.splitlines()[0] == "lockstep 500 Hz"
    assert text.splitlines()[1] in ("9.5x real time", "10x real time", "11x real time")
    assert "500 / 500 Hz" not in text and "late p99" not in text
    assert "500 / 500 Hz" in health_text(v)              # real time: as before
    v.hold = True
    _feed(v, clock, State.WAIT_EMG, 10.0, 5.0, 0.5)
    assert lockstep_text(v).endswith("waits at 1x")   # the start held: wall speed
    v.hold = False
    assert lockstep_text(v).endswith("not wall-paced")
    _feed(v, clock, State.PAUSED, 15.0, 5.0, 0.5)
    assert lockstep_text(v).endswith("waits at 1x")
    assert lockstep_text(v, ui_missed=3).endswith("ui-skip 3")
    assert all(len(line) <= 16 for line in lockstep_text(v).splitlines())   # 80 columns


@run_async
async def test_the_session_screen_says_lockstep_in_the_loop_panel(make_app):
    f = FakeSession()
    f.feed(rows(State.WAIT_EMG, 0.0, 3.0))
    app, _ = make_app("session", fake=f, realtime=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("s")
        for _ in range(20):
            await pilot.pause(0.05)
        text = str(app.screen.query_one("#health-panel").render())
        assert "lockstep 500 Hz" in text and "x real time" in text
        assert "waits at 1x" in text                    # holding the start
        assert "/ 500 Hz" not in text and "late p99" not in text
        panel = app.screen.query_one("#health-panel")
        assert all(len(x) <= panel.content_size.width for x in text.splitlines())
