"""The device calibration file: :func:`write_calibration` merges the results of
:mod:`exoapp.control.calibration` into a TOML file (``[stiction]``, ``[viscous]``,
``[valve]``), each section with its date (ISO 8601, UTC) and fit quality. A protocol's
``calibration`` key reads it back (:mod:`exoapp.session._resolve`)."""

from __future__ import annotations

import datetime as _dt
import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import Any

import tomli_w

from exoapp.control.plant import resolve_device
from exoapp.errors import ConfigError

__all__ = ["write_calibration", "existing_calibration", "CALIBRATION_KEYS",
           "CALIBRATION_SECTIONS"]

#: the tables of a calibration file: a routine's results each, and the EMG's MVC level
#: (``[emg] mvc_V``, for hardware)
CALIBRATION_SECTIONS = ("stiction", "viscous", "valve", "emg")
#: every top-level key a calibration file may hold (``device``: what it was measured on)
CALIBRATION_KEYS = ("device", "backend", *CALIBRATION_SECTIONS)


def write_calibration(path: str | Path, results: dict[str, Any], *, device=None,
                      backend: str = "") -> dict[str, Any]:
    """Merge ``{"stiction": StictionResult, ...}`` into the TOML file at ``path`` (created
    if missing); each section carries ``date`` (ISO 8601, UTC) and its fit quality. An
    existing file must be a calibration file of the same device: anything else (a
    protocol, another device's calibration) is refused, not merged into."""
    p = Path(path)
    dev = resolve_device(device)
    data = existing_calibration(p, dev)
    data["device"] = dev.name
    if backend:
        data["backend"] = backend
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    for section, res in results.items():
        entry = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(res).items()}
        entry["date"] = now
        data[section] = entry
    try:
        p.write_text(tomli_w.dumps(data))
    except OSError as e:
        raise ConfigError(f"cannot write calibration file: {e.strerror or e}",
                          file=str(p)) from e
    return data


def existing_calibration(path: str | Path, device=None) -> dict[str, Any]:
    """What the calibration file at ``path`` holds ({} if there is none), refused if it is
    not a calibration file of ``device`` (a name, file or Device): the check
    :func:`write_calibration` makes, for a caller to make before it calibrates."""
    p = Path(path)
    dev = resolve_device(device)
    data: dict[str, Any] = {}
    if p.exists():
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"cannot read calibration file: {e}", file=str(p)) from e
        other = sorted(k for k in data if k not in CALIBRATION_KEYS)
        if other:
            raise ConfigError(f"not a calibration file (it has {', '.join(other)}; a "
                              f"calibration file holds {', '.join(CALIBRATION_KEYS)}): "
                              f"write to another file", file=str(p), key=other[0])
        if data.get("device", dev.name) != dev.name:
            raise ConfigError(f"this calibration file was measured on device "
                              f"'{data['device']}', not '{dev.name}': write to another "
                              f"file", file=str(p), key="device", value=data["device"])
    return data
