"""Session screen: state and why, counters, live plots, loop health, safety; the controls.

It only formats what the app's :class:`~exoapp.tui.view.TelemetryView` holds, on each
:class:`~exoapp.tui.messages.Telemetry` message (posted by the app's poller at 20 Hz), and
turns keys into operator triggers for the session process.
"""

from __future__ import annotations

import math

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Grid, Horizontal
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Footer, Static

from exoapp.session.codes import State
from exoapp.tui import messages as M
from exoapp.tui.view import TelemetryView, state_label
from exoapp.tui.widgets.chart import Chart
from exoapp.tui.widgets.titlebar import TitleBar
from exoapp.tui.widgets.gauge import ThresholdGauge

__all__ = ["SessionScreen", "health_text", "lockstep_text", "progress_text"]


def _set(widget: Static, text: str) -> None:
    """Update a fixed-size panel only when its text changed, without a layout pass."""
    if getattr(widget, "_shown", None) != text:
        widget._shown = text
        widget.update(text, layout=False)

_PAUSABLE = (State.DITHER, State.WAIT_EMG, State.TRACK, State.REST)
#: a restart (s in IDLE) waits until the knee moved less than this over the last second
SETTLED_KNEE_MOTION_RAD = math.radians(3.0)


def progress_text(v: TelemetryView) -> str:
    c = v.counters()
    if not c["sets"]:
        return "set -/-\nrep -/-\nrest -"
    rest = c["rest_s"]
    last = v.state is State.REST and not v.more_sets()      # unloading, not resting
    return (f"set {c['set']}/{c['sets']}\nrep {min(c['rep'], c['reps'])}/{c['reps']}\n"
            + ("unload" if last else "rest")
            + (f" {rest:.1f} s" if math.isfinite(rest) else " -"))


def health_text(v: TelemetryView, lockstep: bool = False) -> str:
    h = v.health()
    if lockstep:
        return lockstep_text(v, h.ui_missed)
    skip = f" ui-skip {h.ui_missed}" if h.ui_missed else ""
    if not math.isfinite(h.rate_Hz):
        return f"-- / {h.nominal_Hz:.0f} Hz\nlate p99 --\noverruns {h.late_ticks}{skip}"
    return (f"{h.rate_Hz:.0f} / {h.nominal_Hz:.0f} Hz\n"
            f"late p99 {h.lateness_p99_ms:.2f} ms\n"
            f"overruns {h.late_ticks}{skip}")


def lockstep_text(v: TelemetryView, ui_missed: int = 0) -> str:
    """The loop panel in lockstep: the loop is not paced by the wall clock (a tick follows
    the last at once, session time is simulated), so its rate and lateness in session time
    are the nominal ones by construction; what it says is how fast session time runs. While
    the session waits on the operator (the start held, paused, faulted, idle) the child
    runs session time at wall speed (:mod:`exoapp.tui.link`): "waits at 1x"."""
    sp = v.speed()
    pace = "--" if not math.isfinite(sp) else f"{sp:.0f}" if sp >= 10 else f"{sp:.1f}"
    st = v.state
    if ui_missed:
        last = f"ui-skip {ui_missed}"
    elif (st is State.WAIT_EMG and v.hold) or st in (State.PAUSED, State.FAULT,
                                                      State.IDLE):
        last = "waits at 1x"
    else:
        last = "not wall-paced"
    return f"lockstep {v.nominal_Hz:.0f} Hz\n{pace}x real time\n{last}"


