"""``exoapp profile list|show|check|preview|new``: exit codes and one-line errors."""

import json

import pytest

from exoapp.cli import main
from exoapp.profile.registry import ENV_VAR


def run(capsys, *args):
    rc = main(["profile", *args])
    out, err = capsys.readouterr()
    return rc, out, err


def one_error_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("exoapp: error: ") and "Traceback" not in err
    return lines[0]


@pytest.fixture(autouse=True)
def _no_env(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)


def test_list(capsys, tmp_path):
    (tmp_path / "broken.toml").write_text("[profile\n")
    (tmp_path / "mine.toml").write_text('[profile]\nmuscle = "vasti"\nrom_deg = [-90, -45]\n'
                                        '[force]\nformula = "1000"\n')
    rc, out, err = run(capsys, "list", "--profile-dir", str(tmp_path))
    assert rc == 0
    assert "table4_set1" in out and "(shipped)" in out and "example_pyramid" in out
    assert "mine" in out and "(--profile-dir)" in out
    warn = err.strip().splitlines()
    assert len(warn) == 1 and "broken.toml:1: not valid TOML" in warn[0]
    rc, out, _ = run(capsys, "list", "--json")
    data = json.loads(out)
    names = {p["name"]: p for p in data["profiles"]}
    assert names["table4_set1"]["kind"] == "toml" and names["example_pyramid"]["kind"] == \
        "python"


def test_env_path(capsys, tmp_path, monkeypatch):
    (tmp_path / "envprof.toml").write_text('[profile]\nmuscle = "vasti"\n'
                                           'rom_deg = [-90, -45]\n[force]\nformula = "1"\n')
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    rc, out, _ = run(capsys, "list")
    assert rc == 0 and "envprof" in out and f"({ENV_VAR})" in out


def test_show(capsys):
    rc, out, _ = run(capsys, "show", "table4_set6")
    assert rc == 0 and "200 + 300 * s" in out and "rectus_femoris 350.0 N" in out
    rc, out, _ = run(capsys, "show", "example_table")
    assert rc == 0 and "table (pchip)" in out and "set_step" in out
    rc, out, _ = run(capsys, "show", "example_pyramid")
    assert rc == 0 and "kind python" in out
    rc, _, err = run(capsys, "show", "table4_set66")
    assert rc == 2 and "unknown profile 'table4_set66'" in one_error_line(err)


def test_check(capsys):
    rc, out, err = run(capsys, "check", "table4_set1")
    assert rc == 0 and out.strip().endswith("OK") and err == ""
    rc, out, err = run(capsys, "check", "table4_set1", "--device", "thesis_rig",
                       "--angles", "5", "--speeds", "1")
    line = one_error_line(err)
    assert rc == 3 and "fails its check" in line and "15 of 15 points" in line
    assert out.count("[device]") == 12
    assert "... and 3 more (device; --json lists every point)" in out
    rc, out, _ = run(capsys, "check", "table4_set1", "--massless", "--no-device", "--json")
    data = json.loads(out)
    assert rc == 0 and data["ok"] and data["device"] is None and data["subject"] is None
    rc, _, err = run(capsys, "check", "example_two_muscle")
    assert rc == 3 and "one target muscle" in one_error_line(err)
    # a --param the profile does not declare, or outside its declared range, is bad input
    # naming the option (2), not a profile that fails its check (3)
    rc, _, err = run(capsys, "check", "example_eccentric", "--param", "base_N=9000")
    line = one_error_line(err)
    assert rc == 2 and "--param 'base_N=9000'" in line and "outside its range" in line
    for action in ("check", "preview"):
        rc, _, err = run(capsys, action, "table4_set1", "--param", "unknown=1")
        line = one_error_line(err)
        assert rc == 2 and "--param 'unknown=1'" in line and "unknown parameter" in line
    rc, _, err = run(capsys, "check", "example_eccentric", "--param", "base_N")
    assert rc == 2 and "expected NAME=NUMBER" in one_error_line(err)
    rc, _, err = run(capsys, "check", "table4_set1", "--device", "nowhere.toml")
    assert rc == 2 and "nowhere.toml" in one_error_line(err)
    rc, _, err = run(capsys, "check", "table4_set1", "--angles", "1")
    assert rc == 2 and "--angles" in one_error_line(err)


def test_preview(capsys, tmp_path):
    png = tmp_path / "p.png"
    rc, out, err = run(capsys, "preview", "table4_set7", "--plot", str(png))
    assert rc == 0 and png.read_bytes()[:4] == b"\x89PNG" and str(png) in out
    rc, out, _ = run(capsys, "preview", "table4_set7", "--device", "thesis_rig",
                     "--velocity-deg-s", "20")
    assert rc == 0 and "extending 20 deg/s" in out and "unattainable" in out
    rc, out2, _ = run(capsys, "preview", "table4_set7", "--device", "thesis_rig",
                      "--velocity", "20")            # the option's first name still works
    assert rc == 0 and out2 == out
    rc, _, err = run(capsys, "preview", "table4_set7", "--plot", str(tmp_path / "p.bmp"))
    assert rc == 2 and ".png" in one_error_line(err)


