"""Flags shared with a session's process that take no lock: the e-stop flag and a stop's
reason, read every control tick by the session process, and a batch's stop flag.

``multiprocessing.Event`` and a synchronized ``Array`` take a process-shared lock on every
read. A signal whose handler raises (SIGINT, SIGTERM and SIGHUP do, in the loop and in a
batch worker: :mod:`exoapp.control.signals`) can land between that lock's acquire and the
``with`` block that releases it; the lock then stays taken for good and the next
``set()`` or ``is_set()``, in any process, waits forever. A batch did hang that way on a
SIGHUP to its process group (the parent in ``stop.set()``, every worker in
``is_set()``). Here a flag is one shared byte (stored and loaded whole), and a reason is
written before its flag is set, so a reader that sees the flag reads the whole reason.
Made before the processes start and handed to them at their creation, as the locks were."""

from __future__ import annotations

import ctypes

__all__ = ["SharedFlag", "SharedText"]


class SharedFlag:
    """A lock-free boolean in shared memory (module doc); the ``multiprocessing.Event``
    calls a session uses: ``set``, ``clear``, ``is_set``."""

    __slots__ = ("_v",)

    def __init__(self, ctx) -> None:
        self._v = ctx.RawValue(ctypes.c_ubyte, 0)

    def set(self) -> None:
        self._v.value = 1

    def clear(self) -> None:
        self._v.value = 0

    def is_set(self) -> bool:
        return self._v.value != 0


class SharedText:
    """A short lock-free text (a stop's reason, at most ``size - 1`` bytes of UTF-8):
    ``value`` is b"" until :meth:`put` wrote one; the text is written before its flag."""

    __slots__ = ("_text", "_flag")

    def __init__(self, ctx, size: int = 256) -> None:
        self._text = ctx.RawArray(ctypes.c_char, size)
        self._flag = SharedFlag(ctx)

    def put(self, text: str) -> None:
        if self._flag.is_set():                 # the first reason stands
            return
        self._text.value = text.encode("utf-8", "replace")[:len(self._text) - 1]
        self._flag.set()

    @property
    def value(self) -> bytes:
        return self._text.value if self._flag.is_set() else b""
