"""The on-disk format of a recorded session, and its reader.

A session directory holds three files:

``manifest.json``
    JSON object, written when the recording opens (``"outcome": "running"``,
    ``"ended_cleanly": false``) and replaced atomically (temp file + ``os.replace``) when it
    closes. Keys: see :class:`exoapp.session.recorder.Recorder`.
``samples.bin``
    Append-only. A file header, then self-delimiting frames, all little-endian::

        file header : b"EXOSMPL1"  uint32 n   n bytes of UTF-8 JSON
                      {"format": "exoapp-samples", "version": 1, "dtype": "<f8",
                       "columns": [...]}
        frame       : b"EXFR"  uint32 payload_bytes  uint64 first_row  uint32 crc32
                      payload = rows x columns float64, row-major
        crc32       = zlib.crc32(uint64 first_row bytes + payload)

    ``first_row`` is the index of the frame's first row in the sequence of appended rows,
    so a reader detects a gap (rows dropped because the disk fell behind) as well as a
    torn or corrupt frame. Reading stops at the first frame that is incomplete or fails
    its CRC (a writer killed mid-write leaves at most one such frame, the last one);
    everything before it is returned and the bytes after it are counted in
    ``truncated_bytes``.
``events.jsonl``
    One JSON object per line: ``{"t_s": ..., "kind": ..., ...data}``. A torn last line is
    ignored; so are lines that are not a JSON object (counted in ``problems``).

A manifest or samples file that cannot be read at all (a directory in its place, no
permission, bad magic) is a :class:`~exoapp.errors.ConfigError` naming the file. What can
be read past damage (a torn tail, dropped rows, garbage event lines, an unclean end) is
returned, and each kind of damage is described in ``SessionData.problems``; the commands
print :meth:`SessionData.warning_line` on stderr.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exoapp.errors import ConfigError, InputError

__all__ = ["SessionData", "read_session", "is_session_dir", "FILE_MAGIC", "FRAME_MAGIC",
           "FRAME_HEADER", "file_header", "frame_header", "SAMPLES_FILE", "EVENTS_FILE",
           "MANIFEST_FILE"]

SAMPLES_FILE = "samples.bin"
EVENTS_FILE = "events.jsonl"
MANIFEST_FILE = "manifest.json"
FILE_MAGIC = b"EXOSMPL1"
FRAME_MAGIC = b"EXFR"
FRAME_HEADER = struct.Struct("<4sIQI")     # magic, payload bytes, first row, crc32
_FIRST_ROW = struct.Struct("<Q")
_U32 = struct.Struct("<I")


def file_header(columns) -> bytes:
    meta = json.dumps({"format": "exoapp-samples", "version": 1, "dtype": "<f8",
                       "columns": list(columns)}).encode()
    return FILE_MAGIC + _U32.pack(len(meta)) + meta


def frame_header(first_row: int, payload) -> bytes:
    """Header of a frame holding ``payload`` (a bytes-like block of float64 rows)."""
    crc = zlib.crc32(payload, zlib.crc32(_FIRST_ROW.pack(first_row)))
    return FRAME_HEADER.pack(FRAME_MAGIC, len(payload), first_row, crc)


@dataclass
class SessionData:
    """A recorded session as read back from its directory.

    ``data`` has one row per recorded tick and one column per name in ``columns``.
    ``complete`` is true only if the recorder closed cleanly and nothing is missing
    (no torn frame, no dropped rows). ``truncated_bytes`` counts the bytes of a torn or
    corrupt tail of ``samples.bin`` that were ignored; ``missing_rows`` the rows the
    recorder dropped (gaps between frames) or that were not read. ``problems`` lists, one
    short phrase each, what was wrong with the directory as read (an unclean end, a torn
    tail, missing rows, skipped event lines); empty for an intact, cleanly closed session.
    """

    directory: Path
    manifest: dict
    columns: tuple[str, ...]
    data: np.ndarray
    events: list[dict] = field(default_factory=list)
    complete: bool = False
    truncated_bytes: int = 0
    missing_rows: int = 0
    problems: list[str] = field(default_factory=list)

    def warning_line(self) -> str | None:
        """One line for stderr saying what was wrong with this session, or None."""
        if not self.problems:
            return None
        return f"session {self.directory}: " + "; ".join(self.problems)

    @property
    def name(self) -> str:
        return self.directory.name

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def has_column(self, name: str) -> bool:
        return name in self.columns

    def index(self, name: str) -> int:
        try:
            return self.columns.index(name)
        except ValueError:
            raise InputError(f"session {self.directory}: no column '{name}' (columns: "
                             f"{', '.join(self.columns)})") from None

    def column(self, name: str) -> np.ndarray:
        """The column ``name`` (a view, float64)."""
        return self.data[:, self.index(name)]

    def names_with_prefix(self, prefix: str) -> list[str]:
        """The suffixes of the columns starting with ``prefix``, in column order
        (``names_with_prefix("f_pred_")`` -> the muscles with predicted forces)."""
        return [c[len(prefix):] for c in self.columns if c.startswith(prefix)]


def is_session_dir(path) -> bool:
    """A directory holding a manifest.json or a samples.bin (even a damaged one: reading
    it then says what is wrong, rather than the directory being skipped quietly)."""
    p = Path(path)
    return (p / MANIFEST_FILE).exists() or (p / SAMPLES_FILE).exists()


def read_session(directory) -> SessionData:
    """Read a session directory (finished, aborted, killed or still being written)."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"session '{d}': " + ("a file, not a session directory"
                                               if d.exists() else "no such directory"))
    if not is_session_dir(d):
        raise InputError(f"'{d}' is not a session directory (no {MANIFEST_FILE} or "
                         f"{SAMPLES_FILE})")
    problems: list[str] = []
    mp = d / MANIFEST_FILE
    manifest = _read_manifest(mp)
    if not mp.exists():
        problems.append(f"no {MANIFEST_FILE}")
    elif manifest.get("ended_cleanly") is not True:
        outcome = manifest.get("outcome")
        problems.append("did not end cleanly" + (f" (outcome '{outcome}': killed, or "
                                                 "still recording)"
                                                 if outcome == "running" else ""))
    problems += _manifest_problems(manifest)
    columns: tuple[str, ...] = tuple(manifest.get("columns", ()))
    data = np.empty((0, len(columns)))
    truncated = missing = 0
    sp = d / SAMPLES_FILE
    if sp.exists():
        columns, data, truncated, missing = _read_samples(sp, columns)
    else:
        problems.append(f"no {SAMPLES_FILE}")
    appended = manifest.get("rows_appended")
    if isinstance(appended, int) and appended > data.shape[0] + missing:
        missing = appended - data.shape[0]
    if truncated:
        problems.append(f"{SAMPLES_FILE} torn or corrupt after row {data.shape[0]} "
                        f"({truncated} bytes ignored; the rows before it are used)")
    if missing:
        problems.append(f"{missing} rows missing")
    elif manifest.get("data_complete", True) is not True:
        problems.append("the recorder lost data (manifest data_complete false)")
    ep = d / EVENTS_FILE
    events, skipped, first_bad, torn_line = _read_events(ep)
    no_events = not ep.exists()     # the recorder makes it with the samples file
    if no_events:
        problems.append(f"no {EVENTS_FILE} (state transitions, repetitions and faults "
                        f"unknown)")
    if skipped:
        problems.append(f"{EVENTS_FILE}: {skipped} unreadable line"
                        f"{'s' if skipped > 1 else ''} skipped (first: line {first_bad})")
    if torn_line:
        problems.append(f"{EVENTS_FILE}: torn last line ignored")
    complete = (manifest.get("ended_cleanly") is True and truncated == 0 and missing == 0
                and manifest.get("data_complete", True) is True and not no_events)
    return SessionData(d, manifest, columns, data, events, complete, truncated, missing,
                       problems)


