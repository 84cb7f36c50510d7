"""Hardware files: what the hardware backends (``nidaq``, ``can``) are wired to.

A hardware file is a TOML file beside the device file: the device file
(:mod:`exoapp.model.device`) says what the actuator *is*, the hardware file says how it is
*connected* (DAQ channel map with scales, or CAN bus and protocol mapping). Shipped files
live in ``exoapp/data/hardware/`` and are found by bare name (``"thesis_rig_nidaq"``,
``"exo_box_can"``); anything else is a path. Schemas: :mod:`exoapp.io.nidaq_config`,
:mod:`exoapp.io.can_protocol` and ``docs/hardware.md``.

Every validation failure raises :class:`~exoapp.errors.ConfigError` naming the file, the
dotted key and the value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from exoapp.errors import ConfigError

__all__ = ["HARDWARE_DIR", "CAN_DATA_DIR", "list_hardware", "resolve_hardware",
           "load_hardware", "Table", "LinearScale"]

HARDWARE_DIR = Path(__file__).resolve().parent.parent / "data" / "hardware"
CAN_DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "can"

_MISSING = object()


def list_hardware() -> list[str]:
    """Names of the shipped hardware files."""
    return sorted(p.stem for p in HARDWARE_DIR.glob("*.toml"))


def resolve_hardware(path: str | Path) -> Path:
    """A bare name without suffix that is not an existing file -> the shipped file."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.parent == Path("."):
        shipped = HARDWARE_DIR / f"{p.name}.toml"
        if shipped.exists():
            return shipped
    return p


def load_hardware(path: str | Path) -> "Table":
    """Read a hardware TOML file; the root :class:`Table` knows its file."""
    p = resolve_hardware(path)
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as e:
        raise ConfigError(f"hardware file not found (shipped: {', '.join(list_hardware())})",
                          file=str(p)) from e
    except OSError as e:
        raise ConfigError(f"cannot read hardware file: {e.strerror or e}", file=str(p)) from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"invalid TOML: {e}", file=str(p)) from e
    return Table(data, str(p))


class Table:
    """A TOML table with validated access; errors name file and dotted key."""

    def __init__(self, data: dict[str, Any], file: str | None, prefix: str = "") -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"must be a table, got {data!r}", file=file,
                              key=prefix.rstrip(".") or None, value=data)
        self.data = data
        self.file = file
        self.prefix = prefix

    @property
    def path(self) -> Path | None:
        return Path(self.file) if self.file else None

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def fail(self, k: str, why: str, value: object = None) -> ConfigError:
        return ConfigError(f"{why}, got {value!r}", file=self.file, key=self.key(k),
                           value=value)

    def __contains__(self, k: str) -> bool:
        return k in self.data

    def keys(self):
        return self.data.keys()

    def only(self, allowed) -> None:
        """Refuse unknown keys."""
        for k in self.data:
            if k not in allowed:
                raise ConfigError(f"unknown key (known: {', '.join(sorted(allowed))})",
                                  file=self.file, key=self.key(k), value=self.data[k])

    def table(self, k: str, required: bool = True) -> "Table":
        if k not in self.data:
            if required:
                raise ConfigError("missing table", file=self.file, key=self.key(k))
            return Table({}, self.file, f"{self.key(k)}.")
        return Table(self.data[k], self.file, f"{self.key(k)}.")

    def tables(self, k: str) -> list["Table"]:
        """An array of tables (``[[k]]``)."""
        v = self.data.get(k)
        if not isinstance(v, list) or not v:
            raise self.fail(k, "must be a non-empty array of tables", v)
        return [Table(item, self.file, f"{self.key(k)}[{i}].") for i, item in enumerate(v)]

    def get(self, k: str, default: Any = _MISSING) -> Any:
        if k not in self.data:
            if default is _MISSING:
                raise ConfigError("missing key", file=self.file, key=self.key(k))
            return default
        return self.data[k]

    def str(self, k: str, default: Any = _MISSING, choices=None) -> str:
        v = self.get(k, default)
        if not isinstance(v, str) or not v:
            raise self.fail(k, "must be a non-empty string", v)
        if choices is not None and v not in choices:
            raise self.fail(k, f"must be one of {', '.join(map(repr, choices))}", v)
        return v

    def bool(self, k: str, default: Any = _MISSING) -> bool:
        v = self.get(k, default)
        if not isinstance(v, bool):
            raise self.fail(k, "must be true or false", v)
        return v

    def float(self, k: str, default: Any = _MISSING, *, lo: float | None = None,
              lo_open: bool = False, hi: float | None = None, hint_hi: str = "") -> float:
        v = self.get(k, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(k, "must be a finite number", v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.fail(k, f"must be {'>' if lo_open else '>='} {lo}", v)
        if hi is not None and v > hi:
            raise self.fail(k, f"must be <= {hi}{'; ' + hint_hi if hint_hi else ''}", v)
        return float(v)

    def int(self, k: str, default: Any = _MISSING, *, lo: int | None = None) -> int:
        v = self.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(k, "must be an integer", v)
        if lo is not None and v < lo:
            raise self.fail(k, f"must be >= {lo}", v)
        return v


@dataclass(frozen=True)
class LinearScale:
    """``engineering = slope * raw + offset`` (raw: volts at a DAQ pin, or a DBC value).

    TOML forms (``key`` is the scale's key)::

        scale = { slope = 1.0e5, offset = 101325.0 }         # Pa per V, Pa
        scale = { points_V = [0.0, 10.0], points = [101325.0, 1101325.0] }  # two-point
    """

    slope: float = 1.0
    offset: float = 0.0

    def __call__(self, raw: float) -> float:
        return self.slope * raw + self.offset

    def inverse(self, value: float) -> float:
        return (value - self.offset) / self.slope

    @classmethod
    def from_table(cls, t: Table) -> "LinearScale":
        if "points_V" in t or "points" in t:
            t.only(("points_V", "points"))
            xs, ys = t.get("points_V"), t.get("points")
            for k, v in (("points_V", xs), ("points", ys)):
                if not (isinstance(v, list) and len(v) == 2 and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool)
                        and math.isfinite(x) for x in v)):
                    raise t.fail(k, "must be a list of two finite numbers", v)
            if xs[0] == xs[1]:
                raise t.fail("points_V", "the two points must differ", xs)
            slope = (ys[1] - ys[0]) / (xs[1] - xs[0])
            offset = ys[0] - slope * xs[0]
        else:
            t.only(("slope", "offset"))
            slope = t.float("slope", 1.0)
            offset = t.float("offset", 0.0)
        if slope == 0.0:
            raise t.fail("slope" if "slope" in t else "points", "gives a zero slope",
                         t.data)
        return cls(float(slope), float(offset))
