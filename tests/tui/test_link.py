"""The console's link to its session process: protocol overrides, the orphan guard."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from exoapp.errors import ConfigError
from exoapp.tui.link import load_console_protocol


def test_overrides_are_validated_like_the_file():
    p = load_console_protocol("quick_demo", device="thesis_rig", controller="feedforward_pi",
                              check_feasibility=False)
    assert p.device_name == "thesis_rig" and p.controller.name == "feedforward_pi"
    assert p.name == "quick_demo" and p.source.endswith("quick_demo.toml")
    with pytest.raises(ConfigError) as e:
        load_console_protocol("quick_demo", controller="nope", check_feasibility=False)
    assert "nope" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(ConfigError) as e:
        load_console_protocol("no_such_protocol")
    assert "quick_demo" in str(e.value)            # lists the shipped ones


ORPHAN = """
import sys, time
from exoapp.tui.link import ConsoleSession, ConsoleSpec
if __name__ == "__main__":
    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=sys.argv[1], realtime=False)).start()
    while s.ring.written == 0:
        time.sleep(0.05)
    print("running", flush=True)
    time.sleep(600)
"""


def test_a_killed_console_leaves_no_session_running(tmp_path):
    """The console dies (SIGKILL: no clean stop): the session notices its parent is gone,
    ends itself (vented) and closes the recording."""
    script = tmp_path / "console.py"
    script.write_text(ORPHAN)
    out = tmp_path / "data"
    p = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    try:
        assert p.stdout.readline().strip() == "running"
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        t0 = time.monotonic()
        manifest = None
        while time.monotonic() - t0 < 30:
            found = list(out.glob("*/manifest.json"))
            if found:
                m = json.loads(found[0].read_text())
                if m.get("outcome") not in (None, "running"):
                    manifest = m
                    break
            time.sleep(0.2)
    finally:
        if p.poll() is None:
            p.kill()
    assert manifest is not None, "the orphaned session did not end and close its data"
    # nobody stopped it: interrupted, and why, not an operator's abort (it was 'aborted')
    assert manifest["outcome"] == "interrupted"
    assert [f["cause"] for f in manifest["faults"]] == ["console"]
    ends = [json.loads(line) for line in next(out.glob("*/events.jsonl")).read_text()
            .splitlines() if '"end"' in line]
    assert ends and ends[-1]["reason"] == "the console went away"


def _events(d) -> list[dict]:
    return [json.loads(line) for line in (d / "events.jsonl").read_text().splitlines()]


def _wait_running(s, timeout=60):
    t0 = time.monotonic()
    while s.ring.written == 0 and time.monotonic() - t0 < timeout:
        time.sleep(0.05)


def test_a_stop_names_its_reason_on_record(tmp_path):
    # SIGTERM to the console stops the session through it: its reason on record, in the
    # abort transition and the console's end event (not "operator abort")
    from exoapp.tui.link import ConsoleSession, ConsoleSpec

    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path), realtime=False))
    s.start()
    try:
        _wait_running(s)
        res = s.stop(reason="SIGTERM to the console")
    finally:
        s.close()
    assert res["outcome"] == "aborted", res
    ev = _events(next(tmp_path.glob("*/")))
    abort = [e for e in ev if e.get("trigger") == "abort"]
    assert abort and abort[0]["reason"] == "SIGTERM to the console"
    ends = [e for e in ev if e["kind"] == "end"]
    assert ends and ends[-1]["reason"] == "abort: SIGTERM to the console"
    # in FAULT (abort is refused there: the console ends the session): on record too
    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path / "b"),
                                   realtime=False)).start()
    try:
        _wait_running(s)
        s.estop()
        t0 = time.monotonic()
        while not any(e.get("dest") == "fault" for e in s.events()) \
                and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        res = s.stop(reason="SIGTERM to the console")
    finally:
        s.close()
    assert res["outcome"] == "fault", res
    ends = [e for e in _events(next((tmp_path / "b").glob("*/"))) if e["kind"] == "end"]
    assert ends[-1]["reason"] == "SIGTERM to the console abort while faulted"


@pytest.mark.realtime
def test_a_stop_during_the_in_session_stiction_test_ends_it_at_once(tmp_path):
    # that test's loop reads no inbox: the stop reaches it through stop_request, every
    # tick (it ran the test to its end, then dither, before the abort was read)
    from exoapp.tui.link import ConsoleSession, ConsoleSpec

    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path), realtime=True,
                                   rt_priority=None)).start()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:      # the calibrate transition is on record
            d = next(tmp_path.glob("*/events.jsonl"), None)
            if d is not None and '"calibrate"' in d.read_text():
                break
            time.sleep(0.02)
        t1 = time.monotonic()
        res = s.stop(reason="SIGTERM to the console")
        took = time.monotonic() - t1
    finally:
        s.close()
    if res["outcome"] == "calibration_failed" and res["faults"] and \
            res["faults"][0]["cause"] in ("overrun", "plugin_budget"):
        pytest.skip(f"the machine stalled the real-time loop first: {res['faults'][0]}")
    assert res["outcome"] == "aborted", res
    ev = _events(next(tmp_path.glob("*/")))
    abort = [e for e in ev if e.get("trigger") == "abort"]
    assert abort[0]["source"] == "calibrate_stiction"
    assert abort[0]["reason"] == "SIGTERM to the console (during the stiction test)"
    assert not any(e.get("dest") == "dither" for e in ev) and took < 10


def test_calibration_job_runs_and_is_stopped_by_cancel():
    from exoapp.tui.calib_job import CalibrationJob

    job = CalibrationJob("valve").start()
    t0 = time.monotonic()
    while job.result(0.1) is None and time.monotonic() - t0 < 60:
        pass
    out = job.result()
    assert "error" not in out, out
    assert 0.05 < out["result"]["tau_s"] < 0.15
    job.reap()
    slow = CalibrationJob("viscous").start()     # ~6 s of loop: stop it midway
    time.sleep(2.5)
    assert slow.alive
    slow.cancel()
    assert "stopped by the operator" in slow.result()["error"]
    slow.reap()
    assert not slow.alive


def test_a_poll_racing_a_cancel_reads_the_stop_not_a_lost_result():
    """The screen's poll read the child's end, between cancel()'s SIGTERM and its result,
    as 'calibration process ended without a result' (one e-stop in three)."""
    from exoapp.tui.calib_job import CalibrationJob

    class Ended:                        # the pipe of a child that died without a word
        def poll(self, timeout=0.0):
            return True

        def recv(self):
            raise EOFError

    job = CalibrationJob("valve")       # never started: nothing runs
    job._parent = Ended()
    job._cancelled = True               # cancel() had begun (its flag comes first)
    assert job.result()["error"] == "stopped by the operator (valves vented)"
    job = CalibrationJob("valve")
    job._parent = Ended()               # not cancelled: a child that really died
    assert "ended without a result" in job.result()["error"]


@pytest.mark.realtime
def test_estop_during_the_in_session_stiction_test_ends_it(tmp_path):
    """Before the session loop (and its hook) runs, the stiction test itself reads the
    e-stop flag: the session ends in a fault with cause 'external', on record, vented."""
    from exoapp.session.process import SessionProcess, SessionSpec

    s = SessionProcess(SessionSpec("quick_demo", out_dir=str(tmp_path), realtime=True,
                                   rt_priority=None)).start()
    try:
        time.sleep(1.0)                     # the child is in the (real-time) stiction test
        s.estop()
        res = s.result(timeout=30)
    finally:
        s.close()
    assert res is not None and res["outcome"] == "fault", res
    if res["faults"][0]["cause"] in ("overrun", "plugin_budget"):
        pytest.skip(f"the machine stalled the real-time loop first: {res['faults'][0]}")
    assert res["faults"][0]["cause"] == "external"
    events = [json.loads(line) for line in
              next(tmp_path.glob("*/events.jsonl")).read_text().splitlines()]
    fault = [e for e in events if e.get("trigger") == "fault"]
    assert fault and "operator emergency stop" in fault[0]["reason"]
    assert fault[0]["source"] == "calibrate_stiction"
    manifest = json.loads(next(tmp_path.glob("*/manifest.json")).read_text())
    assert manifest["outcome"] == "fault" and manifest["faults"][0]["cause"] == "external"


class _BrokenPipe:
    """A result pipe whose message was cut short (the child died while sending)."""

    def poll(self, timeout=None):
        return True

    def recv(self):
        raise OSError("got end of file during message")


def test_a_lost_result_message_is_read_back_from_the_manifest(tmp_path):
    from exoapp.session.process import SessionProcess, SessionSpec

    def session_dir(name, outcome):
        d = tmp_path / name
        d.mkdir()
        (d / "manifest.json").write_text(json.dumps(
            {"outcome": outcome, "faults": [{"cause": "external"}]}))
        time.sleep(0.02)                      # distinct mtimes: the newest is the session
        return d

    older = session_dir("20261217-000000_quick_demo_S01_s0", "completed")  # earlier
    s = SessionProcess(SessionSpec("quick_demo", out_dir=str(tmp_path)))
    s._before = s._session_dirs()             # what start() notes
    s._parent = _BrokenPipe()
    try:                                      # the child recorded nothing: never 'older'
        res = s.result(0)
    finally:
        s.ring.close()
    assert res["outcome"] == "crashed" and res["directory"] is None, res
    assert older.name in s._before
    s = SessionProcess(SessionSpec("quick_demo", out_dir=str(tmp_path)))
    s._before = s._session_dirs()
    new = session_dir("20261217-000100_quick_demo_S01_s0_2", "aborted")   # the child's
    session_dir("20261217-000101_quick_demo_S02_s0", "running")   # a second console's, newer
    s._parent = _BrokenPipe()
    try:
        res = s.result(0)
    finally:
        s.ring.close()
    assert res["outcome"] == "aborted" and res["directory"] == str(new)
    assert res["faults"] == [{"cause": "external"}]
    # nothing on disk: "crashed", not a traceback
    s = SessionProcess(SessionSpec("quick_demo", out_dir=str(tmp_path / "none")))
    s._parent = _BrokenPipe()
    try:
        assert s.result(0)["outcome"] == "crashed"
    finally:
        s.ring.close()


def test_lockstep_waits_on_the_operator_at_wall_speed(tmp_path):
    # the start held in WAIT EMG: session time must not race ahead of the wall clock (it
    # ran at the loop's full lockstep speed, ~13x, and hit the time cap in minutes)
    from exoapp.session.process import TCOL
    from exoapp.tui.link import ConsoleSession, ConsoleSpec

    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path),
                                   realtime=False)).start()
    try:
        _wait_running(s)
        t0 = time.monotonic()
        while not any(e.get("dest") == "wait_emg" for e in s.events()) \
                and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        time.sleep(0.3)
        sim0, wall0 = s.ring.latest()[TCOL["t_s"]], time.monotonic()
        time.sleep(2.0)
        sim1, wall1 = s.ring.latest()[TCOL["t_s"]], time.monotonic()
        state = s.ring.latest()[TCOL["state"]]
        res = s.stop(reason="test over")
    finally:
        s.close()
    from exoapp.session.codes import State
    assert State(int(state)) is State.WAIT_EMG           # still held: nobody pressed s
    assert 0.5 < (sim1 - sim0) / (wall1 - wall0) < 1.2, (sim1 - sim0, wall1 - wall0)
    assert res["outcome"] == "aborted"


@pytest.mark.realtime
def test_an_abort_during_the_stiction_test_stops_it_at_once(tmp_path):
    """'a' during the in-session stiction test (real time: seconds of rod motion): the test
    ran to its end, then the session went to DITHER and only then aborted."""
    from exoapp.tui.link import ConsoleSession, ConsoleSpec

    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path), realtime=True))
    s.start()
    try:
        t0 = time.monotonic()
        while not list(tmp_path.glob("*/events.jsonl")) and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        time.sleep(0.3)                 # into the stiction test (it takes ~3 s)
        s.abort()
        res = s.result(30)
    finally:
        s.close()
    assert res is not None and res["outcome"] == "aborted", res
    ev = [e for e in _events(next(tmp_path.glob("*/"))) if e.get("kind") == "transition"]
    assert [(e["source"], e["dest"]) for e in ev] == [("idle", "calibrate_stiction"),
                                                        ("calibrate_stiction", "aborted")]
    assert ev[-1]["reason"] == "operator (during the stiction test)"


def test_a_signal_while_faulted_is_on_record_too(tmp_path):
    """E-stop, then the terminal closes (SIGHUP to the session child) in FAULT: the session
    ended 'interrupted' with only the e-stop on record, no word of the signal."""
    from exoapp.tui.link import ConsoleSession, ConsoleSpec

    s = ConsoleSession(ConsoleSpec("quick_demo", out_dir=str(tmp_path), realtime=False))
    s.start()
    try:
        _wait_running(s)
        s.estop()
        d = next(tmp_path.glob("*/"))
        t0 = time.monotonic()
        while not any(e.get("dest") == "fault" for e in _events(d)) \
                and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        os.kill(s._proc.pid, signal.SIGHUP)
        res = s.result(timeout=30)
    finally:
        s.close()
    assert res is not None and res["outcome"] == "interrupted", res
    faults = json.loads((d / "manifest.json").read_text())["faults"]
    assert faults[0]["cause"] == "external", faults
    (sig,) = [f for f in faults if f["cause"] == "signal"]
    assert sig["reason"] == "signal: SIGHUP: loop stopped, valves vented", sig
    assert any(e.get("kind") == "fault" and e.get("cause") == "signal" for e in _events(d))
