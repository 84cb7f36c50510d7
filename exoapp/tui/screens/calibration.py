"""Calibration screen: run the stiction, viscous C_v and valve calibrations and see the fits.

Each routine runs in its own process (:class:`exoapp.tui.calib_job.CalibrationJob`, on a
separately opened backend: the simulator with the rod free or clamped); a thread worker
waits for it and posts :class:`~exoapp.tui.messages.CalibrationDone`. The e-stop key ends
a running routine (SIGTERM: the loop vents). ``w`` writes the results to a calibration file
in the data folder; "use the fitted stiction" hands that file to the session (its stiction
test is then skipped).
"""

from __future__ import annotations

import time

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Button, Checkbox, Footer, Static

from exoapp.tui import messages as M
from exoapp.tui.calib_job import KINDS, SHORT, fit_curves, result_objects, summary_lines
from exoapp.tui.widgets.chart import Chart
from exoapp.tui.widgets.tickbox import TickBox
from exoapp.tui.widgets.titlebar import TitleBar

__all__ = ["CalibrationScreen"]

_KEYS = {"1": "stiction", "2": "viscous", "3": "valve"}


def rig_of(protocol) -> tuple:
    """(device, backend) a calibration is measured on."""
    return (getattr(protocol, "device_name", None), getattr(protocol, "backend", None))


def forget_other_rig(app) -> None:
    """Results measured on another device or backend than the protocol's now are not
    this rig's: dropped, with the file handed to the session and the 'use' choice (they
    were shown, and written under the new device's name)."""
    if app.calibration and app.calibration_rig not in (None, rig_of(app.protocol)):
        app.calibration.clear()
        app.calibration_file, app.use_calibration, app.calibration_rig = None, False, None
        dev, be = rig_of(app.protocol)
        app.notify(f"device or backend changed (now {dev}, {be}): the earlier calibration "
                   f"results are dropped", severity="warning", timeout=6)


