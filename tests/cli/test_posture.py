"""Every posture-dependent check and command uses the posture the sessions run in (seated:
hip flexed 90 deg, :data:`exoapp.model.leg.SEATED_HIP_RAD`) unless told otherwise, and
says which posture it assumed. They used hip 0 (standing) while every session runs
seated: `solve` at knee -1.5 gave 143.6 N m (seated: 127.8) and the protocol check judged
table4_set5's cylinder force at -1547.7 N (seated: -1416.4 N)."""

from __future__ import annotations

import json
import math

import pytest

from exoapp.cli import main
from exoapp.model.leg import SEATED_HIP_RAD
from exoapp.session import engine
from exoapp.session.protocol import PROTOCOLS_DIR, load_protocol


def test_the_seated_hip_lives_in_the_model_layer_and_the_session_uses_it():
    assert SEATED_HIP_RAD == pytest.approx(math.pi / 2)
    assert engine.SEATED_HIP_RAD is SEATED_HIP_RAD          # re-exported


def _protocol(tmp_path, force_limit_N: float):
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    text = text.replace('[limits]\n', f'[limits]\nmax_force_N = {force_limit_N}\n')
    text = text.replace('profile = "table4_set1"', 'profile = "table4_set5"')
    f = tmp_path / "p.toml"
    f.write_text(text)
    return f


def test_the_protocol_check_judges_the_profile_in_the_sessions_posture(tmp_path, capsys):
    """table4_set5 needs -1416 N of cylinder force seated, -1548 N standing: a protocol
    capped at 1480 N runs it seated, and the check agrees (it refused it at hip 0)."""
    p = load_protocol(_protocol(tmp_path, 1480.0))
    assert p.limits.max_force_N == 1480.0 and p.sets[0].profile == "table4_set5"
    assert main(["protocol", "check", str(_protocol(tmp_path, 1400.0))]) == 2
    assert "not feasible" in capsys.readouterr().err


def test_solve_defaults_to_the_seated_posture_and_says_so(capsys):
    argv = ["solve", "--muscle", "rectus_femoris", "--force", "200", "--knee", "-1.5"]
    assert main(argv + ["--json"]) == 0
    seated = json.loads(capsys.readouterr().out)
    assert seated["posture_rad"]["hip"] == pytest.approx(math.pi / 2)
    assert seated["actuator"]["torque_Nm"] == pytest.approx(127.8, abs=0.05)
    assert main(argv + ["--hip", "0", "--json"]) == 0
    standing = json.loads(capsys.readouterr().out)
    assert standing["actuator"]["torque_Nm"] == pytest.approx(143.6, abs=0.05)
    assert main(argv) == 0
    assert "posture   hip 1.5708 (seated, as a session), knee -1.5000" in capsys.readouterr().out


def test_profile_check_and_preview_default_to_the_seated_posture_and_say_so(capsys):
    assert main(["profile", "check", "table4_set5"]) == 0
    out = capsys.readouterr().out
    assert "posture hip 90.0 deg (seated, as a session), ankle 0.0 deg" in out
    assert "peak cylinder force -1416.4 N" in out
    assert main(["profile", "check", "table4_set5", "--hip", "0"]) == 0
    out = capsys.readouterr().out
    assert "posture hip 0.0 deg (standing)" in out and "-1547.7 N" in out
    assert main(["profile", "check", "table4_set5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["posture_rad"]["hip"] == pytest.approx(
        math.pi / 2)
    assert main(["profile", "preview", "table4_set5"]) == 0
    assert "(seated, as a session)" in capsys.readouterr().out.splitlines()[0]


def test_model_show_and_bank_build_default_to_the_seated_posture(capsys, tmp_path):
    assert main(["model", "show"]) == 0
    out = capsys.readouterr().out
    assert "posture (rad): hip 1.5708 (seated, as a session), knee -1.5708" in out
    seated = tmp_path / "seated.json"
    assert main(["bank", "build", "--force", "200", "--velocities", "0", "--out",
                 str(seated)]) == 0
    assert "posture: hip 1.5708 rad (seated, as a session)" in capsys.readouterr().out
    standing = tmp_path / "standing.json"
    assert main(["bank", "build", "--force", "200", "--velocities", "0", "--hip", "0",
                 "--out", str(standing), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["posture_rad"] == {"hip": 0.0, "ankle": 0.0}
    a, b = (json.loads(f.read_text())["coeffs"][0][-1] for f in (seated, standing))
    assert a != pytest.approx(b, rel=1e-3)           # the posture is in the forces
