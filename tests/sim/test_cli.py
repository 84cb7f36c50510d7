"""``exoapp sim ...`` command line."""

import json

import pytest

from exoapp.cli import main


def test_step_response_prints_and_plots(tmp_path, capsys):
    png = tmp_path / "fig4.png"
    assert main(["sim", "step-response", "--voltage", "10", "7", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "t63" in out and "10.00" in out and "7.00" in out
    assert png.stat().st_size > 1000


def test_step_response_json(capsys):
    assert main(["sim", "step-response", "--voltage", "10", "--device", "thesis_rig",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["device"] == "thesis_rig" and 0.08 < d["steps"][0]["t63_s"] < 0.12


def test_sweep(tmp_path, capsys):
    png = tmp_path / "fig5.png"
    assert main(["sim", "sweep", "--freq", "1", "--cycles", "1", "--plot", str(png)]) == 0
    assert "1st harm" in capsys.readouterr().out and png.exists()


def test_subject_force(tmp_path, capsys):
    png = tmp_path / "subj.png"
    assert main(["sim", "subject", "--force", "200", "--reps", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    run = d["runs"][0]
    assert run["repetitions"] == 1 and run["force_N"] == 200
    assert main(["sim", "subject", "--torque", "40", "--reps", "1", "--plot", str(png)]) == 0
    assert png.exists()


def test_subject_profile(capsys):
    assert main(["sim", "subject", "--profile", "table4_set1", "--reps", "1"]) == 0
    assert "table4_set1" in capsys.readouterr().out


def test_subject_profile_loads_the_leg_with_a_rod_sensor_too(capsys):
    """sim_rig_pfc measures the rod, not the knee: the profile's load is planned at the
    knee the rod gives (it used to fall to zero without a knee reading)."""
    forces = {}
    for dev in ("sim_rig", "sim_rig_pfc"):
        assert main(["sim", "subject", "--device", dev, "--profile", "table4_set3",
                     "--reps", "1", "--json"]) == 0
        forces[dev] = json.loads(capsys.readouterr().out)["runs"][0]["mean_target_force_N"]
    assert forces["sim_rig_pfc"] == pytest.approx(forces["sim_rig"], rel=0.15)
    assert forces["sim_rig_pfc"] > 300


def test_errors_are_one_line(capsys):
    assert main(["sim", "subject", "--reps", "0"]) == 2
    err = capsys.readouterr().err
    assert "error: argument --reps: '0' must be >= 1" in err and len(err.splitlines()) == 1
    assert main(["sim", "sweep", "--freq", "0"]) == 2
    err = capsys.readouterr().err
    assert "error: argument --freq: '0' must be > 0" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("action", [["step-response"], ["sweep", "--cycles", "1"],
                                    ["subject", "--reps", "1"]])
def test_plot_never_replaces_a_file_silently(action, tmp_path, capsys):
    """--plot over an existing file was replaced; refused unless --overwrite (sim
    subject's --force is a force), and a missing directory is said before the run."""
    mine = tmp_path / "mine.png"
    mine.write_bytes(b"my own picture")
    assert main(["sim", *action, "--plot", str(mine)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and f"--plot {mine} exists already" in err
    assert "--overwrite" in err and mine.read_bytes() == b"my own picture"
    nowhere = tmp_path / "no" / "f.png"
    assert main(["sim", *action, "--plot", str(nowhere)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and f"--plot {nowhere}: no such directory" in err
    assert main(["sim", *action, "--plot", str(mine), "--overwrite"]) == 0
    assert mine.read_bytes()[:4] == b"\x89PNG"
