"""Messages of the operator console (Textual). Workers and the telemetry poller only post
these; screens react to them. :class:`Telemetry` replaces a stale one still queued, so a
busy screen skips frames instead of falling behind. None of them bubble: the app forwards
some to the session screen, and a bubbling copy would come back to the app."""

from __future__ import annotations

from typing import Any

from textual.message import Message

__all__ = ["Telemetry", "SessionEvent", "SessionStarted", "SessionEnded", "ProtocolChecked",
           "CalibrationDone", "CalibrationWritten", "ReportReady", "EstopRaised",
           "Stopped"]


class Telemetry(Message, bubble=False):
    """New telemetry rows are in the app's :class:`~exoapp.tui.view.TelemetryView`."""

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, Telemetry)


class SessionEvent(Message, bubble=False):
    """A state transition, a fault, a refused trigger or the end, reported by the
    session process."""

    def __init__(self, event: dict) -> None:
        super().__init__()
        self.event = event


class SessionStarted(Message, bubble=False):
    """The session process was started (or failed to: ``error``)."""

    def __init__(self, error: str | None = None) -> None:
        super().__init__()
        self.error = error


class SessionEnded(Message, bubble=False):
    """The session process has ended; ``result`` as sent by the child."""

    def __init__(self, result: dict) -> None:
        super().__init__()
        self.result = result


class ProtocolChecked(Message, bubble=False):
    """The set-up screen's validation: the protocol, or the error and its field."""

    def __init__(self, protocol: Any = None, error: str | None = None,
                 field: str | None = None) -> None:
        super().__init__()
        self.protocol, self.error, self.field = protocol, error, field


class CalibrationDone(Message, bubble=False):
    """A calibration routine finished: ``outcome`` has ``result`` or ``error``."""

    def __init__(self, kind: str, outcome: dict) -> None:
        super().__init__()
        self.kind, self.outcome = kind, outcome


class ReportReady(Message, bubble=False):
    """The report of the ended session (``summary`` or ``error``)."""

    def __init__(self, summary: dict | None, report_dir: str | None,
                 error: str | None = None) -> None:
        super().__init__()
        self.summary, self.report_dir, self.error = summary, report_dir, error


class EstopRaised(Message, bubble=False):
    """The operator pressed the emergency stop (``what`` was stopped)."""

    def __init__(self, what: str) -> None:
        super().__init__()
        self.what = what


class Stopped(Message, bubble=False):
    """A clean stop requested for quitting has finished."""


class CalibrationWritten(Message, bubble=False):
    """The calibration file was written (or ``error``); ``then`` what to do next."""

    def __init__(self, path: str, error: str | None, then: str | None = None) -> None:
        super().__init__()
        self.path, self.error, self.then = path, error, then