class CalibrationScreen(Screen):
    BINDINGS = [("1", "run('stiction')", "Stiction"), ("2", "run('viscous')", "C_v"),
                ("3", "run('valve')", "Valve"), ("w", "write", "Write file"),
                ("c", "continue", "Continue"),
                Binding("enter", "continue", "Continue", show=False),
                ("escape", "back", "Back")]

    def __init__(self) -> None:
        super().__init__()
        self.running: str | None = None
        self.shown: str | None = None

    def compose(self) -> ComposeResult:
        forget_other_rig(self.app)        # before the results and the checkbox show
        p = self.app.protocol
        dev = getattr(p, "device_name", "?")
        be = getattr(p, "backend", "sim")
        yield TitleBar(f"calibration: device {dev}, backend {be} (bench: rod free for "
                       "stiction and C_v, clamped for the valve)")
        with Horizontal(id="cal-panels"):
            for key, (kind, (label, _)) in zip(_KEYS, KINDS.items()):
                with Vertical(classes="cal-panel", id=f"panel-{kind}") as panel:
                    panel.border_title = label
                    yield Button(f"{key}  run {SHORT[kind]}", id=f"run-{kind}",
                                 classes="cal-run", compact=True)
                    yield Static("not run", id=f"status-{kind}", classes="cal-status")
                    yield Static("", id=f"numbers-{kind}", classes="cal-numbers")
        chart = Chart(id="fit-chart")
        chart.border_title = "fit: run a calibration to see it"
        yield chart
        with Horizontal(id="cal-bottom"):
            yield TickBox("use this stiction in the session",
                           value=self.app.use_calibration, id="use-cal",
                           disabled="stiction" not in self.app.calibration)
            yield Static("", id="cal-file")
            yield Button("c  continue", id="continue", variant="primary",
                         compact=True)
        yield Footer()

    def on_mount(self) -> None:
        for kind, res in self.app.calibration.items():
            self._show(kind, {"kind": kind, "result": res})
        self.query_one("#continue", Button).focus()

    # ------------------------------------------------------------------ running
    @on(Button.Pressed, ".cal-run")
    def _pressed(self, event: Button.Pressed) -> None:
        self.action_run(event.button.id.removeprefix("run-"))

    def action_run(self, kind: str) -> None:
        if self.running:
            self.notify(f"{self.running} calibration still running", severity="warning")
            return
        app, p = self.app, self.app.protocol
        be = getattr(p, "backend", "sim")
        opts = {} if be == "sim" else dict(getattr(p, "backend_options", {}) or {})
        try:
            job = app.calibration_factory(kind, getattr(p, "device", None), be, opts,
                                          app.config.seed)
            job.start()
        except Exception as e:
            self._status(kind, f"cannot start: {type(e).__name__}: {e}", "error")
            return
        app.cal_job, self.running = job, kind
        self._status(kind, "running... (e-stop: ctrl+e)", "running")
        self._wait(job, kind)

    @work(thread=True, group="calibration")
    def _wait(self, job, kind: str) -> None:
        t0 = time.monotonic()
        out = None
        while out is None:
            out = job.result(0.1)
            if out is None and time.monotonic() - t0 > 600:
                job.cancel()
                out = {"kind": kind, "error": "timed out after 600 s"}
        if hasattr(job, "reap"):
            job.reap()
        self.post_message(M.CalibrationDone(kind, out))

    def on_calibration_done(self, message: M.CalibrationDone) -> None:
        self.running = None
        self.app.cal_job = None
        out = message.outcome
        if out.get("error"):
            self._status(message.kind, out["error"], "error")
            return
        self.app.calibration[message.kind] = out["result"]
        self.app.calibration_rig = rig_of(self.app.protocol)
        self.app.calibration_file = None          # the file no longer holds everything
        self._show(message.kind, out)
        if message.kind == "stiction":
            self.query_one("#use-cal", Checkbox).disabled = False

    def on_estop_raised(self, message: M.EstopRaised) -> None:
        if self.running:
            self._status(self.running, "stopped by the e-stop (valves vented)", "error")

    def _status(self, kind: str, text: str, cls: str = "") -> None:
        st = self.query_one(f"#status-{kind}", Static)
        st.update(escape(text))
        for c in ("running", "error", "done"):
            st.set_class(c == cls, c)

    def _show(self, kind: str, out: dict) -> None:
        res = out["result"]
        took = out.get("elapsed_s")
        self._status(kind, "done" + (f" in {took:.1f} s" if took else ""), "done")
        self.query_one(f"#numbers-{kind}", Static).update("\n".join(summary_lines(kind, res)))
        series, labels, axes = fit_curves(kind, res)
        x0 = min(float(x.min()) for x, _ in series)
        x1 = max(float(x.max()) for x, _ in series)
        chart = self.query_one("#fit-chart", Chart)
        chart.border_title = f"fit: {KINDS[kind][0]}: {axes['y']} vs {axes['x']}"
        chart.set_data(series, (x0, x1), labels=labels)
        self.shown = kind

    # ------------------------------------------------------------------ file, navigation
    def action_write(self, then_continue: bool = False) -> None:
        if self.running:
            self.notify(f"wait for the {self.running} calibration (or e-stop it)",
                        severity="warning")
            return
        if not self.app.calibration:
            self.notify("run a calibration first", severity="warning")
            return
        self._write(then_continue)

    @work(thread=True, exclusive=True, group="calibration-file")
    def _write(self, then_continue: bool) -> None:
        from exoapp.control.calibration import write_calibration

        app, p = self.app, self.app.protocol
        name = getattr(p, "device_name", "device")
        path = app.data_dir / f"calibration_{name}.toml"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_calibration(path, result_objects(app.calibration),
                              device=getattr(p, "device", None),
                              backend=getattr(p, "backend", ""))
            err = None
        except Exception as e:
            err = f"{type(e).__name__}: {e}"
        self.post_message(M.CalibrationWritten(str(path), err,
                                               "continue" if then_continue else None))

    def on_calibration_written(self, message: M.CalibrationWritten) -> None:
        if message.error:
            self.query_one("#cal-file", Static).update(escape(f"not written: {message.error}"))
            return
        self.app.calibration_file = message.path
        self.query_one("#cal-file", Static).update(escape(f"written: {message.path}"))
        if message.then == "continue":
            self._go()

    @on(Checkbox.Changed, "#use-cal")
    def _use(self, event: Checkbox.Changed) -> None:
        self.app.use_calibration = event.value

    @on(Button.Pressed, "#continue")
    def action_continue(self) -> None:
        if self.running:
            self.notify(f"wait for the {self.running} calibration (or e-stop it)",
                        severity="warning")
            return
        app = self.app
        if app.use_calibration and "stiction" in app.calibration and not app.calibration_file:
            self.action_write(then_continue=True)
            return
        self._go()

    def _go(self) -> None:
        from exoapp.tui.screens.session import SessionScreen

        self.app.switch_to(SessionScreen())

    def action_back(self) -> None:
        if self.running:
            self.notify("a calibration is running", severity="warning")
            return
        from exoapp.tui.screens.setup import SetupScreen

        self.app.switch_to(SetupScreen())
