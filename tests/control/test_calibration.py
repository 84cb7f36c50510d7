"""Calibration through the bus on the simulator recovers its friction and valve lag."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from exoapp.cli import main
from exoapp.errors import ConfigError
from exoapp.control.calibration import (CalibrationError, calibrate_stiction,
                                        calibrate_valve, calibrate_viscous, write_calibration)
from exoapp.io.sim_backend import SimBackend
from exoapp.model.device import load_device


def _backend(mechanics, device=None, seed=0):
    return SimBackend().configure({"mechanics": mechanics, "device": device, "seed": seed})


def _device_with(stiction, viscous):
    dev = load_device()
    fr = dataclasses.replace(dev.friction, stiction_N=stiction, viscous_N_s_m=viscous)
    return dataclasses.replace(dev, friction=fr)


@pytest.mark.parametrize("stiction, viscous", [(60.0, 200.0), (90.0, 320.0)])
def test_recovers_stiction_and_viscous_within_10_percent(stiction, viscous):
    truth = _device_with(stiction, viscous)
    prior = load_device()                           # routines only know the shipped file
    b = _backend("free_rod", truth)
    try:
        s = calibrate_stiction(b, prior)
    finally:
        b.close()
    assert s.stiction_N == pytest.approx(stiction, rel=0.10)
    assert abs(s.external_load_N) < 0.1 * stiction
    b = _backend("free_rod", truth, seed=3)
    try:
        v = calibrate_viscous(b, prior)
    finally:
        b.close()
    assert v.viscous_N_s_m == pytest.approx(viscous, rel=0.10)
    assert v.r2 > 0.95 and v.points >= 6


def test_an_abort_request_stops_the_stiction_test_vented():
    b = _backend("free_rod")
    ticks = {"n": 0}

    def abort():
        ticks["n"] += 1
        return "operator emergency stop" if ticks["n"] > 300 else None

    try:
        with pytest.raises(CalibrationError, match="operator emergency stop"):
            calibrate_stiction(b, abort=abort)
        assert b._command.is_safe()          # the command the plant now holds
    finally:
        b.close()
    assert 300 < ticks["n"] < 320          # stopped within a tick or so of the request


def test_valve_step_reproduces_fig4():
    b = _backend("clamped")
    try:
        r = calibrate_valve(b)
    finally:
        b.close()
    assert 0.05 < r.tau_s < 0.15                   # thesis: ~0.1 s at 10 V
    assert r.taus_s[0] > r.taus_s[-1]              # lower voltage: slower (Fig. 4)
    assert min(r.r2s) > 0.9


def test_calibration_file_and_cli(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "valve", "--backend", "sim", "--out", str(out)]) == 0
    assert main(["calibrate", "stiction", "--backend", "sim", "--out", str(out)]) == 0
    data = tomllib.loads(out.read_text())
    assert data["device"] == "sim_rig" and data["backend"] == "sim"
    assert {"valve", "stiction"} <= set(data)
    assert "date" in data["valve"] and 0 < data["valve"]["r2"] <= 1
    assert data["stiction"]["stiction_N"] > 0
    write_calibration(out, {}, device=None)        # merge keeps existing sections
    assert "valve" in tomllib.loads(out.read_text())


def test_calibration_is_not_merged_into_a_file_it_does_not_own(tmp_path, capsys,
                                                                 monkeypatch):
    """--out into a protocol rewrote it (comments lost, a [stiction] table it then refused);
    into another device's calibration it changed the device and kept the other device's
    results. Both are refused, the file untouched."""
    from pathlib import Path

    proto = tmp_path / "p.toml"
    proto.write_text((Path(__file__).resolve().parents[2] / "protocols" / "quick_demo.toml")
                     .read_text())
    before = proto.read_text()
    with pytest.raises(ConfigError, match="not a calibration file"):
        write_calibration(proto, {}, device=None)
    other = tmp_path / "cal.toml"
    other.write_text('device = "thesis_rig"\n[viscous]\nviscous_N_s_m = 201.0\n')
    with pytest.raises(ConfigError, match="measured on device 'thesis_rig', not 'sim_rig'"):
        write_calibration(other, {}, device="sim_rig")
    assert proto.read_text() == before and "thesis_rig" in other.read_text()
    # the command refuses it before it calibrates (nothing moves for an output it cannot
    # write)
    import exoapp.control.calibration as cal

    def must_not_run(*a, **k):
        raise AssertionError("calibrated before the output was checked")
    monkeypatch.setattr(cal, "calibrate_valve", must_not_run)
    assert main(["calibrate", "valve", "--backend", "sim", "--out", str(proto)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a calibration file" in err and str(proto) in err
    assert proto.read_text() == before


def test_a_safety_fault_during_calibrate_exits_3_as_tracks_does(capsys):
    # it exited 2, the code of bad input
    from exoapp.cli import main
    assert main(["calibrate", "valve", "--backend", "tests.control._nan_sim:NanForceSim"]) \
        == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "safety fault" in err and "vented" in err, err
