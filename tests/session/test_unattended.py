"""A session whose batch process was killed ends itself, on record as the batch's loss
(exoapp.session.unattended), whether it was calibrating or tracking: it was recorded as
stopped by a SIGINT nobody sent."""

from __future__ import annotations

import math

from exoapp.session import batch
from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol
from exoapp.session.run import run_session
from exoapp.session.samples import read_session

GONE = "gone:batch:the batch process went away (killed)"


def test_killed_front_end_during_the_stiction_test(tmp_path):
    ticks = {"n": 0}

    def abort():
        ticks["n"] += 1
        return GONE if ticks["n"] >= 300 else None

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      abort_calibration=abort)
    assert res.outcome == "interrupted"
    d = read_session(res.directory)
    assert d.manifest["outcome"] == "interrupted" and d.manifest["ended_cleanly"]
    assert [(f["cause"], f["reason"]) for f in d.manifest["faults"]] == [
        ("batch", "the batch process went away (killed)")]
    assert [e["dest"] for e in d.events if e["kind"] == "transition"][-1] == "aborted"


def test_killed_batch_while_tracking(tmp_path, monkeypatch):
    """The worker's progress check ends the session itself (no signal sent to itself):
    interrupted, vented, the batch's loss on record."""
    gone = {"now": False}
    monkeypatch.setattr(batch, "_parent_gone", lambda: gone["now"])
    monkeypatch.setattr(batch, "_STOP", None)
    monkeypatch.setattr(batch, "_Q", None)

    def sent(*a):
        raise AssertionError(f"the worker signalled itself {a}")

    monkeypatch.setattr(batch.os, "kill", sent)

    def progress(engine):
        if engine.state is State.TRACK and math.isfinite(engine.knee) \
                and engine.knee > -1.3:
            gone["now"] = True
        batch._progress(engine)

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      progress=progress)
    assert res.outcome == "interrupted"
    d = read_session(res.directory)
    assert d.manifest["outcome"] == "interrupted" and d.manifest["ended_cleanly"]
    assert [f["cause"] for f in d.manifest["faults"]] == ["batch"]
    last = [e for e in d.events if e["kind"] == "transition"][-1]
    assert (last["trigger"], last["dest"], last["reason"]) == (
        "abort", "aborted", "the batch process went away")
    # the last row is the vent, recorded: ABORTED, both valves 0 V
    assert d.column("state")[-1] == int(State.ABORTED)
    assert d.column("valve_a_V")[-1] == 0.0 and d.column("valve_b_V")[-1] == 0.0
    assert (d.column("state") == int(State.TRACK)).any()


def test_a_fault_latched_before_the_abort_came_due_still_ends_the_session():
    """The abort end_unattended queues is refused if a fault latches first (FAULT is left
    by a reset only): a console session (no stop at FAULT) then stayed in FAULT until its
    time cap, outcome 'timeout'. The next check ends it there."""
    from types import SimpleNamespace

    from exoapp.session.unattended import end_unattended

    asked = []
    e = SimpleNamespace(finished=False, end_as="aborted", state=State.TRACK, faults=[],
                        ctx=SimpleNamespace(now_s=3.0), recorder=None,
                        outcome="running", request=lambda *a, **k: asked.append(a))
    assert end_unattended(e, "console", "gone", "the console went away") == "interrupted"
    assert asked == [("abort",)] and [f["cause"] for f in e.faults] == ["console"]
    assert end_unattended(e, "console", "gone", "the console went away") is None
    e.state = State.FAULT                   # the supervisor latched; the abort refused
    assert end_unattended(e, "console", "gone", "the console went away") == "fault"
    assert e.finished and e.outcome == "fault" and len(e.faults) == 1 and len(asked) == 1
    assert end_unattended(e, "console", "gone", "the console went away") is None


def test_the_consoles_stiction_test_check_sees_its_parent_die(monkeypatch):
    """The console's orphan guard did not cover the in-session stiction test: a console
    killed then went unnoticed until the session's loop began."""
    import os
    from types import SimpleNamespace

    from exoapp.session import process

    estop = SimpleNamespace(is_set=lambda: False)
    stop = SimpleNamespace(value=b"")
    ppid = {"v": 4242}
    monkeypatch.setattr(os, "getppid", lambda: ppid["v"])
    check = process.calibration_abort(estop, stop, orphan=("console", "gone away"))
    plain = process.calibration_abort(estop, stop)
    assert check() is None and plain() is None
    ppid["v"] = 1                                   # re-parented: the console died
    assert check() == "gone:console:gone away" and plain() is None
