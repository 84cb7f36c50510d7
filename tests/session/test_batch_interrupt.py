"""Ctrl-C of a batch (`exoapp run`): clean at every moment, and it reaches every worker."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exoapp.session import batch

SCRIPT = Path(sys.executable).with_name("exoapp")
needs_script = pytest.mark.skipif(not SCRIPT.exists(),
                                  reason="no exoapp console script beside this interpreter")


def _long_demo(where: Path) -> Path:
    """quick_demo with 10 repetitions a set: a batch of it outlasts every signal these tests
    send, however fast the machine (3 subjects of quick_demo itself ended within 4.5 s on
    an idle machine, before the test's Ctrl-C: exit 0)."""
    from exoapp.session.protocol import load_protocol

    text = Path(load_protocol("quick_demo").source).read_text()
    assert text.count("repetitions = 2") == 2
    path = where / "long_demo.toml"
    path.write_text(text.replace("repetitions = 2", "repetitions = 10"))
    return path


def _start(out: Path, sigint_ignored: bool = False) -> subprocess.Popen:
    """The batch, started as from a terminal (SIGINT at its default, whatever pytest was
    started with) or (``sigint_ignored``) as a shell's background job, which starts with
    SIGINT ignored (a Ctrl-C before the batch takes SIGINT is then lost, as it should)."""
    protocol = _long_demo(out.parent)
    how = signal.SIG_IGN if sigint_ignored else signal.SIG_DFL
    return subprocess.Popen([str(SCRIPT), "run", str(protocol), "--subjects", "3", "--out",
                             str(out), "--quiet", "--no-report"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, how))


def test_a_signal_while_a_worker_waits_for_its_session_is_noted_and_it_does_not_start(
        monkeypatch):
    """Between sessions a worker only notes a Ctrl-C, SIGTERM or SIGHUP (a KeyboardInterrupt
    inside multiprocessing's queue printed a traceback); its next session then does not
    start."""
    monkeypatch.setattr(batch, "_SIGNAL_SEEN", False)
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = {sig: signal.getsignal(sig) for sig in sigs}
    try:
        batch._init(None)
        for sig in sigs:
            os.kill(os.getpid(), sig)
            time.sleep(0.05)                 # no KeyboardInterrupt, no death: only noted
        assert batch._SIGNAL_SEEN
        with pytest.raises(batch._NotStarted):
            batch._worker("/nonexistent/protocol.toml", None, 0, "/nonexistent", False, None)
        assert all(signal.getsignal(sig) is batch._note_signal for sig in sigs)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


_HELPER_STARTS = """
import os, signal, sys
from multiprocessing import util
from exoapp.session import batch

which, real, n = int(sys.argv[1]), util.spawnv_passfds, [0]
# Python's own Ctrl-C handler whatever this was started with: a shell's background job
# starts with SIGINT ignored, and Python then installs none (the test read "lost")
signal.signal(signal.SIGINT, signal.default_int_handler)


def spawn(*args, **kwargs):      # 1: the resource tracker, 2: the forkserver
    n[0] += 1
    if n[0] == which:
        os.kill(os.getpid(), signal.SIGINT)
    return real(*args, **kwargs)


util.spawnv_passfds = spawn
try:
    batch._context()
    print("lost", n[0])
except KeyboardInterrupt:
    print("raised", n[0], signal.getsignal(signal.SIGINT) is signal.default_int_handler,
          signal.pthread_sigmask(signal.SIG_BLOCK, []) == set())
"""


@pytest.mark.skipif("forkserver" not in __import__("multiprocessing").get_all_start_methods(),
                    reason="no forkserver here")
@pytest.mark.parametrize("which", [1, 2], ids=["resource-tracker", "forkserver"])
def test_a_ctrl_c_while_the_helper_processes_start_is_raised_once_they_are_up(tmp_path,
                                                                              which):
    """The batch starts the resource tracker and the forkserver with its stop signals
    ignored (so they take none while they start); a Ctrl-C to the batch in that moment was
    lost with them. It is held instead and raised once the batch's own handler is back,
    nothing left blocked. (In a process of its own: a thread of this one could take the
    signal.)"""
    res = subprocess.run([sys.executable, "-c", _HELPER_STARTS, str(which)], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.stdout.split() == ["raised", str(which), "True", "True"], res.stderr


_PUT_INTERRUPTED = """
import multiprocessing as mp, multiprocessing.queues as mq
from exoapp.session import batch

q = mp.get_context("spawn").Queue()
real = mq.Finalize


def finalize(obj, callback, *args, **kwargs):
    # a signal landing between the feeder thread's start and its sentinel's registration
    if callback is mq.Queue._finalize_close:
        raise KeyboardInterrupt
    return real(obj, callback, *args, **kwargs)


mq.Finalize = finalize
batch._init(q)
try:
    batch._Q.put_nowait("progress")
except KeyboardInterrupt:
    print("interrupted")
"""


def test_a_worker_interrupted_inside_its_first_progress_report_still_exits(tmp_path):
    """A stop signal inside a worker's first progress put (it starts the queue's feeder
    thread) left the worker unable to exit: it joined a feeder thread nothing would stop,
    and the batch hung in its pool's shutdown (seen in CI: a Ctrl-C 4.5 s into a batch on
    a loaded machine never returned)."""
    proc = subprocess.Popen([sys.executable, "-c", _PUT_INTERRUPTED], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("the worker did not exit: it waits for the progress queue's thread")
    assert proc.returncode == 0, err
    assert out.strip() == "interrupted"


@needs_script
@pytest.mark.parametrize("delay_s", [0.6, 1.5, 3.0, 4.5])
def test_ctrl_c_at_any_moment_of_a_batch_exits_130_without_a_traceback(tmp_path, delay_s):
    """The terminal's Ctrl-C (SIGINT to the process group) while the batch starts its
    forkserver, its pool, its workers or its sessions: one line, exit 130. (An interrupt
    inside the pool's start had left a worker unpickling a queue the parent had already
    dropped: a FileNotFoundError traceback after the 'interrupted' line.)"""
    proc = _start(tmp_path / "out")
    time.sleep(delay_s)
    assert proc.poll() is None, "the batch ended before the Ctrl-C: the test tests nothing"
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in out + err
    assert err.strip().splitlines()[-1].startswith("exoapp: interrupted")


@needs_script
def test_a_batch_started_with_sigint_ignored_still_stops_on_it(tmp_path):
    """Started as a background job (SIGINT ignored, inherited): the sessions stop on a
    SIGINT to the group (the control loop takes it whatever it started with), and so does
    the batch - it ignored it and listed the sessions as incomplete, exit 4, no
    'interrupted' line."""
    out = tmp_path / "out"
    proc = _start(out, sigint_ignored=True)
    _wait_for_sessions(out)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("exoapp: interrupted")
    assert _outcomes(out) == [("interrupted", True)] * 3


@needs_script
def test_sigint_to_the_parent_alone_stops_every_session(tmp_path):
    """A SIGINT to the batch process only (not its group): the workers do not get it from
    the terminal; the batch's stop event stops their sessions as a Ctrl-C does (they ran
    to completion before)."""
    out = tmp_path / "out"
    proc = _start(out)
    t0 = time.monotonic()
    while len(list(out.glob("*/samples.bin"))) < 3 and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    manifests = [json.loads(m.read_text()) for m in out.glob("*/manifest.json")]
    assert len(manifests) == 3
    assert [m["outcome"] for m in manifests] == ["interrupted"] * 3
    assert all(m["ended_cleanly"] for m in manifests)


def _wait_for_sessions(out: Path, n: int = 3) -> None:
    t0 = time.monotonic()
    while len(list(out.glob("*/samples.bin"))) < n and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    time.sleep(0.3)


def _outcomes(out: Path) -> list[tuple[str, bool]]:
    ms = [json.loads(m.read_text()) for m in sorted(out.glob("*/manifest.json"))]
    return [(m["outcome"], m["ended_cleanly"]) for m in ms]


@needs_script
@pytest.mark.parametrize("sig, to_group", [(signal.SIGTERM, False), (signal.SIGHUP, True)])
def test_sigterm_or_sighup_stops_the_batch_like_ctrl_c(tmp_path, sig, to_group):
    """`kill PID` (timeout, a service manager) or a closed terminal (SIGHUP to the group):
    every session stops vented with its data, the batch exits 128 + signal, and no process
    is left behind (communicate() returns only once every holder of the pipes is gone).
    Before, SIGTERM killed the parent alone and the sessions ran on unsupervised; SIGHUP
    killed the loops unvented."""
    out = tmp_path / "out"
    proc = _start(out)
    _wait_for_sessions(out)
    (os.killpg if to_group else os.kill)(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    assert _outcomes(out) == [("interrupted", True)] * 3
    # each session names the signal that stopped the batch (one to the batch alone
    # reaches the sessions as the batch's stop: it was on record as SIGINT)
    # (in the manifest's faults, or the events' reasons: a stiction test stopped)
    for m in sorted(out.glob("*/manifest.json")):
        reasons = [f.get("reason", "") for f in json.loads(m.read_text())["faults"]]
        reasons += [json.loads(ln).get("reason", "")
                    for ln in (m.parent / "events.jsonl").read_text().splitlines()]
        assert any(signal.Signals(sig).name in r for r in reasons), reasons
        assert not any("SIGINT" in r for r in reasons), reasons


@needs_script
def test_workers_stop_when_the_batch_process_is_killed(tmp_path):
    """SIGKILL of the parent (nothing can run there): each worker sees its parent gone at
    its next progress report and stops its session as a Ctrl-C does."""
    out = tmp_path / "out"
    proc = _start(out)
    _wait_for_sessions(out)
    proc.kill()
    proc.communicate(timeout=120)      # returns once the workers closed the pipes too
    assert _outcomes(out) == [("interrupted", True)] * 3
    # on record as the batch's loss, not as a SIGINT nobody sent (it was)
    for m in sorted(out.glob("*/manifest.json")):
        faults = json.loads(m.read_text())["faults"]
        assert [f["cause"] for f in faults] == ["batch"], faults
        assert "went away" in faults[0]["reason"]


def test_a_ctrl_c_in_the_stiction_test_is_an_interrupted_session(tmp_path):
    """Interrupted while the session calibrates: outcome 'interrupted', the machine
    aborted (it was recorded as 'calibration_failed', a safety fault)."""
    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import run_session
    from exoapp.session.samples import read_session

    ticks = {"n": 0}

    def abort():
        ticks["n"] += 1
        if ticks["n"] == 300:
            os.kill(os.getpid(), signal.SIGINT)
        return None

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      abort_calibration=abort)
    assert ticks["n"] >= 300 and res.outcome == "interrupted"
    d = read_session(res.directory)
    assert d.manifest["outcome"] == "interrupted" and d.manifest["ended_cleanly"]
    dests = [e["dest"] for e in d.events if e["kind"] == "transition"]
    assert dests[-1] == "aborted"
    # its ticks up to the interrupt are kept (stiction_rows.py), before the session's t = 0
    from exoapp.session.codes import State

    st, t = d.column("state"), d.column("t_s")
    assert len(d) >= 290 and (st == int(State.CALIBRATE_STICTION)).all()
    assert t[-1] < 0.0 and np.all(np.diff(t) > 0)


def test_a_ctrl_c_while_a_session_sets_up_is_recorded_as_interrupted(tmp_path):
    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import run_session
    from exoapp.session.samples import read_session

    def on_engine(engine):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                    on_engine=on_engine)
    (d,) = [read_session(p) for p in tmp_path.iterdir() if p.is_dir()]
    assert d.manifest["outcome"] == "interrupted" and d.manifest["ended_cleanly"]
