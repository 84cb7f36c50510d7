import json
import math

import pytest

from exoapp.cli import main


def run(capsys, *args):
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def test_solve_reproduces_seed_sanity_values(capsys):
    rc, out, err = run(capsys, "solve", "--muscle", "rectus_femoris", "--force", "200",
                       "--knee", str(-math.pi / 2), "--json")
    assert rc == 0
    o = json.loads(out)
    assert o["status"] == "ok"
    assert o["muscle_torque_Nm"]["knee"] == pytest.approx(-127.8, abs=0.1)
    assert o["muscle_forces_N"]["vasti"] == pytest.approx(4790, abs=10)
    assert set(o) >= {"muscle", "desired_force_N", "achieved_force_N", "status",
                      "constrained_joints", "muscle_torque_Nm", "passive_torque_Nm",
                      "actuator", "muscle_forces_N"}
    assert set(o["actuator"]) == {"joint", "torque_Nm", "force_N", "device_range_N",
                                  "beyond_device"}
    assert o["actuator"]["beyond_device"] is False
    # quasi-static balance: muscle + actuator + passive = 0 at the knee
    k = o["muscle_torque_Nm"]["knee"] + o["actuator"]["torque_Nm"] + o["passive_torque_Nm"]["knee"]
    assert k == pytest.approx(0, abs=1e-9)
    assert o["actuator"]["force_N"] is not None and math.isfinite(o["actuator"]["force_N"])


def test_solve_human_output_and_iterative(capsys):
    rc, out, _ = run(capsys, "solve", "--muscle", "rectus_femoris", "--force", "375",
                     "--knee", "-1.5708", "--method", "iterative")
    assert rc == 0 and "rectus_femoris" in out and "achieved 375.00 N" in out


def test_unattainable_exit_code(capsys):
    rc, out, _ = run(capsys, "solve", "--muscle", "rectus_femoris", "--force", "5000",
                     "--knee", "-1.0", "--json")
    assert rc == 3 and json.loads(out)["status"] == "unattainable"


@pytest.mark.parametrize("args, needle", [
    (["--muscle", "deltoid", "--force", "1", "--knee", "-1"], "unknown muscle 'deltoid'"),
    (["--muscle", "rectus_femoris", "--force", "nan", "--knee", "-1"], "not a finite"),
    (["--muscle", "rectus_femoris", "--force", "1", "--knee", "inf"], "not a finite"),
    (["--muscle", "rectus_femoris", "--force", "1", "--knee", "1.5"], "knee angle 1.5"),
    (["--muscle", "rectus_femoris", "--force", "1"], "missing --knee"),
    (["--muscle", "rectus_femoris", "--force", "1", "--knee", "-1", "--joints", "elbow"],
     "constrained joints"),
])
def test_bad_input_one_line_error(capsys, args, needle):
    rc, out, err = run(capsys, "solve", *args)
    assert rc != 0 and needle in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_malformed_model_and_subject_files(capsys, tmp_path):
    bad = tmp_path / "model.toml"
    bad.write_text("name = 'x'\n[joints]\n")
    rc, _, err = run(capsys, "solve", "--muscle", "vasti", "--force", "1", "--knee", "-1",
                     "--model", str(bad))
    assert rc == 2 and str(bad) in err and len(err.strip().splitlines()) == 1
    subj = tmp_path / "subject.toml"
    subj.write_text("this is not toml = = \n")
    rc, _, err = run(capsys, "solve", "--muscle", "vasti", "--force", "1", "--knee", "-1",
                     "--subject", str(subj))
    assert rc == 2 and str(subj) in err and len(err.strip().splitlines()) == 1


def test_batch(capsys, tmp_path):
    f = tmp_path / "in.csv"
    f.write_text("muscle,force,hip,knee,ankle,knee_velocity\n"
                 "rectus_femoris,200,0,-1.5708,0,0\nvasti,1000,0,-1.0,0,0.3\n")
    rc, out, _ = run(capsys, "solve", "--batch", str(f))
    lines = [json.loads(x) for x in out.splitlines()]
    assert rc == 0 and [x["muscle"] for x in lines] == ["rectus_femoris", "vasti"]
    assert lines[1]["achieved_force_N"] == pytest.approx(1000)
    f.write_text("muscle,force,knee\nrectus_femoris,abc,-1\n")
    rc, out, err = run(capsys, "solve", "--batch", str(f))
    assert rc == 2 and f"{f}:2" in err and "'force'" in err and out == ""
    # 1e200 rad/s was solved to NaN and crashed the JSON output (internal error, exit 1)
    f.write_text("muscle,force,knee,knee_velocity\nrectus_femoris,375,-1.57,1e200\n")
    rc, out, err = run(capsys, "solve", "--batch", str(f))
    assert rc == 2 and f"{f}:2" in err and "not a plausible knee velocity" in err
    assert out == "" and "Traceback" not in err


def test_model_show_and_check(capsys):
    rc, out, _ = run(capsys, "model", "show", "--knee", "-1.5708")
    assert rc == 0 and "rectus_femoris" in out and "-161.43" in out
    rc, out, _ = run(capsys, "model", "check", "thesis")
    assert rc == 0 and "warning: muscles.rectus_femoris.hip" in out


def test_a_cylinder_force_beyond_the_device_is_flagged(capsys):
    argv = ["solve", "--muscle", "rectus_femoris", "--knee", "-1.5708", "--force", "375"]
    assert main(argv + ["--device", "thesis_rig"]) == 3        # 1-1/16 in bore: ~222 N
    out = capsys.readouterr().out
    assert "[ok]" in out and "beyond the device: -222..222 N" in out
    assert main(argv) == 0                                      # sim_rig can
    assert "beyond" not in capsys.readouterr().out
