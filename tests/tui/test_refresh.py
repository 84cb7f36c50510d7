"""The live plots refresh at least 10 times a second while telemetry streams."""

from __future__ import annotations

import time

import pytest

from exoapp.session.codes import State
from exoapp.tui.widgets.chart import Chart
from tests.tui.conftest import run_async
from tests.tui.fakes import FakeSession, rows


class StreamingFake(FakeSession):
    """Every poll finds 50 ms of new tracking rows (as a 500 Hz loop would give)."""

    def __init__(self, spec=None):
        super().__init__(spec)
        self.t = 0.0

    def telemetry(self):
        block = rows(State.TRACK, self.t, 0.05)
        self.t += 0.05
        return block, 0


@run_async
async def test_plots_refresh_at_least_10_hz(make_app):
    app, fake = make_app("session", fake=StreamingFake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await pilot.pause(0.5)
        charts = list(app.screen.query(Chart))
        assert len(charts) == 4
        n0 = [c.updates for c in charts]
        t0 = time.monotonic()
        await pilot.pause(2.0)
        dt = time.monotonic() - t0
        rates = [(c.updates - n) / dt for c, n in zip(charts, n0)]
        assert min(rates) >= 10, f"plot refresh rates {rates} per second"
        assert app.view.health().rate_Hz == pytest.approx(500, rel=0.01)


@run_async
async def test_live_widgets_take_a_new_theme_at_once(make_app):
    """The charts and the EMG gauge keep their component styles between redraws (textual's
    own cache is emptied by each refresh); a theme change must still reach them."""
    from exoapp.tui.widgets.gauge import ThresholdGauge

    app, fake = make_app("session", fake=StreamingFake())
    async with app.run_test(size=(160, 48)) as pilot:
        await pilot.press("s")
        await pilot.pause(0.3)
        widgets = [*app.screen.query(Chart), app.screen.query_one(ThresholdGauge)]
        names = {w: sorted(w.COMPONENT_CLASSES) for w in widgets}
        before = {w: [w.component_style(n) for n in names[w]] for w in widgets}
        fake.telemetry = lambda: ((), 0)            # no new data: the drawn lines recolour
        await pilot.pause(0.2)
        app.theme = "textual-light" if app.theme != "textual-light" else "textual-dark"
        await pilot.pause(0.3)
        for w in widgets:
            now = [w.component_style(n) for n in names[w]]
            assert now == [w.get_component_rich_style(n) for n in names[w]]
            assert now != before[w]
        axis = widgets[0].component_style("chart--axis")
        assert axis in {seg.style for seg in widgets[0].render_line(1)}
