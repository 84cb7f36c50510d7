"""What the console app uses of the rest of exoapp, behind plain functions (no textual):
the default session, calibration and report factories the app is built with (tests pass
fakes instead), and small helpers.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["prepare_multiprocessing", "last_reason", "default_session",
           "default_calibration", "default_report"]


def prepare_multiprocessing() -> None:
    """Start multiprocessing's resource tracker now, while ``sys.stderr`` is the real one:
    under a running Textual app it is a capture object whose ``fileno()`` is -1, and the
    tracker's spawn would fail ("bad value(s) in fds_to_keep")."""
    try:
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
    except Exception:
        pass


def last_reason(directory: str) -> str | None:
    """The last recorded transition and its reason (why the session ended where it did)."""
    try:
        from exoapp.session.samples import read_session

        evs = [e for e in read_session(directory).events if e.get("kind") == "transition"]
    except Exception:
        return None
    if not evs:
        return None
    e = evs[-1]
    return f"{e.get('trigger')}: {e.get('reason')}" if e.get("reason") else e.get("trigger")


def default_session(spec):
    from exoapp.tui.link import ConsoleSession

    return ConsoleSession(spec)


def default_calibration(kind, device, backend, options, seed):
    from exoapp.tui.calib_job import CalibrationJob

    return CalibrationJob(kind, device, backend, options, seed)


def default_report(directory: str) -> tuple[dict, str]:
    from exoapp.session.report import write_report

    out = Path(directory) / "report"
    return write_report(directory, out), str(out)