def test_preview_plot_never_replaces_a_file_silently(capsys, tmp_path):
    mine = tmp_path / "p.png"
    mine.write_bytes(b"my own picture")
    rc, out, err = run(capsys, "preview", "table4_set7", "--plot", str(mine))
    assert rc == 2 and out == "" and "--force" in one_error_line(err)
    assert f"--plot {mine} exists already" in err and mine.read_bytes() == b"my own picture"
    rc, out, err = run(capsys, "preview", "table4_set7", "--plot", str(tmp_path / "no" / "p.png"))
    assert rc == 2 and "no such directory" in one_error_line(err)
    rc, out, _ = run(capsys, "preview", "table4_set7", "--plot", str(mine), "--force")
    assert rc == 0 and mine.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("args, words", [
    (["--rep", "1000"], "argument --rep: '1000' must be in 0..999"),
    (["--rep", "-1"], "argument --rep: '-1' must be >= 0"),
    (["--set", "100"], "argument --set: '100' must be in 0..99"),
    (["--set", "1000000000"], "argument --set: '1000000000' must be in 0..99"),
])
def test_preview_rep_and_set_within_what_a_protocol_can_run(args, words, capsys):
    """A protocol runs a profile for at most 1000 repetitions a set, as one of at most 100
    sets; --rep/--set 1e9 were accepted and evaluated."""
    rc, out, err = run(capsys, "preview", "table4_set7", *args)
    assert rc == 2 and out == "" and words in err and len(err.strip().splitlines()) == 1
    rc, _, _ = run(capsys, "preview", "table4_set7", "--rep", "999", "--set", "99")
    assert rc == 0


def test_new_toml_and_python(capsys, tmp_path):
    rc, out, _ = run(capsys, "new", "my_first", "--dir", str(tmp_path))
    path = tmp_path / "my_first.toml"
    assert rc == 0 and path.is_file() and "wrote" in out
    text = path.read_text()
    assert text.count("#") > 10                                # commented
    rc, out, _ = run(capsys, "check", str(path))
    assert rc == 0 and "OK" in out
    rc, _, err = run(capsys, "new", "my_first", "--dir", str(tmp_path))
    assert rc == 2 and "exists" in one_error_line(err)
    rc, _, _ = run(capsys, "new", "my_first", "--dir", str(tmp_path), "--force",
                   "--muscle", "vasti")
    assert rc == 0 and 'muscle = "vasti"' in path.read_text()
    rc, _, _ = run(capsys, "new", "my_py", "--dir", str(tmp_path), "--python")
    assert rc == 0
    rc, out, _ = run(capsys, "check", str(tmp_path / "my_py.py"))
    assert rc == 0 and "OK" in out
    rc, out, _ = run(capsys, "list", "--profile-dir", str(tmp_path))
    assert "my_first" in out and "my_py" in out
    rc, _, err = run(capsys, "new", "bad name", "--dir", str(tmp_path))
    assert rc == 2 and "profile name" in one_error_line(err)
    rc, _, err = run(capsys, "new", "x", "--dir", str(tmp_path), "--muscle", "deltoid")
    assert rc == 2 and "unknown muscle 'deltoid'" in one_error_line(err)


def test_usage_error_is_one_line(capsys):
    rc, _, err = run(capsys, "check")
    assert rc == 2 and len(err.strip().splitlines()) == 1


def test_a_bad_profile_dir_or_path_entry_is_refused_naming_it(capsys, tmp_path, monkeypatch):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for action in ("check", "preview", "show"):
        for bad, what in ((tmp_path / "nowhere", "no such directory"),
                          (a_file, "not a directory")):
            rc, _, err = run(capsys, action, "table4_set1", "--profile-dir", str(bad))
            line = one_error_line(err)
            assert rc == 2 and f"--profile-dir {bad}: {what}" in line, line
    monkeypatch.setenv(ENV_VAR, f"{tmp_path}:{tmp_path / 'nowhere'}")
    for action in ("check", "preview", "show"):
        rc, _, err = run(capsys, action, "table4_set1")
        line = one_error_line(err)
        assert rc == 2 and f"{ENV_VAR} entry '{tmp_path / 'nowhere'}'" in line, line
    # `profile list` is where the search path is diagnosed: a warning, not an error
    rc, out, err = run(capsys, "list")
    assert rc == 0 and "table4_set1" in out and "nowhere" in err
