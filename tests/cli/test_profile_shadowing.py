"""A profile name that shadows another is said, never silent: `profile new` refuses a
shipped profile's name (unless --force), and `protocol check` and `run` warn (one line,
naming the file used and the one shadowed) when a set's profile is such a name. An
unknown profile name says where names are looked up."""

from __future__ import annotations

from pathlib import Path

import pytest

from exoapp.cli import main
from exoapp.session._resolve import reset_discovery_cache
from exoapp.session.protocol import PROTOCOLS_DIR, load_protocol

SHIPPED = Path(__file__).resolve().parents[2] / "profiles" / "table4_set1.toml"


@pytest.fixture(autouse=True)
def _fresh_discovery():
    reset_discovery_cache()
    yield
    reset_discovery_cache()


def test_profile_new_refuses_a_shipped_profiles_name(tmp_path, capsys):
    d = tmp_path / "profiles"
    d.mkdir()
    assert main(["profile", "new", "table4_set1", "--dir", str(d)]) == 2
    err = capsys.readouterr().err
    assert "table4_set1" in err and str(SHIPPED) in err and "--force" in err
    assert list(d.iterdir()) == []
    assert main(["profile", "new", "table4_set1", "--dir", str(d), "--force"]) == 0
    assert (d / "table4_set1.toml").is_file()
    assert main(["profile", "new", "my_table4", "--dir", str(d)]) == 0   # a new name: fine


def _shadowing_protocol(tmp_path, capsys) -> Path:
    d = tmp_path / "mine"
    d.mkdir()
    assert main(["profile", "new", "table4_set1", "--dir", str(d), "--force"]) == 0
    capsys.readouterr()
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text('profile_dirs = ["mine"]\n' + text)
    return f


def test_protocol_check_and_run_warn_of_a_shadowed_profile_name(tmp_path, capsys):
    f = _shadowing_protocol(tmp_path, capsys)
    p = load_protocol(f)
    assert p.sets[0].profile_origin == str(tmp_path / "mine" / "table4_set1.toml")
    assert main(["protocol", "check", str(f)]) == 0
    warn = [x for x in capsys.readouterr().out.splitlines() if "warning:" in x]
    assert len(warn) == 1, warn
    assert "'table4_set1' (sets[0])" in warn[0]
    assert f"is {tmp_path / 'mine' / 'table4_set1.toml'} (the protocol's profile_dirs)" \
        in warn[0] and f"shadows {SHIPPED}" in warn[0]
    # `run` says it before anything runs (here it then stops at its --out check)
    out = tmp_path / "out"
    out.mkdir()
    (out / "x_S01_s0").mkdir()
    (out / "x_S01_s0" / "manifest.json").write_text("{}")
    assert main(["run", str(f), "--out", str(out), "--quiet", "--no-report"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert any("already holds" in x for x in err), err
    assert any(x.startswith("exoapp: warning: profile 'table4_set1'") for x in err), err


def test_no_warning_without_shadowing(capsys):
    assert main(["protocol", "check", "quick_demo"]) == 0
    assert "warning" not in capsys.readouterr().out


def test_an_unknown_profile_says_where_names_are_looked_up(capsys):
    assert main(["profile", "show", "rf_late_extension_nowhere"]) == 2
    err = capsys.readouterr().err
    assert "unknown profile" in err and "--profile-dir" in err
    assert "EXOAPP_PROFILE_PATH" in err and "profile_dirs" in err
    assert len(err.strip().splitlines()) == 1
