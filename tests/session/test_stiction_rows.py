"""The in-session stiction test's ticks are in the recording (exoapp.session.stiction_rows):
they were not - what the valves did to the leg during it was lost (a new user's finding:
no sample ever had state CALIBRATE_STICTION)."""

from __future__ import annotations

import os
import signal

import numpy as np

from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol
from exoapp.session.run import run_session
from exoapp.session.samples import read_session


def test_the_stiction_tests_ticks_precede_the_session_at_negative_times(tmp_path):
    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1)
    assert res.outcome == "completed"
    d = read_session(res.directory)
    st, t = d.column("state"), d.column("t_s")
    cal = st == int(State.CALIBRATE_STICTION)
    n = int(cal.sum())
    # as long as the test ran (cal_s), one row a tick, all before the session's
    assert abs(n * 1e-3 - res.calibration_s) < 0.01, (n, res.calibration_s)
    assert cal[:n].all() and not cal[n:].any()
    assert np.all(np.diff(t) > 0) and t[n - 1] < 0.0 <= t[n]
    assert t[n - 1] == -1e-3 or abs(t[n - 1] + 1e-3) < 1e-9
    for c in ("tick_deadline_s", "tick_start_s", "tick_end_s"):
        assert d.column(c)[n - 1] < 0.0 <= d.column(c)[n]
    # the saw-tooth pushed and pulled: the valves left their centre, the load cell saw it
    va = d.column("valve_a_V")[cal]
    assert va.max() > 5.05 and va.min() < 4.95
    assert np.abs(d.column("force_N")[cal]).max() > 20.0
    assert np.isfinite(d.column("f_true_rectus_femoris")[cal]).all()   # ground truth too
    assert d.complete and not d.problems


def test_an_interrupted_stiction_test_keeps_its_ticks(tmp_path):
    ticks = {"n": 0}

    def abort():
        ticks["n"] += 1
        if ticks["n"] == 300:
            os.kill(os.getpid(), signal.SIGINT)
        return None

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      abort_calibration=abort)
    assert res.outcome == "interrupted"
    d = read_session(res.directory)
    st = d.column("state")
    assert len(d) >= 290 and (st == int(State.CALIBRATE_STICTION)).all()
    assert d.column("t_s")[-1] < 0.0 and np.all(np.diff(d.column("t_s")) > 0)
