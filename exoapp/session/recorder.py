"""The session recorder: per-tick samples, events and a manifest, crash-safe, non-blocking.

The real-time loop calls :meth:`Recorder.append` once per tick and :meth:`Recorder.event`
on transitions, faults and alarms. Neither does I/O or raises, and neither waits in real
time (a lockstep run may wait for a writer that fell behind, ``wait_when_behind``): a row is
packed
into an in-memory block (a preallocated ``bytearray`` of ``block_rows`` rows,
:mod:`exoapp.session.rowblock`) and a background writer thread appends every committed
row to ``samples.bin`` as CRC-checked frames (see :mod:`exoapp.session.samples`), every
``flush_interval_s / 4`` and whenever a block fills. So a ``kill -9`` loses about a
quarter of the flush interval of rows, never more than the flush interval while the disk
keeps up. The loop stores a row, then publishes it by advancing the block's row counter;
the writer only reads rows below that counter (CPython's GIL orders the two). The loop
takes no lock except setting a ``threading.Event`` once per full block (uncontended).
Cost: about 2-5 us per row of 45 columns (``struct.pack_into``). A loop that never
sleeps shares the GIL with the writer in 5 ms slices (``sys.getswitchinterval``); a loop
that sleeps between ticks does not notice the writer.

Trouble on the disk never reaches the loop as an exception or a stall. The loop polls
:attr:`Recorder.alarm` (a string cause, or None) every tick and stops cleanly when it is
set. It is set when a write or fsync raises ``OSError`` (a full disk: ``ENOSPC``), when
one write has been in progress longer than ``stall_timeout_s`` (a slow or hung disk), when
more than ``max_pending_chunks`` full blocks wait to be written (the writer fell behind;
with ``wait_when_behind``, for lockstep runs that have no real time to keep, the loop
first waits for the writer, up to ``stall_timeout_s``),
and when the writer thread dies. Past ``4 * max_pending_chunks`` pending blocks the
recorder stops keeping rows (memory stays bounded) and counts them as dropped; the file
stays a prefix of what was appended, plus gaps the reader reports.

Column names used by the session engine (:data:`BASE_COLUMNS`, :func:`session_columns`,
...) live in :mod:`exoapp.session.columns` and are re-exported here.
"""

from __future__ import annotations

import collections
import errno
import json
import math
import os
import struct
import threading
import time
from pathlib import Path

import numpy as np

from exoapp.errors import InputError
from exoapp.session.columns import (BASE_COLUMNS, TIMING_COLUMNS, TRUE_KNEE_COLUMN,
                                    emg_columns, muscle_force_columns, session_columns)
from exoapp.session.manifest import (fsync_directory, iso_time, jsonable, versions,
                                     write_json_atomic)
from exoapp.session.rowblock import RowBlock, lenient_row
from exoapp.session.samples import (EVENTS_FILE, MANIFEST_FILE, SAMPLES_FILE, SessionData,
                                    file_header, frame_header, read_session)

__all__ = ["Recorder", "read_session", "SessionData", "BASE_COLUMNS", "TIMING_COLUMNS",
           "TRUE_KNEE_COLUMN", "muscle_force_columns", "emg_columns", "session_columns"]

_os_write = os.write        # module attribute so tests can simulate a full or slow disk
_os_fsync = os.fsync
_MAX_PENDING_EVENTS = 100_000


