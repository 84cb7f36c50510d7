"""``exoapp protocol list|check``: a protocol validated as ``exoapp run`` validates it,
nothing run or written."""

from __future__ import annotations

import json

from exoapp.cli import main


def test_list_names_the_shipped_protocols(capsys):
    assert main(["protocol", "list"]) == 0
    out = capsys.readouterr().out
    assert "thesis_table4" in out and "quick_demo" in out


def test_check_shows_what_runs_and_writes_nothing(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["protocol", "check", "thesis_table4"]) == 0
    out = capsys.readouterr().out
    assert "protocol thesis_table4: ok" in out and "100 repetitions" in out
    assert "   10  table4_set3            indirect   10" in out
    # the protocol's own labels are shown (set 10's), the default ones are not
    assert "label: set 3 repeated, indirect control" in out and out.count("label:") == 1
    assert "crossover_rad_s = 90.0" in out and "0.1 x MVC for 0.5 s" in out
    assert list(tmp_path.iterdir()) == []            # no sessions/ directory, nothing
    assert main(["protocol", "check", "quick_demo", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["name"] == "quick_demo" and len(d["sets"]) == 2
    assert d["controller"]["params"]["kp_V_N"] > 0     # the gains as they will run


def test_check_refuses_what_run_refuses_in_one_line(capsys, tmp_path):
    bad = tmp_path / "p.toml"
    src = (tmp_path / "p.toml")
    from exoapp.session.protocol import PROTOCOLS_DIR
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    src.write_text(text.replace("threshold_frac_mvc = 0.05", "threshold_frac_mvc = 5"))
    assert main(["protocol", "check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(bad) in err and "threshold_frac_mvc" in err and len(err.splitlines()) == 1
    # a hardware backend whose driver is missing: refused as `run --backend` refuses it
    assert main(["protocol", "check", "quick_demo", "--backend", "bogus"]) == 2
    assert "unknown backend" in capsys.readouterr().err


def test_check_and_run_say_an_empty_protocol_is_empty(capsys, tmp_path, monkeypatch):
    """They said "key 'name': missing key" for a file with nothing (or only comments)."""
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "todo.toml"
    f.write_text("# to be written\n")
    for argv in (["protocol", "check", str(f)], ["protocol", "check", str(f), "--backend",
                                                 "sim"], ["run", str(f), "--quiet"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert f"{f}: empty protocol: the file defines nothing" in err and "name" in err
        assert "missing key" not in err
    assert [p.name for p in tmp_path.iterdir()] == ["todo.toml"]   # nothing written


def test_the_docs_minimal_protocol_checks(capsys, tmp_path):
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocols.md").read_text()
    f = tmp_path / "rf_two_sets.toml"
    f.write_text(doc.split("```toml", 1)[1].split("```", 1)[0])
    assert main(["protocol", "check", str(f)]) == 0
    out = capsys.readouterr().out
    assert "protocol rf_two_sets: ok" in out and "indirect" in out
