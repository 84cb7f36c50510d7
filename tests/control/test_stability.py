"""Root-locus stability check of Sec. 5.2.1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoapp.cli import main
from exoapp.control.stability import analyze, check_gains, plot_root_locus, root_locus
from exoapp.errors import ConfigError


def test_thesis_gains_are_stable_with_the_documented_structure():
    r = analyze(0.04, 0.3, 0.1)                  # Ki/Kp = 7.5, 1/tau = 10
    assert r.stable and r.ratio == pytest.approx(7.5) and r.bound == pytest.approx(10)
    assert r.zero == pytest.approx(-7.5)          # erratum 5: zero at -Ki/Kp
    assert r.open_loop_poles == (0.0, 0.0, -10.0)
    assert r.ratio_margin == pytest.approx(2.5) and r.ki_growth_factor == pytest.approx(4 / 3)
    assert math.isinf(r.gain_margin)
    assert all(p.real < 0 for p in r.poles)
    # the poles solve tau s^3 + s^2 + k Kp s + k Ki = 0
    for p in r.poles:
        assert abs(0.1 * p ** 3 + p ** 2 + 1000 * 0.04 * p + 1000 * 0.3) < 1e-6 * 1e3


@pytest.mark.parametrize("kp, ki, tau, stable", [
    (1.0, 9.9, 0.1, True), (1.0, 10.1, 0.1, False), (1.0, 0.0, 0.1, False),
    (-1.0, -5.0, 0.1, False), (2.0, 1.0, 1.0, True), (2.0, 2.1, 1.0, False)])
def test_routh_condition_matches_the_poles(kp, ki, tau, stable):
    r = analyze(kp, ki, tau, plant_gain=50.0)
    assert r.stable is stable
    if kp > 0 and ki != 0:
        assert (max(p.real for p in r.poles) < 0) is stable


def test_verdict_is_independent_of_loop_gain():
    for k in (1e-2, 1.0, 1e4):
        assert analyze(0.04, 0.3, 0.1, plant_gain=k).stable


def test_check_gains_refuses_unstable():
    check_gains(0.04, 0.3, 0.1)
    with pytest.raises(ConfigError, match="unstable PI gains.*Ki/Kp = 12.5"):
        check_gains(0.04, 0.5, 0.1)
    with pytest.raises(ConfigError, match="tau"):
        analyze(1, 1, -0.1)


def test_root_locus_branches_end_at_zero_and_asymptotes():
    gains, roots = root_locus(1.0, 7.5, 0.1)
    assert roots.shape == (len(gains), 3)
    last = roots[-1]
    assert np.any(np.abs(last + 7.5) < 0.1)       # one branch ends at the zero
    cplx = last[np.abs(last.imag) > 1]
    assert np.allclose(cplx.real, -(10 - 7.5) / 2, atol=0.05)   # asymptote centroid


def test_plot_and_cli(tmp_path, capsys):
    png = tmp_path / "rl.png"
    plot_root_locus(analyze(0.04, 0.3), str(png))
    assert png.read_bytes()[:4] == b"\x89PNG"
    png2 = tmp_path / "cli.png"
    assert main(["control", "stability", "--kp", "0.04", "--ki", "0.3",
                 "--plot", str(png2)]) == 0
    out = capsys.readouterr().out
    assert "STABLE" in out and "Ki/Kp = 7.5" in out and png2.exists()
    assert main(["control", "stability", "--kp", "0.04", "--ki", "0.5", "--tau", "0.1"]) == 1
    assert "UNSTABLE" in capsys.readouterr().out
    assert main(["control", "stability", "--kp", "0.003", "--ki", "0.02",
                 "--device", "sim_rig", "--json"]) == 0
    assert '"stable":true' in capsys.readouterr().out


@pytest.mark.parametrize("args", [["--kp", "0.003", "--ki", "-0.01"],
                                  ["--kp", "0", "--ki", "0.02"],
                                  ["--kp", "0.003", "--ki", "0.02", "--tau", "-1"]])
def test_cli_refuses_non_positive_gains_in_one_line(args, capsys):
    assert main(["control", "stability", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "must be > 0" in err and "Traceback" not in err


def test_cli_plot_never_replaces_a_file_silently(tmp_path, capsys):
    mine = tmp_path / "rl.png"
    mine.write_bytes(b"my own picture")
    argv = ["control", "stability", "--kp", "0.04", "--ki", "0.3", "--plot", str(mine)]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and f"--plot {mine} exists already" in err
    assert "--force" in err and mine.read_bytes() == b"my own picture"
    assert main(argv[:-1] + [str(tmp_path / "no" / "rl.png")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0 and mine.read_bytes()[:4] == b"\x89PNG"


def test_the_ki_headroom_line_reads_right_both_ways(capsys):
    """Unstable gains printed 'Ki may grow x0.1 before instability'."""
    assert main(["control", "stability", "--kp", "0.01", "--ki", "1"]) == 1
    out = capsys.readouterr().out
    assert "Ki must fall to x0.1 of its value for stability" in out and "may grow" not in out
    assert main(["control", "stability", "--kp", "0.02", "--ki", "0.1"]) == 0
    assert "Ki may grow x2 before instability" in capsys.readouterr().out


def test_with_a_device_the_lag_is_the_spool_and_the_simulator_agrees(capsys):
    """`--device` used the apparent time constant of a pressure step (the thesis' tau,
    0.08 s on sim_rig) as a lag behind the force integrator: the shipped Table 4 gains
    (crossover 90 rad/s) read 3.9 deg of phase margin at 33 rad/s, i.e. a closed-loop
    peak of about +23 dB near 5 Hz. That lag is the chamber filling - the integrator
    itself; the lag behind it is the spool's (0.01 s): 46 deg at 73 rad/s. The simulated
    rig (rod clamped) peaks at under +3 dB."""
    import json

    kp, ki = "0.0102303", "0.102303"
    assert main(["control", "stability", "--kp", kp, "--ki", ki, "--device", "sim_rig",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["tau_s"] == pytest.approx(0.01) and rep["phase_margin_deg"] > 40
    assert main(["control", "stability", "--kp", kp, "--ki", ki, "--device", "sim_rig",
                 "--tau", "0.0797503", "--json"]) == 0       # the thesis' way, on request
    assert json.loads(capsys.readouterr().out)["phase_margin_deg"] < 5
    peaks = []
    for f in ("5.3", "12"):
        assert main(["track", "--controller", "pi", "--param", f"kp_V_N={kp}",
                     "--param", f"ki_V_Ns={ki}", "--param", "dither_amplitude_N=0",
                     "--freq", f, "--low", "0.45", "--high", "0.55", "--json"]) == 0
        peaks.append(json.loads(capsys.readouterr().out)["amplitude_ratio"])
    assert max(peaks) < 10 ** (3 / 20), peaks


def test_a_device_with_an_ideal_spool_has_the_loops_tick_as_its_lag(tmp_path, capsys):
    """time_constant_s = 0 (allowed: an ideal spool) made `--device` fail with "key 'tau':
    must be > 0 s" though no --tau was given."""
    import json

    from exoapp.model.device import DEVICES_DIR

    text = (DEVICES_DIR / "sim_rig.toml").read_text()
    assert text.count("time_constant_s = 0.01") == 2
    dev = tmp_path / "ideal.toml"
    dev.write_text(text.replace("time_constant_s = 0.01", "time_constant_s = 0.0"))
    assert main(["control", "stability", "--kp", "0.01", "--ki", "0.1", "--device", str(dev),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["tau_s"] == pytest.approx(1e-3)
