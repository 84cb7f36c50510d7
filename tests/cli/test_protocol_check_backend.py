"""`protocol check --backend B` checks what `run --backend B` needs from the backend, opening
no hardware: its options and hardware file, the bus configuration (can: an interface
python-can can open), an EMG channel for the target muscle and the calibration file's MVC
level; and it says what it did not check (the adapter and the box). It said "ok" for
`quick_demo --backend can` where `run` failed with "no usable CAN interface configured"."""

from __future__ import annotations

import pytest

can = pytest.importorskip("can")

from exoapp.cli import main  # noqa: E402
from exoapp.session.protocol import PROTOCOLS_DIR  # noqa: E402


@pytest.fixture
def no_can_config(monkeypatch):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})


def test_check_refuses_a_can_backend_with_no_usable_interface(no_can_config, capsys):
    assert main(["protocol", "check", "quick_demo", "--backend", "can"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no usable CAN interface configured" in err and len(err.splitlines()) == 1


def _calibrated(tmp_path, mvc: bool):
    cal = tmp_path / "cal.toml"
    cal.write_text('device = "sim_rig"\n[stiction]\nstiction_N = 60.0\n'
                   + ("[emg]\nmvc_V = 0.5\n" if mvc else ""))
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text('calibration = "cal.toml"\n' + text)
    return f


def test_check_needs_what_a_hardware_session_needs(no_can_config, monkeypatch, tmp_path,
                                                   capsys):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "exoapp-check-test")
    # no MVC level: a hardware session cannot normalise the EMG (run refuses it)
    assert main(["protocol", "check", "quick_demo", "--backend", "can"]) == 2
    assert "no EMG MVC level for hardware" in capsys.readouterr().err
    assert main(["protocol", "check", str(_calibrated(tmp_path, False)), "--backend",
                 "can"]) == 2
    assert "no EMG MVC level for hardware" in capsys.readouterr().err
    # all there: ok, and it says what it checked and what it could not (no bus opened)
    assert main(["protocol", "check", str(_calibrated(tmp_path, True)), "--backend",
                 "can"]) == 0
    out = capsys.readouterr().out
    assert "ok" in out.splitlines()[0]
    assert "bus interface 'virtual' channel 'exoapp-check-test'" in out
    assert "not checked: the adapter and the actuator box" in out
    assert "exoapp hw check --backend can" in out


def test_a_bad_backend_option_names_the_protocol_key(no_can_config, tmp_path, capsys):
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text(text.replace('backend = "sim"', 'backend = "can"', 1)
                 + '\n[backend_options]\nbogus = 1\n')
    assert main(["protocol", "check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "backend_options.bogus" in err and "unknown can backend option" in err


def test_the_simulator_and_the_emulated_box_need_no_hardware(no_can_config, tmp_path,
                                                             capsys):
    assert main(["protocol", "check", "quick_demo"]) == 0
    assert "not checked" not in capsys.readouterr().out
    text = (PROTOCOLS_DIR / "quick_demo.toml").read_text()
    f = tmp_path / "p.toml"
    f.write_text(text.replace('backend = "sim"', 'backend = "can"', 1)
                 + '\n[backend_options]\nemulator = true\n')
    assert main(["protocol", "check", str(f)]) == 0
    assert "emulated actuator box" in capsys.readouterr().out
