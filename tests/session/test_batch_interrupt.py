"""Ctrl-C of a batch (`exoapp run`): clean at every moment, and it reaches every worker."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from exoapp.session import batch

SCRIPT = Path(sys.executable).with_name("exoapp")
needs_script = pytest.mark.skipif(not SCRIPT.exists(),
                                  reason="no exoapp console script beside this interpreter")


def _start(out: Path) -> subprocess.Popen:
    return subprocess.Popen([str(SCRIPT), "run", "quick_demo", "--subjects", "3", "--out",
                             str(out), "--quiet", "--no-report"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_a_sigint_while_a_worker_waits_for_its_session_is_noted_and_it_does_not_start(
        monkeypatch):
    """Between sessions a worker only notes a Ctrl-C (a KeyboardInterrupt inside
    multiprocessing's queue printed a traceback); its next session then does not start."""
    monkeypatch.setattr(batch, "_SIGINT_SEEN", False)
    old = signal.getsignal(signal.SIGINT)
    try:
        batch._init(None)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)                     # no KeyboardInterrupt: only noted
        assert batch._SIGINT_SEEN
        with pytest.raises(batch._NotStarted):
            batch._worker("/nonexistent/protocol.toml", None, 0, "/nonexistent", False, None)
        assert signal.getsignal(signal.SIGINT) is batch._note_sigint
    finally:
        signal.signal(signal.SIGINT, old)


@needs_script
@pytest.mark.parametrize("delay_s", [0.3, 1.5, 3.0, 4.5])
def test_ctrl_c_at_any_moment_of_a_batch_exits_130_without_a_traceback(tmp_path, delay_s):
    """The terminal's Ctrl-C (SIGINT to the process group) while the batch starts its
    forkserver, its pool, its workers or its sessions: one line, exit 130. (An interrupt
    inside the pool's start had left a worker unpickling a queue the parent had already
    dropped: a FileNotFoundError traceback after the 'interrupted' line.)"""
    proc = _start(tmp_path / "out")
    time.sleep(delay_s)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in out + err
    assert err.strip().splitlines()[-1].startswith("exoapp: interrupted")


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
