"""Set-up screen: an error goes when its field is edited; the data folder is checked
(creatable and writable) before the session, and nothing is created by the check."""

from __future__ import annotations

import os

from exoapp.tui.screens.calibration import CalibrationScreen
from exoapp.tui.screens.setup import SetupScreen, data_dir_problem
from tests.tui.conftest import run_async


async def _until(pilot, cond, n=60):
    for _ in range(n):
        await pilot.pause(0.05)
        if cond():
            return True
    return False


def _error(app, field):
    lab = app.screen.query_one(f"#error-{field}")
    return lab.has_class("shown"), str(lab.render())


@run_async
async def test_an_error_goes_when_its_field_is_edited(make_app, tmp_path):
    app, _ = make_app("setup")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nbackend = "sim"\n')
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        scr = app.screen
        scr.query_one("#subject").value = "bad name!"
        await pilot.press("enter")
        await pilot.pause()
        assert _error(app, "subject")[0]
        await pilot.press("backspace")             # the operator edits it: no enter yet
        await pilot.pause()
        assert not _error(app, "subject")[0]
        assert not scr.query_one("#field-subject").has_class("invalid")
        scr.query_one("#subject").value = "S02"
        scr.query_one("#protocol").value = str(bad)
        await pilot.press("enter")
        assert await _until(pilot, lambda: _error(app, "protocol")[0])
        scr.query_one("#protocol").focus()
        await pilot.press("end", "x")               # still a bad file: not re-checked yet
        await pilot.pause()
        assert not _error(app, "protocol")[0]
        assert isinstance(app.screen, SetupScreen)


@run_async
async def test_a_drop_down_error_goes_when_another_choice_is_made(make_app, monkeypatch):
    from exoapp.errors import BackendUnavailable
    from exoapp.io import registry

    def unavailable():
        raise BackendUnavailable("backend 'nidaq' needs the nidaqmx driver")
    monkeypatch.setitem(registry._RUNTIME, "nidaq", unavailable)
    app, _ = make_app("setup", backend="nidaq")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        await pilot.press("enter")
        assert await _until(pilot, lambda: _error(app, "backend")[0])
        app.screen.query_one("#backend").value = "sim"
        await pilot.pause()
        assert not _error(app, "backend")[0]


def test_data_dir_problem(tmp_path):
    assert data_dir_problem(tmp_path) is None
    assert data_dir_problem(tmp_path / "new" / "deeper") is None     # creatable
    assert not (tmp_path / "new").exists()                           # not created
    f = tmp_path / "afile"
    f.write_text("x")
    assert data_dir_problem(f) == f"{f} is not a folder"
    assert data_dir_problem(f / "sub") == f"{f} is not a folder"


@run_async
async def test_setup_refuses_a_data_folder_under_a_file(make_app, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    out = f / "sessions"
    app, _ = make_app("setup", out_dir=str(out))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        await pilot.press("enter")
        assert await _until(pilot, lambda: _error(app, "out")[0])
        shown, text = _error(app, "out")
        assert str(out) in text and "is not a folder" in text and "--out" in text
        assert isinstance(app.screen, SetupScreen)
        lab = app.screen.query_one("#error-out")
        assert lab.region.right <= 80               # wrapped at 80 columns, not cut


@run_async
async def test_setup_refuses_an_unwritable_data_folder_and_creates_nothing(
        make_app, tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    out = ro / "a" / "b"
    real = os.access
    monkeypatch.setattr("exoapp.tui.screens.setup.os.access",
                        lambda p, mode: False if os.fspath(p) == str(ro) else real(p, mode))
    app, _ = make_app("setup", out_dir=str(out))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        await pilot.press("enter")
        assert await _until(pilot, lambda: _error(app, "out")[0])
        text = _error(app, "out")[1]
        assert str(out) in text and f"{ro} is not writable" in text
        assert isinstance(app.screen, SetupScreen)
    assert list(ro.iterdir()) == []


@run_async
async def test_setup_accepts_a_data_folder_still_to_be_made_without_making_it(
        make_app, tmp_path):
    out = tmp_path / "new" / "deeper"
    app, _ = make_app("setup", out_dir=str(out))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        await pilot.press("enter")
        assert await _until(pilot, lambda: isinstance(app.screen, CalibrationScreen))
    assert not (tmp_path / "new").exists()
