"""Helpers for ``manifest.json``: JSON-safe values, versions, atomic replacement."""

from __future__ import annotations

import json
import math
import os
import platform
import threading
from dataclasses import asdict, is_dataclass
from datetime import datetime, timezone
from enum import Enum
from pathlib import Path

import numpy as np

from exoapp import __version__

__all__ = ["jsonable", "versions", "iso_time", "write_json_atomic"]


def iso_time(t: float) -> str:
    """ISO 8601 UTC with milliseconds of a Unix time."""
    return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="milliseconds")


def versions() -> dict:
    from importlib import metadata

    out = {"exoapp": __version__, "numpy": np.__version__,
           "python": platform.python_version(), "platform": platform.platform()}
    try:
        out["scipy"] = metadata.version("scipy")
    except metadata.PackageNotFoundError:  # pragma: no cover
        out["scipy"] = None
    return out


def jsonable(obj):
    """A JSON-safe copy: numpy -> Python, non-finite floats -> None, enums -> name,
    dataclasses -> dict, anything else unknown -> str."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Enum):
        return obj.name
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(asdict(obj))
    return str(obj)


def write_json_atomic(path, obj) -> None:
    """Write ``obj`` to ``path`` via a temp file, fsync and ``os.replace`` (never torn),
    then fsync the directory (so the new name survives a power loss too)."""
    path = Path(path)
    # a temp file of this thread's own: two writers (the recorder's thread, stuck on the
    # disk, and its close()) never write into one file that one of them then renames
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_directory(path.parent)


def fsync_directory(directory) -> None:
    """fsync a directory: the names created or replaced in it are durable (POSIX; a
    platform that cannot open a directory skips it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
