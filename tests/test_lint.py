"""The lint gate: ``ruff check`` with the project's rules (pyproject.toml ``[tool.ruff]``:
pyflakes - undefined and unused names, redefinitions -, syntax and statement errors, lines
of at most 100 characters) passes on the whole repository. ruff is in the test extras."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _ruff(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=120, check=False)


def test_the_repository_passes_the_lint_rules():
    r = _ruff(".")
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_the_rules_catch_an_undefined_name_and_a_long_line(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    return undefined_name\n\n\nx = '" + "a" * 120 + "'\n",
                   encoding="utf-8")
    r = _ruff("--config", str(REPO / "pyproject.toml"), str(bad), cwd=tmp_path)
    assert r.returncode == 1
    assert "F821" in r.stdout and "E501" in r.stdout
