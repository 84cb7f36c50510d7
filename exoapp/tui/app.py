"""The operator console (Textual): a thin shell over the session process.

The app owns the session link (:class:`exoapp.tui.link.ConsoleSession`, or any object with
its methods, e.g. a fake for tests), a :class:`~exoapp.tui.view.TelemetryView`, and the
global keys (:mod:`exoapp.tui.keys`): emergency stop, help, quit. Screens:
set-up -> calibration -> session -> summary.

Never blocking the UI on the child: telemetry, events and the result are polled with
``set_interval`` (shared-memory ring, ``get_nowait``, ``poll(0)``); starting, stopping,
calibration runs, protocol validation and the report run in thread workers that only post
messages (:mod:`exoapp.tui.messages`). Closing: quitting, SIGHUP (terminal closed) and
SIGTERM all end in :meth:`ConsoleApp.shutdown`: a clean :meth:`stop` of the session (abort,
wait; the child vents and closes its recording).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from textual import work
from textual.app import App
from textual.binding import Binding

from exoapp.tui import messages as M
from exoapp.tui.keys import ESTOP_KEYS
from exoapp.tui.services import (default_calibration, default_report, default_session,
                                 last_reason, prepare_multiprocessing)
from exoapp.tui.view import TelemetryView, ended_in_fault

__all__ = ["ConsoleApp", "ConsoleConfig"]

POLL_HZ = 20.0          # telemetry polling and plot refresh (>= 10 Hz)
#: what ``exoapp tui`` exits with when a session it ran ended in a fault (as ``exoapp run``)
EXIT_SESSION_FAULT = 4


@dataclass(frozen=True)
class ConsoleConfig:
    """What the console starts with (the set-up screen can change most of it)."""

    protocol: str = "quick_demo"
    subject: str = "S01"
    backend: str | None = None
    device: str | None = None
    controller: str | None = None
    out_dir: str | None = None
    realtime: bool = True
    seed: int = 0
    rt_priority: int | None = 50


class ConsoleApp(App):
    """exoapp operator console (see the module doc)."""

    TITLE = "exoapp"
    # no command palette: nothing of the console is in it, and its footer entry pushed
    # "? Help" off an 80-column footer
    ENABLE_COMMAND_PALETTE = False
    CSS_PATH = ["app.tcss", "screens.tcss"]
    BINDINGS = [
        Binding(ESTOP_KEYS[0], "estop", "E-STOP", priority=True, id="estop"),
        Binding(ESTOP_KEYS[1], "estop", "E-STOP", show=False, priority=True,
                id="estop_alt"),
        Binding("question_mark,f1", "help", "Help", id="help"),
        Binding("ctrl+q", "request_quit", "Quit", priority=True, id="quit"),
        # a terminal's habit: say what does stop things here (a text field keeps its copy)
        Binding("ctrl+c", "ctrl_c_hint", show=False, id="ctrl_c"),
    ]

    def __init__(self, config: ConsoleConfig | None = None, *,
                 session_factory: Callable[[Any], Any] = default_session,
                 calibration_factory: Callable[..., Any] = default_calibration,
                 report_writer: Callable[[str], tuple[dict, str]] = default_report,
                 start_screen: Any = "setup", poll_hz: float = POLL_HZ) -> None:
        super().__init__()
        prepare_multiprocessing()
        self.config = config or ConsoleConfig()
        self.session_factory = session_factory
        self.calibration_factory = calibration_factory
        self.report_writer = report_writer
        self.start_screen = start_screen
        self.poll_hz = poll_hz
        self.protocol = None                  # the validated protocol (set-up screen)
        self.calibration: dict[str, dict] = {}   # kind -> result dict
        self.calibration_rig: tuple | None = None  # (device, backend) they were measured on
        self.calibration_file: str | None = None
        self.use_calibration = False
        self.cal_job = None
        self.session = None
        self.session_result: dict | None = None
        self.view = TelemetryView()
        self.session_faults = 0           # sessions of this console that ended in a fault
        self.estop_count = 0
        self.estop_pending = False        # raised, not yet reset
        self._ended = False
        self._shut = False
        self.session_screen = None

    # ------------------------------------------------------------------ lifecycle
    def on_mount(self) -> None:
        self.set_interval(1.0 / self.poll_hz, self._poll, name="telemetry")
        self._install_signals()
        first = self.start_screen
        if isinstance(first, str):
            first = self._screen_class(first)()
        self.push_screen(first)

    @staticmethod
    def _screen_class(name: str):
        from exoapp.tui.screens.calibration import CalibrationScreen
        from exoapp.tui.screens.session import SessionScreen
        from exoapp.tui.screens.setup import SetupScreen

        return {"setup": SetupScreen, "calibration": CalibrationScreen,
                "session": SessionScreen}[name]

    def _install_signals(self) -> None:
        import asyncio

        try:
            loop = asyncio.get_running_loop()
            loop.add_signal_handler(signal.SIGHUP, self._on_hangup)
            loop.add_signal_handler(signal.SIGTERM, self._on_terminate)
        except (NotImplementedError, RuntimeError, ValueError, AttributeError):
            pass            # not the main thread (tests) or no such signal

    def _on_hangup(self) -> None:
        """Terminal closed: clean stop of the session (data kept), then leave at once.

        Not through ``exit()``: Textual's shutdown writes to the terminal that is gone, its
        writer thread dies on the I/O error and the shutdown then waits for it forever."""
        try:
            self.shutdown(reason="the terminal closed (SIGHUP)")   # the child got it too
        finally:
            os._exit(0)

    def _on_terminate(self) -> None:
        """SIGTERM (the terminal is still there): clean stop, then a normal exit."""
        self.shutdown(reason="SIGTERM to the console")
        self.exit(return_code=0)

    def on_unmount(self) -> None:
        self.shutdown()

    def shutdown(self, reason: str | None = None) -> dict | None:
        """Stop whatever actuates (idempotent): calibration job, then the session (clean
        stop: abort - ``reason`` on its record, default the operator's - and wait for the
        child to vent and close its recording)."""
        if self._shut:
            return self.session_result
        self._shut = True
        if self.cal_job is not None:
            try:
                self.cal_job.cancel()
                if hasattr(self.cal_job, "reap"):
                    self.cal_job.reap()
            except Exception:
                pass
        if self.session is not None:
            try:
                res = self.session.stop(reason=reason)
                if res is not None:
                    self.session_result = res
            finally:
                try:
                    self.session.close()
                except Exception:
                    pass
        return self.session_result

    # ------------------------------------------------------------------ global keys
    def action_estop(self) -> None:
        """Emergency stop: the session child latches 'external' and vents in its next tick;
        a calibration child gets SIGTERM and vents on its way out."""
        self.estop_count += 1
        what = []
        if self.session is not None and not self._ended:
            # the flag is read every tick by each of the child's loops (the in-session
            # stiction test's too), from its first: no signal, which would end a child
            # still starting before it records anything, and read as a signal, not an
            # e-stop; a child still being spawned reads it once it runs
            self.session.estop()
            self.estop_pending = True
            what.append("session")
        if self.cal_job is not None and self.cal_job.result(0) is None:
            self.cal_job.cancel()
            what.append("calibration")
        text = ("E-STOP sent: " + " and ".join(what) + " vents within one control tick") \
            if what else "E-STOP: nothing is actuating (valves vented)"
        self.notify(text, title="EMERGENCY STOP", severity="error", timeout=6)
        for scr in self.screen_stack:
            scr.post_message(M.EstopRaised(", ".join(what) or "nothing"))

    def action_ctrl_c_hint(self) -> None:
        self.notify("ctrl+c stops nothing here: ctrl+e (or !) is the emergency stop, ctrl+q "
                    "quits (the session is stopped cleanly first)", severity="warning",
                    timeout=6)

    def action_help(self) -> None:
        from exoapp.tui.screens.help import HelpScreen

        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen())

    def action_request_quit(self) -> None:
        from exoapp.tui.screens.confirm import ConfirmScreen

        if not self.session_running:
            self.exit()
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self.notify("stopping the session cleanly...", timeout=10)
                self._stop_worker()
        self.push_screen(ConfirmScreen("Quit: stop the running session cleanly (valves "
                                       "vented, data kept) and leave?", yes="Stop and quit"),
                         answer)

    @work(thread=True, exclusive=True, group="stop")
    def _stop_worker(self) -> None:
        self.shutdown()
        self.post_message(M.Stopped())

    def on_stopped(self, message: M.Stopped) -> None:
        self.exit()

    # ------------------------------------------------------------------ session
    @property
    def session_running(self) -> bool:
        s = self.session
        return s is not None and getattr(s, "started", True) and not self._ended

    def session_spec(self):
        from exoapp.tui.link import ConsoleSpec

        c = self.config
        cal = self.calibration_file if self.use_calibration else None
        return ConsoleSpec(protocol=c.protocol, subject_name=c.subject, seed=c.seed,
                           out_dir=str(self.data_dir), realtime=c.realtime,
                           backend=c.backend,
                           device=c.device, controller=c.controller, calibration=cal,
                           rt_priority=c.rt_priority)

    def start_session(self) -> None:
        """Create and start the session process (in a worker: spawning takes a moment)."""
        if self.session is not None:
            return
        rate = getattr(self.protocol, "loop_rate_Hz", 1000.0) if self.protocol else 1000.0
        self.view = TelemetryView(nominal_Hz=rate)
        self._ended = False
        self.estop_pending = False
        self.session = self.session_factory(self.session_spec())
        self._start_worker(self.session)

    @work(thread=True, exclusive=True, group="session-start")
    def _start_worker(self, session) -> None:
        try:
            session.start()
            self.post_message(M.SessionStarted())
        except Exception as e:
            self.post_message(M.SessionStarted(error=f"{type(e).__name__}: {e}"))

    def on_session_started(self, message: M.SessionStarted) -> None:
        if message.error:
            self._ended = True
            self.notify(f"cannot start the session: {message.error}", severity="error")
        if self.session_screen is not None:
            self.session_screen.post_message(message)

    def send(self, trigger: str) -> bool:
        if not self.session_running:
            return False
        if trigger == "start":
            self.view.hold = False
        if trigger == "reset":
            self.view.hold = True
            self.estop_pending = False
            self.session.reset(faults_seen=self.view.faults_seen)
        elif trigger == "abort" and hasattr(self.session, "abort"):
            self.session.abort()        # the stiction test stops on it too
        else:
            self.session.send(trigger)
        return True

    def _poll(self) -> None:
        s = self.session
        if s is None or not getattr(s, "started", True) or self._ended:
            return
        rows, skipped = s.telemetry()
        target = self.session_screen
        for ev in s.events():
            self.view.event(ev)
            if target is not None:
                target.post_message(M.SessionEvent(ev))
        if len(rows) or skipped:
            self.view.push(rows, skipped)
            if target is not None:
                target.post_message(M.Telemetry())
        if not s.alive:
            self._ended = True
            self.session_result = s.result(0) or {"outcome": "crashed", "directory": None,
                                                   "faults": []}
            for ev in s.events():
                self.view.event(ev)
            self.session_faults += ended_in_fault(self.session_result)
            self.view.ended(self.session_result)
            self.post_message(M.SessionEnded(self.session_result))

    def on_session_ended(self, message: M.SessionEnded) -> None:
        if self.session_screen is not None:
            self.session_screen.post_message(M.SessionEnded(message.result))
        d = message.result.get("directory")
        if d:
            self._report_worker(d)
        else:
            self.post_message(M.ReportReady(None, None, message.result.get("error")
                                            or "the session recorded no data"))

    @work(thread=True, exclusive=True, group="report")
    def _report_worker(self, directory: str) -> None:
        why = last_reason(directory)
        if why and self.session_result is not None:
            self.session_result.setdefault("why", why)
        try:
            summary, out = self.report_writer(directory)
            self.post_message(M.ReportReady(summary, out))
        except Exception as e:
            self.post_message(M.ReportReady(None, None, f"{type(e).__name__}: {e}"))

    def on_report_ready(self, message: M.ReportReady) -> None:
        from exoapp.tui.screens.summary import SummaryScreen

        self.report = message
        self.switch_to(SummaryScreen(self.session_result or {}, message.summary,
                                     message.report_dir, message.error))

    def switch_to(self, screen) -> None:
        """Replace everything above the base screen with ``screen`` (modals closed)."""
        while len(self.screen_stack) > 2:
            self.pop_screen()
        if len(self.screen_stack) == 2:
            self.switch_screen(screen)
        else:
            self.push_screen(screen)

    def new_session(self) -> None:
        """Back to the set-up for another session (the last one has ended)."""
        from exoapp.tui.screens.setup import SetupScreen

        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
        self.session, self.session_screen, self._ended = None, None, False
        self.session_result, self._shut = None, False
        # an e-stop of the last session is not one of the next (its safety panel said
        # "E-STOP raised: venting" all through the next session's tracking)
        self.estop_pending = False
        self.switch_to(SetupScreen())

    def update_config(self, **changes) -> None:
        self.config = replace(self.config, **changes)

    @property
    def data_dir(self) -> Path:
        return self.data_dir_for(self.protocol)

    def data_dir_for(self, protocol) -> Path:
        """The data folder: ``--out``, else the protocol's recording directory."""
        base = self.config.out_dir or getattr(getattr(protocol, "recording", None),
                                              "directory", None) or "sessions"
        return Path(base).resolve()

    @property
    def exit_status(self) -> int:
        """:data:`EXIT_SESSION_FAULT` if a session of this console ended in a fault (seen
        ending, or stopped in FAULT by the quit), else 0."""
        faulted = self.session_faults or ended_in_fault(self.session_result)
        return EXIT_SESSION_FAULT if faulted else 0

    @property
    def mode_label(self) -> str:
        return "real time" if self.config.realtime else "lockstep (faster than real time)"
