"""The calibration screen's 'use this stiction' box reads ticked or not without colour:
an empty box unticked, an X ticked (Textual's Checkbox draws the X in both states)."""

from __future__ import annotations

from tests.tui.conftest import run_async


async def _settle(pilot, n=3):
    for _ in range(n):
        await pilot.pause(0.06)


def _box(widget) -> str:
    text = widget.render().plain
    return text[:3]


@run_async
async def test_the_use_calibration_box_shows_its_state_in_its_glyph(make_app, tmp_path):
    app, _ = make_app("calibration", out_dir=str(tmp_path))
    async with app.run_test(size=(80, 24)) as pilot:
        box = app.screen.query_one("#use-cal")
        assert _box(box) == "▐ ▌" and not box.value          # disabled, not ticked
        await pilot.press("1")
        await _settle(pilot, 2)
        assert not box.disabled and _box(box) == "▐ ▌"
        await pilot.click("#use-cal")
        await _settle(pilot)
        assert box.value and app.use_calibration and _box(box) == "▐X▌"
        await pilot.click("#use-cal")
        await _settle(pilot)
        assert not box.value and not app.use_calibration and _box(box) == "▐ ▌"
        assert "use this stiction in the session" in box.render().plain