class Recorder:
    """Record one session into ``directory`` (created; must not hold a recording yet).

    ``manifest`` is merged into ``manifest.json`` (protocol as run, ``sets``, model /
    subject / device hashes, calibration, ``target_muscle``, ...). The recorder adds
    ``format``, ``columns``, ``started_at`` (ISO 8601 UTC), ``started_unix_s``,
    ``versions`` (exoapp, numpy, scipy, python, platform), ``recorder`` (its settings),
    ``outcome`` ("running" until closed), ``ended_cleanly`` (false until closed) and at
    :meth:`close`: ``ended_at``, ``ended_unix_s``, ``faults``, ``rows_appended``,
    ``rows_written``, ``dropped_rows``, ``dropped_events``, ``bad_rows``, ``alarm``,
    ``data_complete`` (false if a row or event was lost or the writer failed).

    Threading: ``append``, ``event`` and ``alarm`` are for the loop's thread;
    :meth:`close` after the loop's last ``append`` (any thread).
    """

    def __init__(self, directory, columns, manifest: dict | None = None,
                 flush_interval_s: float = 0.1, max_pending_chunks: int = 50, *,
                 block_rows: int = 256, stall_timeout_s: float | None = None,
                 fsync_interval_s: float | None = 1.0, wait_when_behind: bool = False):
        cols = [str(c) for c in columns]
        if not cols or len(set(cols)) != len(cols):
            raise InputError(f"recorder columns must be unique and non-empty, got {cols}")
        if not (flush_interval_s > 0 and math.isfinite(flush_interval_s)):
            raise InputError(f"flush_interval_s {flush_interval_s!r}: expected > 0")
        if max_pending_chunks < 1 or block_rows < 1:
            raise InputError("max_pending_chunks and block_rows must be >= 1")
        self.directory = Path(directory)
        self.columns = tuple(cols)
        self.flush_interval_s = float(flush_interval_s)
        self.max_pending_chunks = int(max_pending_chunks)
        self.block_rows = int(block_rows)
        self.stall_timeout_s = (float(stall_timeout_s) if stall_timeout_s is not None
                                else max(1.0, 10 * self.flush_interval_s))
        self._poll_s = self.flush_interval_s / 4
        self._fsync_s = fsync_interval_s
        self._ncol = len(cols)
        self._rowbytes = 8 * self._ncol
        self._pack_into = struct.Struct(f"<{self._ncol}d").pack_into
        self._hard_cap = 4 * self.max_pending_chunks
        self.wait_when_behind = bool(wait_when_behind)
        self._alarm: str | None = None
        self._busy_since: float | None = None
        self._failed = False
        self._closed = False
        self._appended = self._written = self._dropped = self._bad = 0
        self._dropped_events = 0
        self._events: collections.deque = collections.deque()
        self._manifest_updates: collections.deque = collections.deque()
        # the writer's manifest writes and close()'s: a writer stuck in one must not
        # replace the final manifest after close() wrote it
        self._mlock = threading.Lock()
        self._final: dict | None = None

        self.directory.mkdir(parents=True, exist_ok=True)
        for name in (MANIFEST_FILE, SAMPLES_FILE, EVENTS_FILE):
            if (self.directory / name).exists():
                raise InputError(f"{self.directory}: already holds a recording ({name})")
        self._manifest = jsonable(dict(manifest or {}))
        now = time.time()
        self._manifest.update({
            "format": "exoapp-session", "format_version": 1, "columns": list(cols),
            "started_at": iso_time(now), "started_unix_s": now, "outcome": "running",
            "ended_cleanly": False, "faults": [],
            "versions": versions(),
            "recorder": {"flush_interval_s": self.flush_interval_s,
                         "max_pending_chunks": self.max_pending_chunks,
                         "block_rows": self.block_rows,
                         "stall_timeout_s": self.stall_timeout_s},
        })
        self._write_manifest()
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND
        self._fd = os.open(self.directory / SAMPLES_FILE, flags, 0o644)
        self._efd = os.open(self.directory / EVENTS_FILE, flags, 0o644)
        self._write_all(self._fd, file_header(cols))
        fsync_directory(self.directory)     # the new files' names are durable
        if self._failed:
            os.close(self._fd)
            os.close(self._efd)
            raise OSError(errno.EIO, f"cannot write {self.directory / SAMPLES_FILE}: "
                                     f"{self._alarm}")
        self._cur: RowBlock | None = RowBlock(self.block_rows, self._ncol, 0)
        self._blocks = collections.deque([self._cur])
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="exoapp-recorder",
                                        daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------- loop side
    def append(self, row) -> None:
        """Record one tick: one float per column (a sequence or a 1-D float array)."""
        b = self._cur
        if b is None:
            self._drop_one()
            return
        n = b.n
        try:
            if type(row) is np.ndarray:
                b.view[n] = row
            else:
                self._pack_into(b.buf, n * self._rowbytes, *row)
        except Exception:
            self._store_bad(b, n, row)
        b.n = n + 1             # publish the row to the writer
        self._appended += 1
        if n + 1 == self.block_rows:
            self._next_block()

    def event(self, kind: str, t_s: float, **data) -> None:
        """Record an event (state transition, fault, alarm, ...) at loop time ``t_s``."""
        if self._closed:
            return
        if len(self._events) < _MAX_PENDING_EVENTS:
            self._events.append((kind, t_s, data))
        else:                   # the writer is stuck: keep memory bounded
            self._dropped_events += 1

    @property
    def alarm(self) -> str | None:
        """Why the loop should stop (disk full, write stalled, writer behind), or None."""
        a = self._alarm
        if a is None:
            busy = self._busy_since
            if busy is not None and time.monotonic() - busy > self.stall_timeout_s:
                self._set_alarm(f"recorder: a disk write has not returned for more than "
                                f"{self.stall_timeout_s:g} s ({self.directory})")
                a = self._alarm
        return a

    def update_manifest(self, **fields) -> None:
        """Add or replace manifest keys (e.g. calibration results); written by the writer
        thread, so safe to call from the loop."""
        self._manifest_updates.append(fields)

    def _next_block(self) -> None:
        pending = len(self._blocks)             # full blocks not yet written
        if pending > self.max_pending_chunks and self.wait_when_behind:
            # lockstep: no real time to keep, so the loop waits for the writer instead
            # of raising the alarm (up to the stall timeout, then the alarm as usual)
            give_up = time.monotonic() + self.stall_timeout_s
            while len(self._blocks) > self.max_pending_chunks // 2 and self._thread.is_alive() \
                    and time.monotonic() < give_up and self._alarm is None:
                self._wake.set()
                time.sleep(0.002)
            pending = len(self._blocks)
        if pending > self.max_pending_chunks and self._alarm is None:
            self._set_alarm(f"recorder: the disk writer is {pending} blocks of "
                            f"{self.block_rows} rows behind ({self.directory})")
        if pending >= self._hard_cap or self._closed:
            self._cur = None
            return
        b = RowBlock(self.block_rows, self._ncol, self._appended)
        self._blocks.append(b)
        self._cur = b
        self._wake.set()        # once per block: the writer need not wait for its poll

    def _drop_one(self) -> None:
        if self._closed:
            return
        self._appended += 1
        self._dropped += 1
        if self._dropped % self.block_rows == 0 and \
                len(self._blocks) <= self.max_pending_chunks:
            b = RowBlock(self.block_rows, self._ncol, self._appended)   # resume
            self._blocks.append(b)
            self._cur = b

    def _store_bad(self, b: RowBlock, n: int, row) -> None:
        """A row of the wrong length or with non-numbers: keep what converts, NaN else."""
        self._pack_into(b.buf, n * self._rowbytes, *lenient_row(row, self._ncol))
        self._bad += 1
        if self._bad == 1:
            self._events.append(("recorder_bad_row", math.nan,
                                 {"row_index": self._appended, "type": type(row).__name__}))

    def _set_alarm(self, cause: str) -> None:
        if self._alarm is None:
            self._alarm = cause
            self._events.append(("recorder_alarm", math.nan, {"cause": cause}))

    # --------------------------------------------------------------- writer side
    def _run(self) -> None:
        next_fsync = time.monotonic() + (self._fsync_s or math.inf)
        try:
            while True:
                stopping = self._stop.is_set()
                self._drain()
                if self._fsync_s and time.monotonic() >= next_fsync:
                    self._fsync()
                    next_fsync = time.monotonic() + self._fsync_s
                if stopping:
                    return
                self._wake.wait(self._poll_s)
                self._wake.clear()
        except BaseException as e:  # pragma: no cover - a bug; the loop must hear of it
            self._failed = True
            self._set_alarm(f"recorder: writer thread died: {e!r}")

    def _drain(self) -> None:
        # every committed, unwritten row range becomes a frame; all go in one write
        # (one GIL release per drain, so a busy loop cannot starve the writer)
        blocks, frames, rows = self._blocks, [], 0
        for b in list(blocks):
            first, payload, full = b.take()
            if payload:
                frames += (frame_header(first, payload), payload)
                rows += len(payload) // self._rowbytes
            if not full:
                break
            blocks.popleft()
        if frames and not self._failed and self._write_all(self._fd, b"".join(frames)):
            self._written += rows
        if self._events:
            lines = []
            while self._events:
                kind, t_s, data = self._events.popleft()
                rec = {"t_s": t_s, "kind": str(kind)}
                rec.update(data)
                lines.append(json.dumps(jsonable(rec), allow_nan=False))
            if not self._failed:
                self._write_all(self._efd, ("\n".join(lines) + "\n").encode())
        if self._manifest_updates:
            with self._mlock:
                while self._manifest_updates:
                    self._manifest.update(jsonable(self._manifest_updates.popleft()))
                if not self._failed:
                    try:
                        self._write_manifest()
                    except OSError as e:
                        self._disk_error("manifest write", e)

    def _write_all(self, fd: int, data: bytes) -> bool:
        self._busy_since = time.monotonic()
        try:
            mv = memoryview(data)
            while len(mv):
                k = _os_write(fd, mv)
                if not k:
                    raise OSError(errno.EIO, "write returned 0")
                mv = mv[k:]
            return True
        except OSError as e:
            self._disk_error("write", e)
            return False
        finally:
            self._busy_since = None

    def _fsync(self) -> None:
        if self._failed:
            return
        self._busy_since = time.monotonic()
        try:
            _os_fsync(self._fd)
            _os_fsync(self._efd)
        except OSError as e:
            self._disk_error("fsync", e)
        finally:
            self._busy_since = None

    def _disk_error(self, what: str, e: OSError) -> None:
        self._failed = True
        name = errno.errorcode.get(e.errno or 0, "")
        self._set_alarm(f"recorder: {what} in {self.directory} failed"
                        f"{' (' + name + ')' if name else ''}: {e.strerror or e}")

    def _write_manifest(self) -> None:
        write_json_atomic(self.directory / MANIFEST_FILE, self._manifest)
        if self._final is not None and self._final is not self._manifest:
            # close() wrote the final manifest while this write was stuck: it stays last
            write_json_atomic(self.directory / MANIFEST_FILE, self._final)

    # ------------------------------------------------------------------- closing
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def rows_appended(self) -> int:
        return self._appended

    @property
    def rows_written(self) -> int:
        return self._written

    @property
    def dropped_rows(self) -> int:
        return self._dropped

    @property
    def pending_chunks(self) -> int:
        return max(0, len(self._blocks) - 1)

    def close(self, outcome: str = "completed", faults=(), *,
              timeout_s: float = 10.0) -> dict:
        """Write what is left, then the final manifest; returns the manifest. Idempotent.

        ``outcome`` e.g. "completed", "aborted", "fault"; ``faults`` a list of causes
        (strings or dicts). If the writer is stuck on the disk for ``timeout_s`` the
        files are left open and ``data_complete`` is false.
        """
        if self._closed:
            return dict(self._final if self._final is not None else self._manifest)
        self._closed = True
        self._cur = None
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout_s)
        stuck = self._thread.is_alive()
        if stuck:
            self._set_alarm(f"recorder: writer still busy after {timeout_s:g} s at close")
        else:
            self._drain()      # events raised while stopping
            self._fsync()
            for fd in (self._fd, self._efd):
                try:
                    os.close(fd)
                except OSError:
                    pass
        now = time.time()
        got = self._mlock.acquire(timeout=1.0)      # not: the writer is stuck in a write
        final = dict(self._manifest)
        final.update(jsonable({
            "outcome": str(outcome), "faults": list(faults), "ended_at": iso_time(now),
            "ended_unix_s": now, "ended_cleanly": True,
            "rows_appended": self._appended, "rows_written": self._written,
            "dropped_rows": self._dropped, "dropped_events": self._dropped_events,
            "bad_rows": self._bad, "alarm": self._alarm,
            "data_complete": (not self._failed and not stuck and not self._dropped_events
                              and self._written == self._appended),
        }))
        self._final = final
        try:
            write_json_atomic(self.directory / MANIFEST_FILE, final)
        except OSError as e:
            self._disk_error("manifest write", e)
        finally:
            if got:
                self._manifest = final
                self._mlock.release()
        return dict(final)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is None:
            self.close("completed")
        else:
            self.close("error", faults=[f"{exc_type.__name__}: {exc}"])
