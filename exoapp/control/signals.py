"""Signals while the valves may be commanded: SIGINT raises KeyboardInterrupt and
SIGTERM/SIGHUP :class:`LoopTerminated`, so every way out - the control loop's, or
:func:`actuating`'s for code that commands the valves outside the loop - passes through
code that vents; on that way out the signals are held (ignored) so nothing interrupts the
venting, then the previous handlers come back (docs/realtime.md)."""

from __future__ import annotations

import contextlib
import signal

__all__ = ["LoopTerminated", "install_stop_signals", "hold_signals", "restore_signals",
           "actuating"]


class LoopTerminated(BaseException):
    """Raised inside the loop by the SIGTERM/SIGHUP handler (like KeyboardInterrupt for
    SIGINT)."""


def install_stop_signals() -> dict | None:
    """From now on SIGINT raises KeyboardInterrupt and SIGTERM/SIGHUP
    :class:`LoopTerminated` (in the main thread; elsewhere nothing changes and None is
    returned); returns the previous handlers for :func:`restore_signals`."""
    def on_term(signum, frame):
        raise LoopTerminated(signum)
    try:
        old = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
               signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
        if hasattr(signal, "SIGHUP"):      # the terminal went away: not a kill -9
            old[signal.SIGHUP] = signal.signal(signal.SIGHUP, on_term)
        return old
    except ValueError:  # not in the main thread
        return None


def hold_signals(old_handlers: dict | None) -> None:
    """Ignore the signals :func:`install_stop_signals` took, for a way out that no signal
    may interrupt (venting)."""
    if old_handlers is not None:
        for sig in old_handlers:
            signal.signal(sig, signal.SIG_IGN)


def restore_signals(old_handlers: dict | None) -> None:
    if old_handlers is not None:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)


@contextlib.contextmanager
def actuating(backend):
    """Activate ``backend`` for the body, for code that commands the valves outside the
    control loop (``hw check --move``): SIGINT/SIGTERM/SIGHUP raise inside the body (as in
    the loop), and every way out - the end, an exception, a signal - writes the safe
    command and deactivates, with those signals held meanwhile."""
    old = install_stop_signals()
    try:
        backend.activate()
        yield backend
    finally:
        hold_signals(old)
        try:
            backend.write_safe()
        finally:
            try:
                backend.deactivate()
            finally:
                restore_signals(old)
