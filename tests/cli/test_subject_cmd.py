"""``exoapp subject list|show``."""

import json

import pytest

from exoapp.cli import main


def test_subject_list_and_show(capsys):
    assert main(["subject", "list"]) == 0
    assert capsys.readouterr().out.split()[0] == "thesis"
    assert main(["subject", "show", "thesis", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["name"] == "thesis" and d["joints"]["damping_Nms_rad"] == 0.3
    assert d["shank"]["mass_kg"] == 3.5
    # shank + foot about the knee (parallel axes): I + m a^2 terms of Table 2
    assert d["knee_inertia_kgm2"] == pytest.approx(0.556, abs=0.005)
    assert main(["subject", "show", "thesis"]) == 0
    assert "passive joint viscosity: 0.3 N m s/rad" in capsys.readouterr().out


def test_subject_show_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[joints]\ndamping_Nms_rad = -1\n')
    assert main(["subject", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert main(["subject", "show", "nope"]) == 2
    assert "shipped subjects" in capsys.readouterr().err
