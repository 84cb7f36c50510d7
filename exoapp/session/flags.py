"""Flags shared with a session's process that take no lock: the e-stop flag and a stop's
reason, read every control tick by the session process, and a batch's stop flag.

``multiprocessing.Event`` and a synchronized ``Array`` take a process-shared lock on every
read. A signal whose handler raises (SIGINT, SIGTERM and SIGHUP do, in the loop and in a
batch worker: :mod:`exoapp.control.signals`) can land between that lock's acquire and the
``with`` block that releases it; the lock then stays taken for good and the next
``set()`` or ``is_set()``, in any process, waits forever. A batch did hang that way on a
SIGHUP to its process group (the parent in ``stop.set()``, every worker in
``is_set()``). Here a flag is one shared byte (stored and loaded whole). A reason is its
text followed by a 32-bit checksum of it, stored last (one aligned word, loaded whole); a
reader takes the text only when it matches the checksum it saw, so it never takes a torn
or half-visible text, whatever order another CPU's stores become visible in (no reliance
on x86's store order): until the whole text is visible the reason reads as not yet given,
and a later read (the loop asks every tick) sees it. One writer (the front end).
Made before the processes start and handed to them at their creation, as the locks were."""

from __future__ import annotations

import ctypes
import zlib

__all__ = ["SharedFlag", "SharedText"]


class SharedFlag:
    """A lock-free boolean in shared memory (module doc); the ``multiprocessing.Event``
    calls a session uses: ``set``, ``clear``, ``is_set``; ``set(n)`` stores a small
    number with it (1..255: a batch's stop says which signal stopped it), ``value``."""

    __slots__ = ("_v",)

    def __init__(self, ctx) -> None:
        self._v = ctx.RawValue(ctypes.c_ubyte, 0)

    def set(self, value: int = 1) -> None:
        self._v.value = value if 0 < value < 256 else 1

    @property
    def value(self) -> int:
        return self._v.value

    def clear(self) -> None:
        self._v.value = 0

    def is_set(self) -> bool:
        return self._v.value != 0


def _check(text: bytes) -> int:
    """The checksum word a reason carries: never 0 (0 is "no reason")."""
    return zlib.crc32(text) | 0x80000000


class SharedText:
    """A short lock-free text (a stop's reason, at most ``size - 1`` bytes of UTF-8):
    ``value`` is b"" until :meth:`put` wrote one and all of it is visible (module doc)."""

    __slots__ = ("_text", "_sum")

    def __init__(self, ctx, size: int = 256) -> None:
        self._text = ctx.RawArray(ctypes.c_char, size)
        self._sum = ctx.RawValue(ctypes.c_uint32, 0)

    def put(self, text: str) -> None:
        if self._sum.value:                     # the first reason stands
            return
        raw = text.encode("utf-8", "replace")[:len(self._text) - 1].split(b"\0", 1)[0]
        self._text.value = raw
        self._sum.value = _check(raw)

    @property
    def value(self) -> bytes:
        want = self._sum.value
        if not want:
            return b""
        raw = self._text.value
        return raw if _check(raw) == want else b""
