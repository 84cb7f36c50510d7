"""Signals while the valves may be commanded: SIGINT raises KeyboardInterrupt and
SIGTERM/SIGHUP :class:`LoopTerminated`, so every way out - the control loop's, or
:func:`actuating`'s for code that commands the valves outside the loop - passes through
code that vents; on that way out the signals are held (ignored) so nothing interrupts the
venting, then the previous handlers come back (docs/realtime.md).

The handlers raise *once*: a second signal (a double Ctrl-C, SIGHUP then SIGTERM as a
terminal closes) that lands while the first one's way out runs - before the hold takes
effect - is noted, not raised, so it cannot break out of the venting. And the way out
itself (:func:`vent_and_restore`) is run again by its caller if a first signal lands in it
before the hold: with the handlers spent, the second run cannot be interrupted."""

from __future__ import annotations

import contextlib
import signal

__all__ = ["LoopTerminated", "install_stop_signals", "hold_signals", "restore_signals",
           "vent_and_restore", "signal_number", "raise_for_signal", "actuating",
           "pending_signal", "plugin_failure"]

#: the signal the handlers last installed have raised for (empty: none yet)
_raised: list[int] = []


class LoopTerminated(BaseException):
    """Raised inside the loop by the SIGTERM/SIGHUP handler (like KeyboardInterrupt for
    SIGINT)."""


def install_stop_signals() -> dict | None:
    """From now on the first SIGINT raises KeyboardInterrupt and the first SIGTERM/SIGHUP
    :class:`LoopTerminated`, later ones nothing (module doc) (in the main thread;
    elsewhere nothing changes and None is returned); returns the previous handlers for
    :func:`restore_signals`."""
    global _raised
    raised: list[int] = []

    def on_term(signum, frame):
        if not raised:
            raised.append(signum)
            raise LoopTerminated(signum)

    def on_int(signum, frame):
        if not raised:
            raised.append(signum)
            raise KeyboardInterrupt
    try:
        old = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
               signal.SIGINT: signal.signal(signal.SIGINT, on_int)}
        if hasattr(signal, "SIGHUP"):      # the terminal went away: not a kill -9
            old[signal.SIGHUP] = signal.signal(signal.SIGHUP, on_term)
        _raised = raised
        return old
    except ValueError:  # not in the main thread
        return None


def pending_signal() -> int | None:
    """The signal the handlers of the last :func:`install_stop_signals` raised for, if one
    did: what tells a real signal's KeyboardInterrupt from one a plugin raised, and finds
    a signal whose exception a plugin caught (the control loop's)."""
    return _raised[0] if _raised else None


def plugin_failure(e: BaseException, signals_owned: bool = True) -> BaseException:
    """``e``, raised by a plugin called in the loop (any exception: KeyboardInterrupt,
    SystemExit and the like too), as the fault to latch - unless a signal arrived (its
    exception, or whatever a plugin made of it) to a loop that installed the handlers
    (``signals_owned``): then the signal's exception is raised, and the loop stops as
    for any signal."""
    sig = pending_signal() if signals_owned else None
    if sig is None:
        return e
    if isinstance(e, (KeyboardInterrupt, LoopTerminated)):
        raise e
    raise_for_signal(sig)
    raise AssertionError("unreachable")   # pragma: no cover


def hold_signals(old_handlers: dict | None) -> None:
    """Ignore the signals :func:`install_stop_signals` took, for a way out that no signal
    may interrupt (venting)."""
    if old_handlers is not None:
        for sig in old_handlers:
            signal.signal(sig, signal.SIG_IGN)


def restore_signals(old_handlers: dict | None) -> None:
    global _raised
    if old_handlers is not None:
        for sig, h in old_handlers.items():
            signal.signal(sig, h)
        _raised = []          # what those handlers raised for is over with them


def vent_and_restore(old_handlers: dict | None, vent) -> None:
    """The way out: hold the signals, ``vent()``, restore the handlers. A caller runs it
    in a ``try`` of its own and, when a (first) signal interrupted it before the hold
    (its handler runs as a called function starts), runs it again - the handlers are
    spent then - and lets that signal go on (module doc)."""
    hold_signals(old_handlers)
    try:
        vent()
    finally:
        restore_signals(old_handlers)


def signal_number(e: BaseException) -> int:
    """The signal a KeyboardInterrupt (SIGINT, unless it names another in ``signum``, as
    a batch's does) or :class:`LoopTerminated` stands for."""
    if isinstance(e, LoopTerminated) and e.args:
        return int(e.args[0])
    signum = getattr(e, "signum", None)
    return int(signum) if isinstance(signum, int) else int(signal.SIGINT)


def raise_for_signal(signum: int):
    """Raise what the handlers raise for ``signum`` (a command that ran a loop to its
    vented end, then lets the signal go on: the CLI's exit 130 / 128 + N)."""
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise LoopTerminated(signum)


@contextlib.contextmanager
def actuating(backend):
    """Activate ``backend`` for the body, for code that commands the valves outside the
    control loop (``hw check --move``): SIGINT/SIGTERM/SIGHUP raise inside the body (as in
    the loop), and every way out - the end, an exception, a signal - writes the safe
    command and deactivates, with those signals held meanwhile."""
    old = install_stop_signals()

    def vent():
        try:
            backend.write_safe()
        finally:
            backend.deactivate()
    try:
        backend.activate()
        yield backend
    finally:
        try:                        # the retry in this frame (vent_and_restore's doc)
            vent_and_restore(old, vent)
        except (KeyboardInterrupt, LoopTerminated):
            vent_and_restore(old, vent)
            raise
