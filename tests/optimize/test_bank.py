import json
import math

import pytest

from exoapp.cli import main
from exoapp.errors import ConfigError
from exoapp.model.device import load_device
from exoapp.model.leg import LegModel
from exoapp.model.subject import load_subject
from exoapp.optimize.bank import BankKey, build_bank, load_bank, save_bank
from exoapp.optimize.inverse import InverseSolver

KEY = BankKey("model", "subject", "device", "profile")


@pytest.fixture(scope="module")
def bank(model):
    inv = InverseSolver(model, LegModel(load_subject()))
    dev = load_device()
    prof = lambda knee, vel: 200 + 300 * (knee + math.pi / 2) / (math.pi / 4)  # noqa: E731
    return build_bank(inv, dev.linkage, "rectus_femoris", prof, KEY,
                      velocities_rad_s=(-0.5, 0.0, 0.5)), inv, dev, prof


def test_fit_is_close_to_exact_and_lookup_modes(bank):
    b, inv, dev, prof = bank
    peak = max(abs(b.lookup(k, 0.0)) for k in (-math.pi / 2, -1.2, -math.pi / 4))
    assert max(b.worst_error_N) < 0.02 * peak  # a 4th-order fit is good to ~1 %
    for knee in (-1.5, -1.2, -0.9):
        for vel in (-0.5, 0.0, 0.5):
            r = inv.solve("rectus_femoris", prof(knee, vel), [0, knee, 0], [0, vel, 0])
            exact = dev.linkage.force_from_torque(knee, r.actuator_torque_Nm)
            assert b.lookup(knee, vel) == pytest.approx(exact, abs=max(b.worst_error_N) + 1e-6)
    # nearest picks a grid velocity, interp blends between neighbours
    assert b.lookup(-1.2, 0.2) == b.lookup(-1.2, 0.0)
    mid = b.lookup(-1.2, 0.25, mode="interp")
    assert mid == pytest.approx(0.5 * (b.lookup(-1.2, 0.0) + b.lookup(-1.2, 0.5)))


def test_save_load_and_stale_refusal(bank, tmp_path):
    b = bank[0]
    p = tmp_path / "bank.json"
    save_bank(b, p)
    again = load_bank(p, expect=KEY)
    assert again.coeffs == b.coeffs
    with pytest.raises(ConfigError, match="stale force bank: built for another device"):
        load_bank(p, expect=BankKey("model", "subject", "other", "profile"))
    p.write_text("{}")
    with pytest.raises(ConfigError, match="not a bank file"):
        load_bank(p)
    d = b.to_json()
    d["coeffs"] = d["coeffs"][:1]
    p.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="does not match"):
        load_bank(p)


def test_bank_cli(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bank", "build", "--force", "375", "--out", str(out),
                 "--velocities", "0,0.3"]) == 0
    assert "worst fit error" in capsys.readouterr().out
    assert main(["bank", "show", str(out)]) == 0
    assert "375" in capsys.readouterr().out
    assert main(["bank", "build", "--force", "375", "--out", str(out),
                 "--velocities", "a,b"]) == 2
    assert "--velocities" in capsys.readouterr().err
    # an existing file is never replaced silently (checked before the build)
    before = out.read_text()
    assert main(["bank", "build", "--force", "300", "--out", str(out),
                 "--velocities", "0,0.3"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out) in err and "--overwrite" in err
    assert out.read_text() == before
    assert main(["bank", "build", "--force", "300", "--out", str(out),
                 "--velocities", "0,0.3", "--overwrite"]) == 0
    assert out.read_text() != before


@pytest.mark.parametrize("argv, code, words", [
    # -5 N and 1e9 N were built (exit 0); 1e9 was labelled "constant 1e+09 N" though the
    # fit is of the saturated force (rectus_femoris' f_max is 1000 N); as `exoapp solve`:
    # a negative force is bad input (2), a force beyond f_max unattainable (3)
    (["--force", "-5"], 2, "argument --force: '-5' must be >= 0"),
    (["--force", "1e9"], 3, "--force 1e+09: unattainable, rectus_femoris pulls at most its "
                            "f_max 1000 N"),
    (["--force", "375", "--velocities", "0,1e9"], 2, "--velocities 1e+09"),
    (["--force", "375", "--velocities", "-7"], 2, "--velocities -7"),
])
def test_bank_build_refuses_implausible_values(argv, code, words, tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bank", "build", *argv, "--out", str(out)]) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert not out.exists()


def test_bank_build_accepts_f_max_itself(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bank", "build", "--force", "1000", "--out", str(out),
                 "--velocities=-6.28,0"]) == 0
    assert "constant 1000 N" in capsys.readouterr().out and out.exists()


def test_bank_build_refuses_a_missing_directory_before_the_build(tmp_path, capsys, monkeypatch):
    """--out /nonexist/b.json failed only after the (slow) build."""
    import exoapp.optimize.bank as bank_mod

    monkeypatch.setattr(bank_mod, "build_bank", lambda *a, **k: pytest.fail("built"))
    out = tmp_path / "nonexist" / "b.json"
    assert main(["bank", "build", "--force", "300", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--out {out}: no such directory" in err


def test_bank_build_unknown_muscle_names_the_option(tmp_path, capsys):
    from exoapp.cli import main

    assert main(["bank", "build", "--muscle", "rectus_femorus", "--force", "300", "--out",
                 str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--muscle rectus_femorus" in err and "rectus_femoris" in err
    assert not (tmp_path / "b.json").exists()


def test_bank_build_warns_of_a_profile_beyond_f_max(tmp_path, capsys):
    prof = tmp_path / "big.toml"
    prof.write_text('[profile]\nname = "big"\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n'
                    '[force]\nformula = "900 + 400 * s"\n')
    assert main(["bank", "build", "--profile", str(prof), "--out", str(tmp_path / "b.json"),
                 "--velocities", "0"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err and "1300 N" in err and "f_max 1000" in err
    assert main(["bank", "build", "--profile", "table4_set3", "--out",
                 str(tmp_path / "c.json"), "--velocities", "0"]) == 0
    assert capsys.readouterr().err == ""