class SessionScreen(Screen):
    BINDINGS = [("s", "start", "Start"), ("p", "pause", "Pause"),
                ("n", "skip_rest", "Skip rest"), ("a", "abort", "Abort"),
                ("r", "reset", "Reset"),
                Binding("q", "app.request_quit", "Quit", show=False)]

    def __init__(self) -> None:
        super().__init__()
        self.ended: dict | None = None

    def compose(self) -> ComposeResult:
        yield TitleBar(id="session-title")
        with Horizontal(id="status-row"):
            for name, title in (("state", "state"), ("progress", "sets"),
                                ("health", "loop"), ("safety", "safety")):
                w = Static("", id=f"{name}-panel", classes="panel")
                w.border_title = title
                yield w
        yield ThresholdGauge("EMG vs threshold", id="emg-gauge")
        with Grid(id="plots"):
            yield self._chart("plot-force", "actuator force (N)", ["desired", "measured"])
            yield self._chart("plot-muscle", "target muscle force (N)",
                              ["desired", "predicted", "true (sim)"])
            yield self._chart("plot-knee", "knee angle (rad; -1.57 = bent 90 deg)",
                              ["knee"])
            yield self._chart("plot-emg", "EMG envelope (x MVC)", ["envelope"],
                              ["threshold"])
        yield Footer()

    @staticmethod
    def _chart(id_: str, title: str, labels, lines=()) -> Chart:
        c = Chart(labels, lines, id=id_, classes="plot")
        c.border_title = title
        c.border_subtitle = "last 10 s"
        return c

    def on_mount(self) -> None:
        app = self.app
        app.session_screen = self
        if app.session is None:
            app.view = TelemetryView(getattr(app.protocol, "loop_rate_Hz", 1000.0))
        self._render_all()

    def on_unmount(self) -> None:
        if self.app.session_screen is self:
            self.app.session_screen = None

    # ------------------------------------------------------------------ updates
    def on_telemetry(self, message: M.Telemetry) -> None:
        self._render_all()

    def on_session_event(self, message: M.SessionEvent) -> None:
        ev = message.event
        if ev.get("kind") == "refused" and ev.get("trigger") == "reset" \
                and ev.get("state") == "fault":
            why = ev.get("fault_reason") or "a newer fault"
            self.notify(f"reset refused: a fault latched after the press ({why}); "
                        f"r again resets it", severity="warning", timeout=8)
        self._render_status()

    def on_session_started(self, message: M.SessionStarted) -> None:
        self._render_status()

    def on_session_ended(self, message: M.SessionEnded) -> None:
        self.ended = message.result
        self._render_status()

    def on_estop_raised(self, message: M.EstopRaised) -> None:
        self._render_status()

    def _render_all(self) -> None:
        self._render_status()
        self._render_plots()

    def _render_status(self) -> None:
        app, v = self.app, self.app.view
        c = app.config
        p = app.protocol
        name = getattr(p, "name", c.protocol)
        muscle = getattr(p, "target_muscle", "?")
        # what runs it first (simulator or hardware, pacing): at 80 columns the end is cut
        self.query_one("#session-title", TitleBar).update(
            f"backend {getattr(p, 'backend', c.backend or '?')}, {app.mode_label} | session "
            f"{name}: subject {c.subject}, target {muscle}")
        st = v.state
        state = self.query_one("#state-panel", Static)
        if self.ended is not None:
            out = self.ended.get("outcome", "?")
            err = self.ended.get("error")
            head = f"[b]ENDED: {escape(str(out))}[/b]"
            body = escape(err) if err else "writing the report..."
        elif app.session is None:
            head, body = "[b]READY[/b]", "press s to start the session"
        else:
            head = f"[b]{state_label(st)}[/b]"
            body = escape(v.reason())
            last = v.last_reason()
            if last:
                body += f"\n[dim]{escape(last)}[/dim]"
        _set(state, f"{head}  {body}")
        for s in State:
            state.set_class(st is s and self.ended is None, f"state-{s.name.lower()}")
        _set(self.query_one("#progress-panel", Static), progress_text(v))
        _set(self.query_one("#health-panel", Static),
             health_text(v, lockstep=not c.realtime))
        ok, text = v.safety()
        if ok and app.estop_pending and app.session_running:
            ok, text = False, "E-STOP raised: venting"
        safety = self.query_one("#safety-panel", Static)
        _set(safety, escape(text))
        safety.set_class(not ok, "fault")
        env, thr = v.emg()
        self.query_one("#emg-gauge", ThresholdGauge).set_value(env, thr)

    def _render_plots(self) -> None:
        v = self.app.view
        t, (fd, fm, md, mp, mt, knee, env, thr) = v.window(
            "desired_force_N", "force_N", "desired_muscle_force_N",
            "predicted_muscle_force_N", "true_muscle_force_N", "knee_angle_rad", "emg_env",
            "emg_threshold")
        xl = (-v.window_s, 0.0)
        self.query_one("#plot-force", Chart).set_data([(t, fd), (t, fm)], xl)
        muscle = [(t, md), (t, mp)]
        if len(mt) and math.isfinite(mt[-1]):
            muscle.append((t, mt))
        self.query_one("#plot-muscle", Chart).set_data(muscle, xl)
        self.query_one("#plot-knee", Chart).set_data([(t, knee)], xl)
        th = [float(thr[-1])] if len(thr) and math.isfinite(thr[-1]) else []
        self.query_one("#plot-emg", Chart).set_data([(t, env)], xl, hlines=th)

    # ------------------------------------------------------------------ controls
    def _refuse(self, text: str) -> None:
        self.notify(text, severity="warning", timeout=3)

    def action_start(self) -> None:
        app, v = self.app, self.app.view
        if self.ended is not None:
            return self._refuse("the session has ended")
        if app.session is None:
            app.start_session()
            self._render_status()
            return
        st = v.state
        if st is State.WAIT_EMG and v.hold:
            app.send("start")
        elif st is State.IDLE:
            swinging = self._leg_swinging("s")
            if swinging:
                return self._refuse(swinging)
            app.send("start")
        elif st is None:
            self._refuse("the session is starting (stiction test, dither)")
        else:
            self._refuse(f"already running ({state_label(st)})")
        self._render_status()

    def action_pause(self) -> None:
        st = self.app.view.state
        if st is State.PAUSED:
            self.app.send("resume")
        elif st in _PAUSABLE:
            self.app.send("pause")
        else:
            self._refuse(f"cannot pause in {state_label(st)}")

    def action_skip_rest(self) -> None:
        v = self.app.view
        if v.state is State.REST and not v.more_sets():
            self._refuse("no rest after the last set: the load fades out, then done")
        elif v.state is State.REST:
            self.app.send("skip_rest")
        else:
            self._refuse("not resting")

    def _leg_swinging(self, key: str) -> str | None:
        """Why ``key`` (reset, restart) must wait, or None: after a fault the relaxed leg
        may still swing on the vented device (an e-stop or a dropped load kicks it out);
        a reset or a restart then faults again at once on the velocity limit."""
        moved = self.app.view.knee_motion_rad(1.0)
        if moved > SETTLED_KNEE_MOTION_RAD:
            return (f"the leg is still swinging ({math.degrees(moved):.0f} deg in the last "
                    f"second): {key} again once it settles")
        return None

    def action_reset(self) -> None:
        if self.app.view.state is State.FAULT:
            swinging = self._leg_swinging("r")
            if swinging:
                return self._refuse(swinging)
            self.app.send("reset")
            self.notify("fault reset sent: s restarts the interrupted set", timeout=4)
        else:
            self._refuse("no fault latched")

    def action_abort(self) -> None:
        from exoapp.tui.screens.confirm import ConfirmScreen

        if not self.app.session_running:
            return self._refuse("no session running")

        def answer(yes: bool | None) -> None:
            if yes:
                self.app.send("abort")
        self.app.push_screen(ConfirmScreen(
            "Abort the session? The remaining sets will not be run. The data recorded so "
            "far is kept.", yes="Abort session"), answer)
