"""The in-session stiction test's ticks, recorded.

The test (:func:`exoapp.control.calibration.calibrate_stiction`) runs its own control loop
before the session's, so its ticks were not in ``samples.bin``: what the valves did to the
leg meanwhile was lost. :class:`StictionTicks` is its per-tick callback: each tick's row is
built as the tick happens (the sensors, the command written, the virtual subject's ground
truth of that moment; state CALIBRATE_STICTION, the supervisor's fault code), held in
memory (a test lasts seconds: a few thousand rows), and appended once the test has ended -
passed, failed or interrupted - with its times shifted so that its last tick lies one
period before the session's t = 0 (the session's loop starts its clock at 0 after it):
``t_s`` and the tick timing columns of the test are negative, and increase into the
session's. The knee-estimate and planner columns are those of the session not yet begun.
"""

from __future__ import annotations

import time

from exoapp.session.codes import State

__all__ = ["StictionTicks"]

_TIME_COLUMNS = ("t_s", "tick_deadline_s", "tick_start_s", "tick_end_s")


class StictionTicks:
    """Per-tick callback of the stiction test, for ``engine``'s recording (module doc)."""

    def __init__(self, engine) -> None:
        self.engine = engine
        self.rows: list[list[float]] = []
        cols = engine.columns
        self._time_ix = [cols.index(c) for c in _TIME_COLUMNS]

    def __call__(self, t, s, out, timing, fault) -> None:
        if self.engine.recorder is not None:
            self.rows.append(list(self.engine._row(t, State.CALIBRATE_STICTION, s, out,
                                                   timing, fault)))

    def flush(self, wait_s: float = 5.0) -> int:
        """Append the held rows, shifted (module doc); returns how many. The writer gets
        time to keep up (outside any loop: nothing waits on us), so a long test raises no
        'writer behind' alarm for the session's first tick."""
        rows, self.rows = self.rows, []
        rec = self.engine.recorder
        if rec is None or not rows:
            return 0
        t = self._time_ix[0]
        period = rows[-1][t] - rows[-2][t] if len(rows) > 1 else self.engine.period_s
        shift = rows[-1][t] + (period if period > 0 else self.engine.period_s)
        give_up = time.monotonic() + wait_s
        for k, r in enumerate(rows):
            for i in self._time_ix:
                r[i] -= shift
            rec.append(r)
            if k % rec.block_rows == 0:
                while rec.pending_chunks > rec.max_pending_chunks // 2 \
                        and rec.alarm is None and time.monotonic() < give_up:
                    time.sleep(0.005)
        return len(rows)