def _manifest_problems(m: dict) -> list[str]:
    """The manifest keys the report reads that are there but malformed (each would be
    ignored: the sets' profiles and modes unknown, the t-tests chosen by position)."""
    out = []
    sets = m.get("sets")
    if sets is not None and not (isinstance(sets, list) and all(
            isinstance(e, dict) and isinstance(e.get("index"), int) for e in sets)):
        out.append(f"{MANIFEST_FILE}: key 'sets' is not a list of sets with an 'index' "
                   f"({_short(sets)}): the sets' profiles and modes are unknown")
    for key in ("protocol", "subject"):
        v = m.get(key)
        if v is not None and not isinstance(v, dict):
            out.append(f"{MANIFEST_FILE}: key '{key}' is not a table ({_short(v)}): ignored")
    return out


def _short(v) -> str:
    text = json.dumps(v) if not isinstance(v, str) else repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _not_a_file(path: Path) -> None:
    """A session file that exists but is not a regular file (a directory in its place)."""
    if not path.is_file():
        what = "a directory" if path.is_dir() else "not a regular file"
        raise ConfigError(f"{what}, not a readable session file (damaged session "
                          "directory?)", file=str(path))


def _read_manifest(path: Path) -> dict:
    if not path.exists():
        return {}
    _not_a_file(path)
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"unreadable session manifest: {e.strerror or e}",
                          file=str(path)) from e
    except ValueError as e:
        raise ConfigError(f"unreadable session manifest: {e}", file=str(path)) from e
    if not isinstance(m, dict):
        raise ConfigError("session manifest is not a JSON object", file=str(path))
    return m


