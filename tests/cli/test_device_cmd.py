"""``exoapp device list|show``."""

import json

from exoapp.cli import main


def test_device_list_names_the_shipped_devices(capsys):
    assert main(["device", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("sim_rig", "sim_rig_pfc", "thesis_rig"):
        assert any(line.split()[0] == name for line in out.splitlines()), name


def test_device_show_reports_the_position_sensor_and_capacity(capsys):
    assert main(["device", "show", "sim_rig_pfc", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["name"] == "sim_rig_pfc"
    assert d["position_sensor"]["measures"] == "rod" and d["position_sensor"]["rate_Hz"] == 1000
    lo, hi = d["knee_torque_capacity_Nm"]["-0.7854"]
    assert lo < 0 < hi and hi > 250          # resists Table 4's ~250 N m at -pi/4
    assert main(["device", "show", "thesis_rig"]) == 0
    out = capsys.readouterr().out
    assert "measures the knee" in out and "120 Hz" in out


def test_device_show_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert main(["device", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err


def test_a_linkage_length_in_millimetres_is_named_as_such(tmp_path, capsys):
    """l1_m = 400 (mm typed as m) was blamed on limits.knee_max_rad (the rod's reach)."""
    from exoapp.model.device import DEVICES_DIR

    text = (DEVICES_DIR / "sim_rig.toml").read_text()
    bad = tmp_path / "mm.toml"
    bad.write_text(text.replace("l1_m = 0.40", "l1_m = 400", 1))
    assert main(["device", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "linkage.l1_m" in err and "looks like mm" in err
