"""The console in a real terminal, as a new user would try it: ``exoapp`` in a detached
tmux session of 160x48, keys sent with ``send-keys``, the screen read with
``capture-pane``. Skipped where tmux is not installed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from exoapp.session.samples import read_session
from tests.tui.conftest import long_quick_demo

TMUX = shutil.which("tmux")
pytestmark = pytest.mark.skipif(TMUX is None, reason="tmux is not installed")
EXOAPP = Path(sys.executable).with_name("exoapp")


class Term:
    """A detached tmux session on a private server (own socket, no user config)."""

    def __init__(self, cmd: str, cwd: Path, size=(160, 48)) -> None:
        self.name = f"exoapp-test-{uuid.uuid4().hex[:8]}"
        self.base = [TMUX, "-L", self.name, "-f", "/dev/null"]
        # an explicit environment: the test process's C-level environ can carry
        # COLUMNS=80/LINES=24 (not visible in os.environ), which would size the app
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
        subprocess.run([*self.base, "new-session", "-d", "-s", self.name,
                        "-x", str(size[0]), "-y", str(size[1]), "-c", str(cwd),
                        cmd], check=True, env=env)
        self.pid = int(self.tmux("display", "-p", "-t", self.name, "#{pane_pid}").strip())
        got = self.tmux("display", "-p", "-t", self.name, "#{window_width}x"
                        "#{window_height}").strip()
        assert got == f"{size[0]}x{size[1]}", got

    def tmux(self, *args: str) -> str:
        return subprocess.run([*self.base, *args], capture_output=True, text=True).stdout

    def screen(self) -> str:
        return self.tmux("capture-pane", "-p", "-t", self.name)

    def keys(self, *keys: str) -> None:
        subprocess.run([*self.base, "send-keys", "-t", self.name, *keys], check=True)

    def wait(self, *texts: str, timeout: float = 30.0) -> str:
        t0 = time.monotonic()
        while True:
            s = self.screen()
            for t in texts:
                if t in s:
                    return t
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"none of {texts} on screen after {timeout} s:\n{s}")
            time.sleep(0.2)

    def alive(self) -> bool:
        return os.path.exists(f"/proc/{self.pid}") and \
            "zombie" not in Path(f"/proc/{self.pid}/status").read_text(errors="ignore")

    def kill(self) -> None:
        self.tmux("kill-server")


@pytest.fixture
def term_factory():
    made = []

    def make(cmd, cwd):
        t = Term(cmd, cwd)
        made.append(t)
        return t
    yield make
    for t in made:
        t.kill()


def _one_session(base: Path) -> Path:
    found = [p for p in base.iterdir() if (p / "manifest.json").is_file()]
    assert len(found) == 1, list(base.iterdir())
    return found[0]


def test_exoapp_alone_opens_the_console_and_closing_the_terminal_stops_cleanly(
        term_factory, tmp_path):
    term = term_factory(f"exec {EXOAPP}", tmp_path)      # no arguments, a terminal
    term.wait("exoapp operator console: set-up", timeout=40)
    assert "E-STOP: ctrl+e or !" in term.screen()
    term.keys("Enter")                                   # quick_demo as it ships
    term.wait("calibration: device sim_rig", timeout=30)
    term.keys("c")
    term.wait("READY", timeout=10)
    term.keys("s")                                       # real time: stiction test, dither
    term.wait("WAIT EMG", "FAULT", "ENDED", "summary:", timeout=60)
    term.keys("C-e")
    term.wait("EMERGENCY STOP", timeout=10)
    term.wait("FAULT", "summary:", timeout=10)
    term.kill()                                          # the terminal goes away: SIGHUP
    t0 = time.monotonic()
    while term.alive() and time.monotonic() - t0 < 30:
        time.sleep(0.2)
    assert not term.alive(), "the console did not exit after SIGHUP"
    d = _one_session(tmp_path / "sessions")
    s = read_session(d)
    assert s.complete, f"recording not closed cleanly: {d}"
    assert s.manifest.get("outcome") in ("fault", "aborted", "calibration_failed"), \
        s.manifest.get("outcome")


def test_tracking_estop_reset_and_quit_in_a_terminal(term_factory, tmp_path):
    data = tmp_path / "data"
    proto = long_quick_demo(tmp_path)
    term = term_factory(f"{EXOAPP} tui --lockstep --protocol {proto} --out {data}; "
                        "echo EXIT=$?; sleep 60", tmp_path)
    term.wait("exoapp operator console: set-up", timeout=40)
    term.keys("Enter")
    term.wait("calibration: device sim_rig", timeout=30)
    term.keys("c")
    term.wait("READY", timeout=10)
    term.keys("s")
    term.wait("let the subject start", timeout=60)
    term.keys("s")
    term.wait("TRACK", timeout=30)
    screen = term.screen()
    for title in ("actuator force (N)", "target muscle force (N)", "knee angle (rad",
                  "EMG envelope (x MVC)", "lockstep 500 Hz", "x real time", "set 1/2"):
        assert title in screen, title
    (tmp_path / "session_screen.txt").write_text(screen, encoding="utf-8")
    term.keys("C-e")
    term.wait("FAULT (external)", timeout=10)
    t0 = time.monotonic()          # r is refused while the vented leg still swings
    while "fault reset. s: restart the set" not in term.screen():
        assert time.monotonic() - t0 < 20, term.screen()
        term.keys("r")
        time.sleep(1.0)
    term.keys("C-q")
    term.wait("Stop and quit", timeout=10)
    term.keys("y")
    term.wait("EXIT=0", timeout=30)
    assert "data in" in term.screen()
    s = read_session(_one_session(data))
    assert s.complete


def test_quit_after_a_fault_exits_as_exoapp_run_does(term_factory, tmp_path):
    # e-stop during tracking, then quit without a reset: the session ends in a fault, and
    # the console exits 4 (README "Exit status"); a reset and quit (above) exits 0
    data = tmp_path / "data"
    proto = long_quick_demo(tmp_path)
    term = term_factory(f"{EXOAPP} tui --lockstep --protocol {proto} --out {data}; "
                        "echo EXIT=$?; sleep 60", tmp_path)
    term.wait("exoapp operator console: set-up", timeout=40)
    term.keys("Enter")
    term.wait("calibration: device sim_rig", timeout=30)
    term.keys("c")
    term.wait("READY", timeout=10)
    term.keys("s")
    term.wait("let the subject start", timeout=60)
    term.keys("s")
    term.wait("TRACK", timeout=30)
    term.keys("C-e")
    term.wait("FAULT (external)", timeout=10)
    term.keys("C-q")
    term.wait("Stop and quit", timeout=10)
    term.keys("y")
    term.wait("EXIT=", timeout=30)
    screen = term.screen()
    assert "EXIT=4" in screen and "session fault: data in" in screen, screen
    s = read_session(_one_session(data))
    assert s.complete and s.manifest.get("outcome") == "fault"