def _read_samples(path: Path, columns: tuple[str, ...]):
    _not_a_file(path)
    try:
        buf = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"unreadable samples file: {e.strerror or e}",
                          file=str(path)) from e
    n = len(buf)
    if n < len(FILE_MAGIC) + 4 or buf[:len(FILE_MAGIC)] != FILE_MAGIC:
        if n < len(FILE_MAGIC) + 4 and FILE_MAGIC.startswith(buf[:len(FILE_MAGIC)]):
            return columns, np.empty((0, len(columns))), n, 0   # torn at creation
        raise ConfigError("not an exoapp samples file (bad magic)", file=str(path))
    (mlen,) = _U32.unpack_from(buf, len(FILE_MAGIC))
    pos = len(FILE_MAGIC) + 4 + mlen
    if pos > n:
        return columns, np.empty((0, len(columns))), n, 0
    try:
        meta = json.loads(buf[len(FILE_MAGIC) + 4:pos])
        columns = tuple(meta["columns"])
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"bad samples file header: {e}", file=str(path)) from e
    ncol = len(columns)
    rowbytes = 8 * ncol
    chunks, expected, missing = [], 0, 0
    hs = FRAME_HEADER.size
    while pos < n:
        if n - pos < hs:
            break
        magic, plen, first, crc = FRAME_HEADER.unpack_from(buf, pos)
        if magic != FRAME_MAGIC or rowbytes == 0 or plen % rowbytes or pos + hs + plen > n:
            break
        payload = memoryview(buf)[pos + hs:pos + hs + plen]
        if zlib.crc32(payload, zlib.crc32(_FIRST_ROW.pack(first))) != crc:
            break
        if first < expected:     # overlapping frame: cannot happen with our writer
            break
        missing += first - expected
        chunks.append(payload)
        expected = first + plen // rowbytes
        pos += hs + plen
    truncated = n - pos
    if chunks:
        data = np.frombuffer(b"".join(chunks), dtype="<f8").reshape(-1, ncol).copy()
    else:
        data = np.empty((0, ncol))
    return columns, data, truncated, missing


def _read_events(path: Path):
    """(events, lines skipped, number of the first skipped line, torn last line?)."""
    if not path.exists():
        return [], 0, None, False
    _not_a_file(path)
    events, skipped, first_bad, torn = [], 0, None, False
    try:
        with open(path, "rb") as f:
            for lineno, line in enumerate(f, 1):
                if not line.endswith(b"\n"):
                    torn = True     # torn last line (a killed writer)
                    break
                try:
                    ev = json.loads(line)
                except ValueError:
                    ev = None
                if isinstance(ev, dict):
                    events.append(ev)
                elif line.strip():
                    skipped += 1
                    first_bad = first_bad or lineno
    except OSError as e:
        raise ConfigError(f"unreadable events file: {e.strerror or e}",
                          file=str(path)) from e
    return events, skipped, first_bad, torn
