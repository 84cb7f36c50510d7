"""A strict reader of TOML tables for configuration files: typed values, no unknown keys.

Every failure is a one-line :class:`~exoapp.errors.ConfigError` naming the file, the dotted
key and the offending value. An unknown key whose name carries a different unit than an
allowed one (``rest_min`` for ``rest_s``, ``range_deg`` for ``range_rad``,
``threshold_pct_mvc`` for ``threshold_frac_mvc``) is reported with the key to use instead.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Iterable

from exoapp.errors import ConfigError

__all__ = ["Reader", "REQUIRED", "UNIT_SUFFIXES", "did_you_mean"]

#: pass as ``default`` to make a key required
REQUIRED: Any = object()

#: unit suffixes recognised in key names, longest first; the value says what to use
UNIT_SUFFIXES: dict[str, str] = {
    "_frac_mvc": "a fraction of MVC, 0..1", "_pct_mvc": "percent of MVC",
    "_rad_s": "rad/s", "_deg_s": "deg/s", "_rpm": "rev/min", "_kHz": "kHz", "_Hz": "Hz",
    "_rad": "rad", "_deg": "deg", "_ms": "ms", "_min": "min", "_s": "s", "_kN": "kN",
    "_lbf": "lbf", "_N": "N", "_bar": "bar", "_psi": "psi", "_kPa": "kPa", "_Pa": "Pa",
}
_HINTS = {
    ("_pct_mvc", "_frac_mvc"): "exoapp takes the EMG threshold as a fraction of MVC: "
                               "10 % is 0.10",
    ("_deg", "_rad"): "give radians (deg x pi/180)",
    ("_deg_s", "_rad_s"): "give rad/s (deg/s x pi/180; 45 deg/s = 0.785 rad/s)",
    ("_ms", "_s"): "give seconds", ("_min", "_s"): "give seconds (1 min = 60 s)",
    ("_kHz", "_Hz"): "give Hz", ("_kN", "_N"): "give N", ("_lbf", "_N"): "give N",
    ("_bar", "_Pa"): "give Pa, absolute (1 bar = 1e5 Pa)", ("_psi", "_Pa"): "give Pa",
    ("_kPa", "_Pa"): "give Pa",
}


def did_you_mean(value: str, allowed: Iterable[str]) -> str:
    """``"did you mean 'x'? "`` for a near miss of one of ``allowed`` (another case, stray
    spaces, a typo), else ``""``. Names are matched exactly; this only helps the message."""
    allowed = tuple(allowed)
    hit = {a.casefold(): a for a in allowed}.get(value.strip().casefold())
    if hit is None:
        close = difflib.get_close_matches(value, allowed, 1)
        hit = close[0] if close else None
    return f"did you mean '{hit}'? " if hit else ""


def _split_unit(key: str) -> tuple[str, str]:
    for suffix in UNIT_SUFFIXES:
        if key.endswith(suffix) and len(key) > len(suffix):
            return key[: -len(suffix)], suffix
    return key, ""


class Reader:
    """Typed access to a TOML-shaped dict; ``source`` names the file in errors."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str | None, message: str, value: object = None) -> ConfigError:
        shown = "" if value is None else f" (value {value!r})"
        return ConfigError(f"{message}{shown}", file=self.source, key=key, value=value)

    def nested(self, key: str, error: Exception, value: object) -> ConfigError:
        """The file or plugin ``value`` named at ``key`` is itself bad: its own error,
        which names its file, key and value, after this file's key (``value`` is shown
        only if that error does not already name it)."""
        text = str(error)
        shown = "" if value is None or str(value) in text else f" ({value!r})"
        return ConfigError(f"{text}{shown}", file=self.source, key=key, value=value)

    @staticmethod
    def join(prefix: str, key: str) -> str:
        return f"{prefix}.{key}" if prefix else key

    def no_unknown(self, table: dict, allowed: Iterable[str], prefix: str = "") -> None:
        allowed = tuple(allowed)
        for k, v in table.items():
            if k in allowed:
                continue
            stem, unit = _split_unit(k)
            for a in allowed:
                a_stem, a_unit = _split_unit(a)
                if unit and a_unit and stem == a_stem and unit != a_unit:
                    hint = _HINTS.get((unit, a_unit), f"give {UNIT_SUFFIXES[a_unit]}")
                    raise self.fail(self.join(prefix, k), f"wrong unit: the key says "
                                    f"{UNIT_SUFFIXES[unit]}; use '{a}' ({hint})", v)
            if not allowed:
                raise self.fail(self.join(prefix, k), "unknown key (none is allowed here)", v)
            raise self.fail(self.join(prefix, k), f"unknown key ({did_you_mean(k, allowed)}"
                            f"allowed: {', '.join(allowed)})", v)

    def table(self, data: dict, key: str, prefix: str = "", *, required: bool = False,
              allowed: Iterable[str] | None = None) -> dict:
        full = self.join(prefix, key)
        if key not in data:
            if required:
                raise self.fail(full, "missing table")
            return {}
        t = data[key]
        if not isinstance(t, dict):
            raise self.fail(full, "must be a table", t)
        if allowed is not None:
            self.no_unknown(t, allowed, full)
        return t

    def _get(self, data: dict, key: str, prefix: str, default: Any) -> tuple[str, Any, bool]:
        full = self.join(prefix, key)
        if key not in data:
            if default is REQUIRED:
                raise self.fail(full, "missing key")
            return full, default, False
        return full, data[key], True

    def string(self, data: dict, key: str, prefix: str = "", default: Any = None, *,
               choices: Iterable[str] | None = None) -> Any:
        full, v, given = self._get(data, key, prefix, default)
        if not given:
            return v
        if not isinstance(v, str) or not v.strip():
            raise self.fail(full, "must be a non-empty string", v)
        if choices is not None and v not in (choices := tuple(choices)):
            hint = did_you_mean(v, choices)
            raise self.fail(full, f"must be one of {', '.join(map(repr, choices))}"
                            f"{'; ' + hint.strip() if hint else ''}", v)
        return v

    def boolean(self, data: dict, key: str, prefix: str = "", default: Any = None) -> Any:
        full, v, given = self._get(data, key, prefix, default)
        if given and not isinstance(v, bool):
            raise self.fail(full, "must be true or false", v)
        return v

    def number(self, data: dict, key: str, prefix: str = "", default: Any = None, *,
               lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               unit: str = "", hint_hi: str = "") -> Any:
        """A finite float within [lo, hi] (``lo_open``: > lo); ``hint_hi`` is appended
        when the value is above ``hi`` (e.g. "looks like deg/s")."""
        full, v, given = self._get(data, key, prefix, default)
        if not given:
            return v
        u = f" {unit}" if unit else ""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(full, f"must be a number{' in ' + unit if unit else ''}", v)
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(full, "must be finite", v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.fail(full, f"must be {'>' if lo_open else '>='} {lo:g}{u}", v)
        if hi is not None and v > hi:
            raise self.fail(full, f"must be <= {hi:g}{u}{'; ' + hint_hi if hint_hi else ''}",
                            v)
        return v

    def integer(self, data: dict, key: str, prefix: str = "", default: Any = None, *,
                lo: int | None = None, hi: int | None = None) -> Any:
        full, v, given = self._get(data, key, prefix, default)
        if not given:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(full, "must be an integer", v)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(full, f"must be an integer in [{lo}, {hi}]", v)
        return v

    def pair(self, data: dict, key: str, prefix: str = "", default: Any = None, *,
             unit: str = "") -> Any:
        """``[low, high]`` of finite numbers with low < high."""
        full, v, given = self._get(data, key, prefix, default)
        if not given:
            return v
        if not isinstance(v, list) or len(v) != 2 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
                for x in v):
            raise self.fail(full, f"must be [low, high] (two finite numbers, {unit})", v)
        lo, hi = float(v[0]), float(v[1])
        if not lo < hi:
            raise self.fail(full, "low must be below high", v)
        return lo, hi

    def strings(self, data: dict, key: str, prefix: str = "", default: Any = None) -> Any:
        full, v, given = self._get(data, key, prefix, default)
        if not given:
            return v
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
            raise self.fail(full, "must be a list of non-empty strings", v)
        return tuple(v)
