"""The batch's progress bars: repetitions done over the protocol's total, per subject."""

from __future__ import annotations

import queue

from exoapp.session.batch_progress import ProgressBars, drain_progress
from exoapp.session.protocol import load_protocol


def test_bars_count_repetitions_over_sets_and_ignore_strangers():
    p = load_protocol("thesis_table4", check_feasibility=False)    # 10 sets x 10 reps
    q = queue.Queue()
    for msg in [("S01", 0, 10, 3, 10, "TRACK", 12.0),
                ("S02", 2, 10, 10, 10, "REST", 80.0),      # set 3 done: 30
                ("S03", 9, 10, 0, 10, "WAIT_EMG", 400.0),  # not a subject of this batch
                ("S01", 1, 10, 4, 10, "TRACK", 40.0)]:     # the newest wins: 14
        q.put(msg)
    with ProgressBars(["S01", "S02"], p, enabled=True) as bars:
        drain_progress(q, bars)
        tasks = {t.fields["name"]: t for t in bars.progress.tasks}
        assert set(tasks) == {"S01", "S02"}
        assert tasks["S01"].total == 100
        assert tasks["S01"].completed == 14
        assert tasks["S02"].completed == 30
        assert tasks["S01"].description.startswith("set 2/10 rep 5/10 track")
        assert tasks["S02"].description.startswith("set 3/10 rep 10/10 rest")
    assert q.empty()


def test_disabled_bars_show_nothing_and_still_drain():
    p = load_protocol("thesis_table4", check_feasibility=False)
    q = queue.Queue()
    q.put(("S01", 0, 10, 1, 10, "TRACK", 1.0))
    with ProgressBars(["S01"], p, enabled=False) as bars:
        drain_progress(q, bars)
        assert bars.progress is None
    assert q.empty()
