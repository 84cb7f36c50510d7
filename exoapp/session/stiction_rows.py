"""The in-session stiction test's ticks, recorded.

The test (:func:`exoapp.control.calibration.calibrate_stiction`) runs its own control loop
before the session's, so its ticks were not in ``samples.bin``: what the valves did to the
leg meanwhile was lost. :class:`StictionTicks` is its per-tick callback: each tick's row is
built as the tick happens (the sensors, the command written, the virtual subject's ground
truth of that moment; state CALIBRATE_STICTION, the supervisor's fault code), held in
memory (a test lasts seconds: a few thousand rows), and appended once the test has ended -
passed, failed or interrupted - with its times shifted by :attr:`StictionTicks.shift_s`
so that its last tick lies one tick of the test's loop (1 kHz) before the session's t = 0:
``t_s`` and the tick timing columns of the test are negative and increase into the
session's (the real time between the two loops - the flush, the session's set-up - is not
in the times; the rows run at 1 kHz, the session's at its loop rate). What the session
has not begun to plan or estimate is NaN: the knee estimate, the desired and predicted
forces and torques, the EMG envelopes (an sto export drops those rows: its files keep to
the session's times).
"""

from __future__ import annotations

import math
import time

from exoapp.session.codes import State

__all__ = ["StictionTicks"]

_TIME_COLUMNS = ("t_s", "tick_deadline_s", "tick_start_s", "tick_end_s")
#: the columns of a session not yet begun (prefixes): NaN in the test's rows
_NOT_YET = ("knee_angle_rad", "knee_velocity_rad_s", "desired_", "predicted_", "f_pred_",
            "emg_env_")


class StictionTicks:
    """Per-tick callback of the stiction test, for ``engine``'s recording (module doc)."""

    def __init__(self, engine, period_s: float) -> None:
        self.engine, self.period_s = engine, period_s
        self.rows: list[list[float]] = []
        self.shift_s = 0.0      # what the test's loop time loses in the recording (flush)
        cols = engine.columns
        self._time_ix = [cols.index(c) for c in _TIME_COLUMNS]
        self._nan_ix = [i for i, c in enumerate(cols) if c.startswith(_NOT_YET)]

    def __call__(self, t, s, out, timing, fault) -> None:
        if self.engine.recorder is not None:
            row = list(self.engine._row(t, State.CALIBRATE_STICTION, s, out, timing, fault))
            for i in self._nan_ix:
                row[i] = math.nan
            self.rows.append(row)

    def session_time(self, loop_t_s: float) -> float:
        """A time of the test's loop (a fault's ``loop_t_s``) on the recording's clock."""
        return loop_t_s - self.shift_s

    def flush(self, wait_s: float = 5.0) -> int:
        """Append the held rows, shifted (module doc); returns how many. The writer gets
        time to keep up (outside any loop: nothing waits on us), so a long test raises no
        'writer behind' alarm for the session's first tick."""
        rows, self.rows = self.rows, []
        rec = self.engine.recorder
        if rec is None or not rows:
            return 0
        shift = self.shift_s = rows[-1][self._time_ix[0]] + self.period_s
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
