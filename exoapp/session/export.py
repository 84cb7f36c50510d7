"""Export a recorded session as CSV or as OpenSim storage (``.sto``) files.

CSV (:func:`export_csv`): one header line with the recorder's column names, then one line
per tick, comma separated, ``%.12g`` (integer codes print as integers, NaN as ``nan``).

OpenSim storage (:func:`export_sto`), the classic "version=1" ``Storage`` format that
OpenSim's ``Storage`` class and ``TimeSeriesTable`` / ``STOFileAdapter`` read::

    <name>
    version=1
    nRows=<rows>
    nColumns=<columns including time>
    inDegrees=no
    endheader
    time<TAB>col1<TAB>col2...
    0.000<TAB>...

``which="forces"``: one column per muscle, named by the muscle as in the model file (the
``f_pred_<muscle>`` columns, or ``f_true_<muscle>`` with ``source="true"``), in N, like
OpenSim's static-optimization force output. ``which="angles"``: ``hip_flexion``,
``knee_angle``, ``ankle_angle`` in rad (``inDegrees=no``). OpenSim's gait2392/gait2354
coordinates use exactly exoapp's (and the thesis') signs: hip flexion positive, knee 0 =
straight and flexion negative, ankle dorsiflexion positive; ``side="r"`` or ``"l"``
appends ``_r``/``_l`` so the file drives those models' coordinates directly (Rajagopal
2015 counts knee flexion positive: negate ``knee_angle`` there). The knee angle is the
estimated one (``knee_angle_rad``; ``source="true"``: the simulator's true angle); the
hip and ankle are held by the exoskeleton and come from ``hip_angle_rad`` /
``ankle_angle_rad`` columns when recorded, else from the manifest's ``"posture":
{"hip_rad", "ankle_rad"}``, else 0.

OpenSim requires strictly increasing times: rows whose time does not exceed every earlier
time are left out. OpenSim's legacy ``Storage`` parser reads ``NaN`` as 0 and then loses
rows, so by default rows with a NaN in an exported column are left out too
(``drop_nan=False`` keeps them; ``TimeSeriesTable`` reads them as NaN).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from pathlib import Path

import numpy as np

from exoapp.errors import InputError
from exoapp.session.codes import State
from exoapp.session.samples import SessionData, read_session

__all__ = ["CSV_NAME", "STO_NAMES", "export_csv", "export_sto", "into_directory",
           "sto_table", "track_mask"]

ANGLE_NAMES = ("hip_flexion", "knee_angle", "ankle_angle")
#: the file names an export into a directory writes
CSV_NAME = "samples.csv"
STO_NAMES = {"forces": "muscle_forces.sto", "angles": "angles.sto"}


def into_directory(path) -> bool:
    """Whether an output path names a directory to write into: it ends in a path
    separator (``newdir/``, made if missing) or is an existing directory."""
    text = os.fspath(path)
    return text.endswith(("/", os.sep)) or Path(text).is_dir()


def _target(out_path, name: str) -> Path:
    """``out_path``, or ``name`` inside it where it names a directory (made)."""
    if into_directory(out_path):
        d = Path(out_path)
        d.mkdir(parents=True, exist_ok=True)
        return d / name
    return Path(out_path)


def _session(session) -> SessionData:
    return session if isinstance(session, SessionData) else read_session(session)


@contextlib.contextmanager
def _atomic_text(out: Path):
    """A text file written beside ``out`` and moved onto it when complete: a failure
    (a full disk, an interrupt) leaves ``out`` as it was, never half written. Through a
    symbolic link, its target is the file replaced (mode kept); a pipe or a device
    (``/dev/stdout``) is written directly."""
    out = Path(out)
    if out.exists() and not out.is_file():        # a FIFO, a device: nothing to replace
        with open(out, "w", encoding="utf-8", newline="\n") as f:
            yield f
        return
    real = out.resolve() if out.is_symlink() else out
    tmp = real.with_name(f".{real.name}.{os.getpid()}.tmp")
    try:
        try:
            f = open(tmp, "w", encoding="utf-8", newline="\n")
        except OSError as e:      # named as the file asked for, not its temporary twin
            raise OSError(e.errno, e.strerror, str(out)) from e
        with f:
            yield f
        if real.exists():
            shutil.copymode(real, tmp)
        os.replace(tmp, real)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def export_csv(session_dir, out_path, *, track_only: bool = False) -> int:
    """Write every recorded column to ``out_path`` (CSV; a directory: :data:`CSV_NAME` in
    it, see :func:`into_directory`). Returns the number of rows."""
    s = _session(session_dir)
    data = s.data[track_mask(s)] if track_only else s.data
    out = _target(out_path, CSV_NAME)
    with _atomic_text(out) as f:
        f.write(",".join(s.columns) + "\n")
        if len(data):
            np.savetxt(f, data, fmt="%.12g", delimiter=",")
    return int(len(data))


def sto_table(session, which: str = "forces", *, source: str = "predicted",
              side: str | None = None, track_only: bool = False, drop_nan: bool = True):
    """(labels, time, values, n_left_out) of the ``.sto`` table (see the module doc)."""
    s = _session(session)
    if which not in ("forces", "angles"):
        raise InputError(f"which={which!r}: expected 'forces' or 'angles'")
    if source not in ("predicted", "true"):
        raise InputError(f"source={source!r}: expected 'predicted' or 'true'")
    if side not in (None, "r", "l"):
        raise InputError(f"side={side!r}: expected 'r', 'l' or none")
    n = len(s)
    if which == "forces":
        prefix = "f_pred_" if source == "predicted" else "f_true_"
        labels = s.names_with_prefix(prefix)
        if not labels:
            raise InputError(f"session {s.directory}: no '{prefix}<muscle>' columns")
        values = np.column_stack([s.column(prefix + m) for m in labels])
        if side:
            labels = [f"{m}_{side}" for m in labels]
    else:
        knee = s.column("knee_angle_rad" if source == "predicted" else "true_knee_angle_rad")
        posture = s.manifest.get("posture") or {}
        hip = _held(s, "hip_angle_rad", posture.get("hip_rad", 0.0), n)
        ankle = _held(s, "ankle_angle_rad", posture.get("ankle_rad", 0.0), n)
        values = np.column_stack([hip, knee, ankle]) if n else np.empty((0, 3))
        labels = [f"{a}_{side}" if side else a for a in ANGLE_NAMES]
    if source == "true" and n and np.all(np.isnan(values)):
        raise InputError(f"session {s.directory}: the 'true' values are all NaN (a "
                         "hardware session?); export source='predicted'")
    t = s.column("t_s")
    keep = track_mask(s) if track_only else np.ones(n, bool)
    keep &= np.isfinite(t)
    if drop_nan and n:
        keep &= ~np.isnan(values).any(axis=1)
    keep = _increasing(t, keep)
    return labels, t[keep], values[keep], int(n - keep.sum())


def export_sto(session_dir, out_path, which: str = "forces", *, source: str = "predicted",
               side: str | None = None, track_only: bool = False,
               drop_nan: bool = True, name: str | None = None) -> int:
    """Write an OpenSim storage file of muscle forces or joint angles; returns the rows.

    See the module doc for the format, names, signs and which rows are left out. A
    directory ``out_path`` (:func:`into_directory`) gets the :data:`STO_NAMES` file.
    """
    s = _session(session_dir)
    labels, t, values, _ = sto_table(s, which, source=source, side=side,
                                     track_only=track_only, drop_nan=drop_nan)
    title = name or f"exoapp_{s.name}_{'muscle_forces' if which == 'forces' else 'angles'}"
    out = _target(out_path, STO_NAMES.get(which, f"{which}.sto"))
    with _atomic_text(out) as f:
        f.write(f"{title}\nversion=1\nnRows={len(t)}\nnColumns={len(labels) + 1}\n"
                "inDegrees=no\nendheader\n")
        f.write("\t".join(["time"] + list(labels)) + "\n")
        if len(t):
            table = np.column_stack([t, values])
            np.savetxt(f, table, fmt="%.10g", delimiter="\t")
    return int(len(t))


def _held(s: SessionData, column: str, default, n: int) -> np.ndarray:
    if s.has_column(column):
        return s.column(column)
    try:
        v = float(default)
    except (TypeError, ValueError):
        raise InputError(f"session {s.directory}: manifest posture value {default!r} is "
                         "not a number") from None
    return np.full(n, v if math.isfinite(v) else 0.0)


def track_mask(s: SessionData) -> np.ndarray:
    """The rows recorded in state TRACK."""
    return s.column("state") == int(State.TRACK)


def _increasing(t: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``keep`` restricted to rows whose time exceeds that of every earlier kept row."""
    out = keep.copy()
    last = -math.inf
    idx = np.flatnonzero(keep)
    if idx.size and np.all(np.diff(t[idx]) > 0):
        return out                    # the usual case: already strictly increasing
    for i in idx:
        if t[i] > last:
            last = t[i]
        else:
            out[i] = False
    return out
