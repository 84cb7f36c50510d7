"""Per-tick records of the loop: one float64 row per tick, every tick kept.

Columns (:data:`FIELDS`, SI units; times on the loop clock, s since the loop started):
``tick`` index, ``deadline_s`` / ``start_s`` / ``end_s`` of the tick, ``lateness_s``
(start - deadline), ``dt_s`` measured since the previous tick, ``skipped`` deadlines
missed before this tick (no catch-up), the sample (``t_sample_s``, ``seq``, force,
pressures, rod, knee), the reference, ``rod_velocity_m_s`` (estimate), the controller's
command (``ctrl_a_V``, ``ctrl_b_V``; NaN if it raised), the command written (``out_a_V``,
``out_b_V``), ``fault`` (:func:`exoapp.control.safety.cause_code`, 0 = none) and
``plugin_s`` (controller time).

The same row layout is what the shared-memory telemetry ring carries.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FIELDS", "COL", "TickLog"]

FIELDS = ("tick", "deadline_s", "start_s", "end_s", "lateness_s", "dt_s", "skipped",
          "t_sample_s", "seq", "force_ref_N", "force_N", "pressure_a_Pa", "pressure_b_Pa",
          "rod_position_m", "rod_velocity_m_s", "knee_angle_rad", "ctrl_a_V", "ctrl_b_V",
          "out_a_V", "out_b_V", "fault", "plugin_s")
COL = {name: i for i, name in enumerate(FIELDS)}


class TickLog:
    """Growable 2-D float64 log (preallocated in chunks; appends never drop a row)."""

    def __init__(self, capacity: int = 65536) -> None:
        self._data = np.empty((max(16, capacity), len(FIELDS)))
        self._data.fill(0.0)        # touch every page now, not inside a tick
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row: tuple[float, ...]) -> None:
        if self._n == self._data.shape[0]:
            grown = np.zeros((2 * self._data.shape[0], len(FIELDS)))
            grown[: self._n] = self._data
            self._data = grown
        self._data[self._n] = row
        self._n += 1

    @property
    def data(self) -> np.ndarray:
        """View of the rows recorded so far, shape (n, len(FIELDS))."""
        return self._data[: self._n]

    def column(self, name: str) -> np.ndarray:
        return self._data[: self._n, COL[name]]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {name: self.column(name).copy() for name in FIELDS}
