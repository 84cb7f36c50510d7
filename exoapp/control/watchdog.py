"""The control loop's watchdog (real time only, ``LoopConfig.watchdog_s``): a thread that
vents and latches ``watchdog`` when no tick completed for ``watchdog_s``, e.g. a plugin
stuck in an endless loop; still stuck :data:`STALL_INTERRUPT_S` later, it raises
:class:`TickStalled` into the loop's thread, so the tick ends (the plugin's failure) and
the session with its fault instead of hanging (docs/realtime.md)."""

from __future__ import annotations

import ctypes
import threading
import time

from exoapp.errors import ExoError

__all__ = ["STALL_INTERRUPT_S", "TickStalled", "start_watchdog"]

#: how long a tick may stay stuck after the watchdog vented before it is interrupted
STALL_INTERRUPT_S = 2.0


class TickStalled(BaseException):
    """Raised into the loop's thread by the watchdog when a tick stays stuck after the
    vent (a plugin in an endless loop): the plugin's failure, so the tick ends and the
    session with its watchdog fault."""


def _raise_in_thread(thread_id: int, exc: type[BaseException]) -> None:
    """Raise ``exc`` in the thread ``thread_id`` at its next Python instruction (CPython's
    PyThreadState_SetAsyncExc; a thread stuck in C code gets it when it returns)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id),
                                               ctypes.py_object(exc))


def start_watchdog(loop) -> tuple[threading.Thread, threading.Event]:
    """Watch ``loop`` (a :class:`~exoapp.control.loop.ControlLoop`, its thread the caller's):
    (the thread, the event that stops it)."""
    stop = threading.Event()
    limit = loop.config.watchdog_s
    loop_thread = threading.get_ident()

    def watch() -> None:
        stalled_since = beat = None
        while not stop.is_set():
            time.sleep(limit / 4)
            late = loop._clock() - loop._beat
            if stop.is_set() or late <= limit:
                stalled_since = None
                continue
            if stalled_since is None:
                stalled_since, beat = loop._clock(), loop._beat
                loop.supervisor.trip("watchdog", f"no tick completed for {late * 1e3:.1f} ms")
                try:
                    loop.backend.write_safe()
                except ExoError:
                    pass
            elif loop._clock() - stalled_since > STALL_INTERRUPT_S and loop._beat == beat \
                    and not stop.is_set():
                # vented, and still the same stuck tick (a plugin's endless loop): break
                # it out, so the session ends in its fault instead of hanging; again every
                # STALL_INTERRUPT_S while it stays stuck (a plugin may swallow one)
                stalled_since = loop._clock()
                _raise_in_thread(loop_thread, TickStalled)
    th = threading.Thread(target=watch, name="exoapp-watchdog", daemon=True)
    th.start()
    return th, stop
