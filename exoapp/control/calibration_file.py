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

__all__ = ["write_calibration"]


def write_calibration(path: str | Path, results: dict[str, Any], *, device=None,
                      backend: str = "") -> dict[str, Any]:
    """Merge ``{"stiction": StictionResult, ...}`` into the TOML file at ``path`` (created
    if missing); each section carries ``date`` (ISO 8601, UTC) and its fit quality."""
    p = Path(path)
    data: dict[str, Any] = {}
    if p.exists():
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise ConfigError(f"cannot read calibration file: {e}", file=str(p)) from e
    dev = resolve_device(device)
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
