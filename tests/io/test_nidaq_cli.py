"""``exoapp hw check --backend nidaq`` against the nidaqmx fake, and without the driver."""

from __future__ import annotations

import json
import sys

from exoapp.cli import main
from tests.io.test_nidaq_fake import FakeDevice, FakeDriver


def _install(monkeypatch, drv):
    for name, sub in (("nidaqmx", drv.module()), ("nidaqmx.constants", drv.constants),
                      ("nidaqmx.errors", drv.errors), ("nidaqmx.system", drv.system),
                      ("nidaqmx.types", drv.types)):
        monkeypatch.setitem(sys.modules, name, sub)


def test_hw_check_nidaq_reads_ranges_flags_and_moves_nothing(monkeypatch, capsys):
    d = FakeDevice()
    d.signals.update({"dev1/ai0": lambda t: 0.01 * (t * 1e3 % 3), "dev1/ai1": -1.0,
                      "dev1/ai2": lambda t: 0.05 * ((t * 1e3) % 2), "dev1/ai3": 5.0,
                      "dev1/ai4": 12.0})              # EMG amplifier railed
    _install(monkeypatch, FakeDriver(d))
    rc = main(["hw", "check", "--backend", "nidaq", "--samples", "30", "--json"])
    rep = json.loads(capsys.readouterr().out)
    st = {c["channel"]: c["status"] for c in rep["channels"]}
    assert rep["device"] == "thesis_rig" and not rep["moved"]
    assert st["pressure_a_Pa"] == "ok" and st["rod_position_m"].startswith("flat")
    assert st["knee_angle_rad"] == "not measured"
    assert st["pressure_b_Pa"] == "OUT OF RANGE"      # -1 V: below atmosphere
    assert "-200662" in rep["status"]["watchdog"]["hardware_watchdog"]
    assert {v for _t, _c, v in d.ao_log} == {0.0}     # nothing but the safe voltages
    assert rc == 1


def test_hw_check_nidaq_without_driver_is_a_one_line_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "nidaqmx", None)
    assert main(["hw", "check", "--backend", "nidaq"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("exoapp: error: backend 'nidaq' needs the nidaqmx driver")
    assert "pip install 'exoapp[nidaq]'" in err and "Traceback" not in err


def test_a_protocol_whose_device_is_not_the_hardware_files_is_refused(monkeypatch, capsys,
                                                                      tmp_path):
    # quick_demo is for sim_rig (3000 N limit); the shipped nidaq hardware file drives
    # thesis_rig (a 222 N load cell): the session ran with sim_rig's limits and linkage
    d = FakeDevice()
    _install(monkeypatch, FakeDriver(d))
    assert main(["protocol", "check", "quick_demo", "--backend", "nidaq"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "key 'device'" in err and "'sim_rig'" in err and "'thesis_rig'" in err, err
    assert "thesis_rig_nidaq" in err, err
    # a session (in this process, where the fake driver is) refuses it before the loop
    import dataclasses

    import pytest

    from exoapp.errors import ConfigError
    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import run_session
    p = dataclasses.replace(load_protocol("quick_demo"), backend="nidaq")
    with pytest.raises(ConfigError) as ei:
        run_session(p, out_dir=tmp_path / "out", realtime=True)
    assert ei.value.key == "device" and "thesis_rig_nidaq" in str(ei.value)
    assert {v for _t, _c, v in d.ao_log} <= {0.0}          # nothing actuated


def test_hw_check_nidaq_refuses_a_device_of_another_product(monkeypatch, capsys):
    d = FakeDevice(product_type="USB-6001")
    drv = FakeDriver(d)
    _install(monkeypatch, drv)
    assert main(["hw", "check", "--backend", "nidaq", "--samples", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "thesis_rig_nidaq.toml" in err and "key 'daq.product_type'" in err, err
    assert "'USB-6229'" in err and "'USB-6001'" in err, err
    assert drv.tasks == [] and d.ao_log == []             # nothing opened, nothing written


def test_hw_check_nidaq_on_a_device_name_daqmx_does_not_know(monkeypatch, capsys, tmp_path):
    from exoapp.io.hwfile import HARDWARE_DIR
    p = tmp_path / "rig.toml"
    p.write_text((HARDWARE_DIR / "thesis_rig_nidaq.toml").read_text().replace('"Dev1', '"Dev3'))
    drv = FakeDriver(FakeDevice())
    _install(monkeypatch, drv)
    assert main(["hw", "check", "--backend", "nidaq", "--hardware", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{p}: key 'daq.device'" in err, err
    assert "'Dev3'" in err and "Dev1" in err and drv.tasks == [], err
