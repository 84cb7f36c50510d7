"""Support for the TOML profile loader: key line numbers, error context, point tables.

tomllib returns no positions, so :class:`Locator` scans the text once for table headers
and ``key =`` lines to give every error message a line number.
"""

from __future__ import annotations

import bisect
import difflib
import math
import re
import tomllib
from typing import Iterable, Mapping

from exoapp.errors import ProfileError

__all__ = ["Locator", "Ctx", "PointTable", "toml_error"]


class Locator:
    """Line numbers of the keys of a TOML text (tomllib gives none)."""

    # linear-time patterns (no nested or overlapping quantifiers); long lines are skipped
    _HEADER = re.compile(r"^[ \t]*\[([^\[\]]*)\]")
    _KEY = re.compile(r"^[ \t]*([A-Za-z0-9_\-\"'.]+)[ \t]*=")
    _MAX_LINE = 2000

    def __init__(self, text: str):
        self.lines = text.splitlines()
        self.where: dict[str, int] = {}
        header: list[str] = []
        for i, line in enumerate(self.lines, 1):
            if len(line) > self._MAX_LINE:
                continue
            h = self._HEADER.match(line)
            if h:
                header = _split_key(h.group(1))
                self.where.setdefault(".".join(header), i)
                continue
            k = self._KEY.match(line)
            if k:
                self.where.setdefault(".".join(header + _split_key(k.group(1))), i)

    def line(self, key: str | None, inner_line: int | None = None) -> int | None:
        if not key:
            return None
        parts = key.split(".")
        while parts and ".".join(parts) not in self.where:
            parts.pop()
        if not parts:
            return None
        n = self.where[".".join(parts)]
        if inner_line:
            rest = self.lines[n - 1].split("=", 1)[-1].strip()
            if rest in ('"""', "'''"):
                n += 1  # TOML drops the newline right after an opening """
            n += inner_line - 1
        return n


def _split_key(k: str) -> list[str]:
    return [p.strip().strip("\"'") for p in k.split(".")]


class Ctx:
    def __init__(self, src: str, text: str):
        self.src = src
        self.loc = Locator(text)

    def fail(self, key: str | None, message: str, value: object = None,
             inner_line: int | None = None) -> ProfileError:
        line = self.loc.line(key, inner_line)
        file = f"{self.src}:{line}" if line else self.src
        err = ProfileError(message, file=file, key=key, value=value)
        err.line = line  # type: ignore[attr-defined]
        return err

    def unknown(self, table: Mapping, allowed: Iterable[str], prefix: str) -> None:
        allowed = tuple(allowed)
        for k in table:
            if k not in allowed:
                close = difflib.get_close_matches(k[:64], allowed, 1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                shown = k if len(k) <= 64 else k[:61] + "..."
                raise self.fail(prefix + shown, f"unknown key ({hint}allowed: "
                                f"{', '.join(allowed)})", table[k])

    def number(self, v, key: str, *, integer: bool = False, lo: float | None = None,
               hi: float | None = None) -> float:
        """A finite number (``integer``: an int) within [lo, hi] where given."""
        kind = "an integer" if integer else "a number"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                (integer and not isinstance(v, int)):
            raise self.fail(key, f"must be {kind}, got {v!r}", v)
        if not math.isfinite(v):
            raise self.fail(key, f"must be a finite number, got {v!r}", v)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            within = f"in [{lo:g}, {hi:g}]" if lo is not None and hi is not None else \
                f">= {lo:g}" if lo is not None else f"<= {hi:g}"
            raise self.fail(key, f"must be {kind} {within}, got {v!r}", v)
        return v if integer else float(v)

    def numbers(self, v, key: str, n: int | None = None) -> list[float]:
        if not isinstance(v, list) or (n is not None and len(v) != n):
            want = f"a list of {n} numbers" if n else "a list of numbers"
            raise self.fail(key, f"must be {want}, got {v!r}", v)
        return [self.number(x, key) for x in v]


class PointTable:
    """Force (N) interpolated over the knee angle (rad); constant beyond the ends."""

    def __init__(self, knee: list[float], force: list[float], method: str):
        self.knee, self.force, self.method = knee, force, method
        self._pchip = None
        if method == "pchip" and len(knee) > 2:
            from scipy.interpolate import PchipInterpolator
            self._pchip = PchipInterpolator(knee, force, extrapolate=False)

    def __call__(self, x: float) -> float:
        k, f = self.knee, self.force
        if x <= k[0]:
            return f[0]
        if x >= k[-1]:
            return f[-1]
        if self._pchip is not None:
            return float(self._pchip(x))
        i = bisect.bisect_right(k, x)
        t = (x - k[i - 1]) / (k[i] - k[i - 1])
        return f[i - 1] + t * (f[i] - f[i - 1])


def toml_error(e: tomllib.TOMLDecodeError, text: str, source: str) -> ProfileError:
    msg = str(e)
    m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
    if not m:
        return ProfileError(f"not valid TOML: {msg}", file=source)
    line, col = int(m.group(1)), int(m.group(2))
    lines = text.splitlines()
    near = lines[line - 1][col - 1:].split() if 0 < line <= len(lines) else []
    token = f", near '{near[0][:30]}'" if near else ""
    err = ProfileError(f"not valid TOML: {msg[:m.start()].strip()} (column {col}{token})",
                       file=f"{source}:{line}")
    err.line = line  # type: ignore[attr-defined]
    return err
