"""Summary screen: outcome, faults, per-set numbers and figures of the report, where the
data went and how to export it.

Paths are shown short enough for 80 columns: the data folder relative to the current
folder when it is inside it (else from ``~`` or in full), the report and the figures
relative to the data folder; the export commands run from the current folder as shown.
The console prints the data folder's full path when it quits.
"""

from __future__ import annotations

import shlex
from pathlib import Path

from textual.app import ComposeResult
from textual.containers import VerticalScroll
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Static

from exoapp.tui.widgets.titlebar import TitleBar

__all__ = ["SummaryScreen", "set_rows", "shown_path", "spread_rows"]


def shown_path(path: str | Path, cwd: Path | None = None) -> str:
    """``path`` relative to ``cwd`` (default: the current folder) when inside it, else
    from ``~`` when inside the home folder, else as it is."""
    p = Path(path)
    for base, prefix in ((cwd or Path.cwd(), ""), (Path.home(), "~/")):
        try:
            rel = p.relative_to(base)
        except ValueError:
            continue
        return prefix + str(rel) if str(rel) != "." else (prefix.rstrip("/") or ".")
    return str(p)


def _shell_arg(shown: str) -> str:
    """``shown`` as a shell argument (a leading ``~/`` left unquoted: the shell expands
    it)."""
    if shown.startswith("~/"):
        return "~/" + shlex.quote(shown[2:])
    return shlex.quote(shown)


def _inside(path: Path, folder: Path) -> str | None:
    try:
        return str(path.relative_to(folder))
    except ValueError:
        return None


def recorded_rows(directory) -> int | None:
    """The samples the session's recorder wrote (its final manifest), None if unknown."""
    import json

    try:
        n = json.loads((Path(directory) / "manifest.json").read_text()).get("rows_written")
    except (OSError, ValueError, AttributeError):
        return None
    return n if isinstance(n, int) else None


def _f(v, fmt: str = ".1f") -> str:
    return "n/a" if v is None else format(v, fmt)


def _session(summary: dict | None) -> dict:
    if not summary:
        return {}
    ses = summary.get("sessions") or []
    return ses[0] if len(ses) == 1 else (summary.get("combined") or {})


def set_rows(summary: dict | None) -> list[tuple[str, ...]]:
    """Per set: index, mode, reps, desired mean, achieved mean, SD, RMS error N and %,
    EMG mean and SD, profile (last: the longest)."""
    return [(str(e.get("index")), str(e.get("mode")), str(e.get("n_reps")),
             _f(e.get("force_desired_mean_N")), _f(e.get("force_achieved_mean_N")),
             _f(e.get("force_achieved_sd_N")), _f(e.get("rms_error_N")),
             _f(e.get("rms_error_pct")), _f(e.get("emg_mean"), ".3f"),
             _f(e.get("emg_sd"), ".3f"), str(e.get("profile") or ""))
            for e in _session(summary).get("sets", [])]


def _sets(v) -> str:
    return ", ".join(str(i) for i in v) if isinstance(v, (list, tuple)) else str(v)


def spread_rows(summary: dict | None) -> list[tuple[str, ...]]:
    """Direct vs indirect: profile, sets, force SD direct / indirect, ratio, EMG ratio."""
    return [(str(d.get("profile")),
             f"{_sets(d.get('direct_sets'))} / {_sets(d.get('indirect_sets'))}",
             f"{_f(d.get('force_sd_direct_N'))} / {_f(d.get('force_sd_indirect_N'))}",
             _f(d.get("force_spread_ratio"), ".3f"), _f(d.get("emg_spread_ratio"), ".3f"))
            for d in _session(summary).get("direct_indirect", [])]


class SummaryScreen(Screen):
    BINDINGS = [("n", "new", "New session"), ("q", "app.request_quit", "Quit")]

    def __init__(self, result: dict, summary: dict | None, report_dir: str | None,
                 error: str | None = None) -> None:
        super().__init__()
        self.result, self.summary = result, summary
        self.report_dir, self.error = report_dir, error

    def compose(self) -> ComposeResult:
        r = self.result
        out = r.get("outcome", "?")
        yield TitleBar(f"summary: session {out}")
        with VerticalScroll(id="summary"):
            d = r.get("directory")
            lines = [f"[b]outcome[/b]   {out}"
                     + (f" after {r['sim_time_s']:.1f} s of session time"
                        if r.get("sim_time_s") else "")]
            if r.get("why"):
                lines.append(f"[b]last[/b]      {escape(str(r['why']))}")
            for f in r.get("faults") or ():
                cause, reason = str(f.get("cause")), str(f.get("reason"))
                text = reason if reason.startswith(f"{cause}:") else f"{cause}: {reason}"
                lines.append(f"[b]fault[/b]     {escape(text)}")
            if r.get("error"):
                lines.append(f"[b]error[/b]     {escape(str(r['error']))}")
            lines.append(f"[b]data[/b]      "
                         f"{escape(shown_path(d) if d else 'nothing recorded')}")
            report_md = Path(self.report_dir or ".") / "report.md"
            in_data = _inside(report_md, Path(d)) if d else None
            if self.report_dir:
                where = f"{in_data} in the data folder" if in_data else shown_path(report_md)
                lines.append(f"[b]report[/b]    {escape(where)} (summary.json next to it)")
            if self.error:
                lines.append(f"[b]report[/b]    not written: {escape(str(self.error))}")
            yield Static("\n".join(lines), id="summary-head")
            yield Static("[b]per set[/b] (target muscle force while tracking; RMS error "
                         "of achieved vs desired)", classes="section")
            sets = DataTable(id="sets-table", show_cursor=False, zebra_stripes=True)
            sets.add_columns("set", "mode", "reps", "desired N", "achieved N", "SD N",
                             "RMS N", "RMS %", "EMG", "EMG SD", "profile")
            rows = set_rows(self.summary)
            sets.add_rows(rows or [("-",) * 11])
            yield sets
            spread = spread_rows(self.summary)
            if spread:
                yield Static("[b]direct vs indirect[/b] (spread over the range of motion)",
                             classes="section")
                t = DataTable(id="spread-table", show_cursor=False)
                t.add_columns("profile", "sets dir / ind", "force SD N dir / ind",
                              "force ratio", "EMG ratio")
                t.add_rows(spread)
                yield t
            figs = (self.summary or {}).get("figures") or []
            if figs:
                base = Path(self.report_dir or ".")
                rel = _inside(base, Path(d)) if d else None
                head = "[b]figures[/b] (in the data folder)" if rel is not None else \
                    f"[b]figures[/b] (in {escape(shown_path(base))})"
                yield Static(head + "\n" + "\n".join(
                    f"  {escape(str(Path(rel) / f) if rel is not None else str(f))}"
                    for f in figs), id="figures")
            if d and recorded_rows(d) == 0:
                # an export of it fails: no sample was recorded (e.g. stopped in the
                # stiction test, which records none)
                yield Static("[b]export[/b]\n  nothing to export: no sample was recorded "
                             "(the session ended before its control loop ran); its events "
                             "and manifest are in the data folder", id="export")
            elif d:
                e = escape(_shell_arg(shown_path(d)))
                yield Static("[b]export[/b]\n"
                             f"  exoapp export {e} --format csv\n"
                             f"  exoapp export {e} --format sto\n"
                             f"  exoapp report {e}", id="export")
        yield Footer()

    def action_new(self) -> None:
        self.app.new_session()
