"""The summary screen's paths fit 80 columns: the data folder relative to the current
folder (or from ~), the report and figures relative to the data folder; the export
commands still name the data folder the shell finds from here."""

from __future__ import annotations

from pathlib import Path

from exoapp.tui.screens.summary import SummaryScreen, shown_path
from tests.tui.conftest import run_async
from tests.tui.fakes import fake_summary

NAME = "20261219-010554_quick_demo_S01_s0"


def test_shown_path(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    cwd = tmp_path / "study"
    assert shown_path(cwd / "sessions" / NAME, cwd) == f"sessions/{NAME}"
    assert shown_path(cwd, cwd) == "."
    assert shown_path(tmp_path / "home" / "data" / NAME, cwd) == f"~/data/{NAME}"
    assert shown_path("/srv/exo/" + NAME, cwd) == "/srv/exo/" + NAME


def _lines(widget) -> list[str]:
    return str(widget.render()).splitlines()


@run_async
async def test_summary_paths_fit_at_80_columns(make_app, tmp_path, monkeypatch):
    study = tmp_path / "operator" / "studies" / "knee-exo-2026" / "pilot-week-03"
    d = study / "sessions" / NAME
    d.mkdir(parents=True)
    monkeypatch.chdir(study)
    result = {"outcome": "completed", "directory": str(d), "faults": [],
              "sim_time_s": 25.4}
    app, _ = make_app(SummaryScreen(result, fake_summary(), str(d / "report")))
    assert len(str(d)) + 10 > 80                  # the full path would wrap
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(0.2)
        scr = app.screen
        head, figs, export = (scr.query_one(f"#{i}") for i in ("summary-head", "figures",
                                                                 "export"))
        text = "\n".join(_lines(head))
        assert f"data      sessions/{NAME}" in text
        assert "report    report/report.md in the data folder (summary.json next to" in text
        assert _lines(figs)[0] == "figures (in the data folder)"
        assert "  report/force_by_set.png" in _lines(figs)
        assert f"  exoapp export sessions/{NAME} --format csv" in _lines(export)
        for w in (head, figs, export):           # one screen line per text line
            assert w.size.height == len(_lines(w)), (w.id, w.size, _lines(w))
            assert w.region.right <= 80
        assert Path(f"sessions/{NAME}").resolve() == d    # the shell finds it from here


@run_async
async def test_a_session_with_no_samples_offers_no_export_that_would_fail(make_app, tmp_path):
    """E-stopped in its stiction test (which records no sample): the summary offered
    'exoapp export ... --format csv', which then failed ('no samples to export')."""
    import json

    d = tmp_path / NAME
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps({"rows_written": 0, "outcome": "fault"}))
    result = {"outcome": "fault", "directory": str(d), "faults": [], "sim_time_s": 0.0}
    app, _ = make_app(SummaryScreen(result, None, None))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(0.2)
        text = str(app.screen.query_one("#export").render())
    assert "nothing to export" in text and "--format" not in text
    (d / "manifest.json").write_text(json.dumps({"rows_written": 120, "outcome": "fault"}))
    app, _ = make_app(SummaryScreen(result, None, None))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(0.2)
        assert "--format csv" in str(app.screen.query_one("#export").render())
