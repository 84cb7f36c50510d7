"""Lock-free single-writer telemetry ring in shared memory (loop process -> UI).

The writer (the control loop) never blocks and never waits for a reader: it overwrites the
oldest row when the ring is full. A reader polls :meth:`SharedRing.read_new` whenever it
likes; if it fell behind by more than the capacity it gets the newest ``capacity`` rows
and ``lost`` tells how many it missed (the loop's own :class:`~exoapp.control.record.TickLog`
keeps every row regardless).

Layout: int64 header [write_count], then ``capacity x n_fields`` float64 rows. The writer
stores a row, then publishes it by incrementing the counter; a reader copies the rows and
re-reads the counter to discard rows overwritten during the copy.
"""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np

__all__ = ["SharedRing"]

_HEADER = 8  # bytes (one int64 counter)


class SharedRing:
    def __init__(self, capacity: int, n_fields: int, name: str | None = None) -> None:
        size = _HEADER + capacity * n_fields * 8
        self.capacity, self.n_fields = capacity, n_fields
        self._owner = name is None
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=size)
        else:
            self.shm = shared_memory.SharedMemory(name=name)
        self._count = np.ndarray((1,), dtype=np.int64, buffer=self.shm.buf[:_HEADER])
        self._rows = np.ndarray((capacity, n_fields), dtype=np.float64,
                                buffer=self.shm.buf[_HEADER:size])
        if self._owner:
            self._count[0] = 0
            self._rows.fill(0.0)    # fault the shared pages in before the loop starts
        self._read = 0

    @property
    def name(self) -> str:
        return self.shm.name

    @property
    def written(self) -> int:
        return int(self._count[0])

    # writer side
    def push(self, row) -> None:
        n = int(self._count[0])
        self._rows[n % self.capacity] = row
        self._count[0] = n + 1

    # reader side
    def read_new(self) -> tuple[np.ndarray, int]:
        """(rows written since the last call, oldest first; number of rows missed)."""
        end = int(self._count[0])
        start = max(self._read, end - self.capacity)
        lost = start - self._read
        if end == start:
            return np.empty((0, self.n_fields)), lost
        idx = np.arange(start, end) % self.capacity
        rows = self._rows[idx].copy()
        after = int(self._count[0])
        overwritten = max(0, after - self.capacity - start)  # rows clobbered during copy
        if overwritten:
            rows = rows[overwritten:]
            lost += overwritten
        self._read = end
        return rows, lost

    def latest(self) -> np.ndarray | None:
        n = int(self._count[0])
        return None if n == 0 else self._rows[(n - 1) % self.capacity].copy()

    def close(self) -> None:
        # drop numpy views before closing the mapping
        del self._count, self._rows
        self.shm.close()
        if self._owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
