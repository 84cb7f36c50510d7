"""The headless core never imports textual (DESIGN.md, layers)."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
import exoapp, exoapp.errors
import exoapp.model.device, exoapp.model.muscles, exoapp.model.leg
import exoapp.optimize.inverse, exoapp.optimize.bank
import exoapp.io.registry, exoapp.io.sim_backend
import exoapp.control.loop, exoapp.control.calibration, exoapp.control.safety
import exoapp.session, exoapp.session.process, exoapp.session.run, exoapp.session.report
import exoapp.session.states, exoapp.session.protocol, exoapp.session.engine
import exoapp.cli
from exoapp.cli import build_parser, main
build_parser()                       # every sub-command registers, tui included
assert main(["--version"]) == 0
assert main(["session", "diagram"]) == 0
import exoapp.tui, exoapp.tui.link, exoapp.tui.view, exoapp.tui.raster, exoapp.tui.keys
import exoapp.tui.calib_job
bad = sorted(m for m in sys.modules if m == "textual" or m.startswith("textual."))
assert not bad, bad
print("ok")
"""


def test_headless_core_and_cli_do_not_import_textual():
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("ok")


def test_exoapp_without_a_terminal_prints_help():
    r = subprocess.run([sys.executable, "-m", "exoapp.cli"], capture_output=True,
                       text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 0
    assert "usage: exoapp" in r.stdout and "tui" in r.stdout


def test_tui_refuses_without_a_terminal():
    r = subprocess.run([sys.executable, "-m", "exoapp.cli", "tui"], capture_output=True,
                       text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2
    assert r.stderr.strip() == ("exoapp: error: exoapp tui needs a terminal (stdin and "
                                "stdout must be a TTY)")
