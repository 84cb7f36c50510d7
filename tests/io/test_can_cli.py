"""``exoapp can-box`` and ``exoapp hw check`` (sim and can backends)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from exoapp.cli import main
from exoapp.io.can_backend import CanBackend
from exoapp.io.channels import Command
from exoapp.sim.canbox import CanBox

ROOT = Path(__file__).resolve().parents[2]


def _channel() -> str:
    return f"exo-cli-{uuid.uuid4().hex[:8]}"


def test_can_box_command_serves_a_host_on_the_virtual_bus(capsys):
    ch = _channel()
    rc = []
    listen = can.Bus(interface="virtual", channel=ch)
    th = threading.Thread(target=lambda: rc.append(main(
        ["can-box", "--interface", "virtual", "--channel", ch, "--duration", "2.0",
         "--mechanics", "clamped"])))
    th.start()
    try:
        assert listen.recv(timeout=20.0) is not None       # the CLI started (imports)
        listen.shutdown()
        b = CanBackend().configure({"bus": {"interface": "virtual", "channel": ch},
                                    "timing": {"heartbeat_timeout_s": 0.2}})
        b.activate()
        for _ in range(100):
            b.read()
            b.write(Command(7.0, 3.0))
            time.sleep(0.002)
        assert b.read().pressure_a_Pa > 1.5e5
        b.close()
    finally:
        th.join(30.0)
    out = capsys.readouterr()
    assert rc == [0]
    assert "can-box: virtual channel" in out.out and "setpoints" in out.out
    assert "reaches only this process" in out.err


def test_can_box_bad_fault_spec_is_one_line_error(capsys):
    assert main(["can-box", "--interface", "virtual", "--channel", _channel(),
                 "--fault", "explode!"]) == 2
    assert "KIND[:PROB]" in capsys.readouterr().err
    assert main(["can-box", "--interface", "virtual", "--channel", _channel(),
                 "--fault", "explode", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "unknown box fault 'explode'" in err and "--fault 'explode'" in err, err
    assert "key 'fault'" not in err                 # the option, not a file's key


def test_hw_check_can_reads_everything_and_moves_nothing(capsys):
    ch = _channel()
    bus = can.Bus(interface="virtual", channel=ch)
    box = CanBox(bus).start()
    try:
        rc = main(["hw", "check", "--backend", "can", "--interface", "virtual", "--channel",
                   ch, "--samples", "100", "--json"])
    finally:
        box.stop()
        bus.shutdown()
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["ok"] and not rep["moved"]
    assert rep["status"]["box_state"] == "idle"
    names = [c["channel"] for c in rep["channels"]]
    assert names[:4] == ["pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m"]
    assert all(c["status"] in ("ok", "flat (sensor connected?)") for c in rep["channels"])
    assert box.stats.get("setpoints", 0) == 0 and box.state_name == "idle"


def test_hw_check_fails_on_a_link_that_rejects_frames(capsys):
    # the counters were read before the acquisition and rejected frames never failed the
    # check: a box corrupting 30 % of its frames read "hw check: ok"
    ch = _channel()
    bus = can.Bus(interface="virtual", channel=ch)
    box = CanBox(bus).start()
    box.inject("corrupt_tx", probability=0.3)
    try:
        rc = main(["hw", "check", "--backend", "can", "--interface", "virtual", "--channel",
                   ch, "--samples", "200"])
    finally:
        box.stop()
        bus.shutdown()
    out = capsys.readouterr().out
    assert rc == 1, out
    assert "link: FAILED" in out and "rejected" in out and "hw check: FAILED" in out


def test_hw_check_sim_move_opens_each_valve(capsys):
    rc = main(["hw", "check", "--backend", "sim", "--samples", "50", "--move"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "valve a at 6.5 V" in out and "valve b at 6.5 V" in out and "hw check: ok" in out


def test_hw_check_usage_errors(capsys):
    assert main(["hw", "check"]) == 2
    assert "--backend" in capsys.readouterr().err
    assert main(["hw", "check", "--backend", "sim", "--samples", "0"]) == 2


@pytest.mark.parametrize("opt, value, needle", [
    ("--move-voltage", "65", "--move-voltage 65 V"),      # a typo for 6.5: fully open
    ("--move-voltage", "4", "--move-voltage 4 V"),        # below the closed centre
    ("--move-voltage", "nan", "--move-voltage nan V"),
    ("--move-s", "nan", "--move-s nan"),
    ("--move-s", "30", "--move-s 30"),
    ("--move-s", "0", "--move-s 0"),
])
def test_hw_check_move_values_are_bounded_before_anything_opens(capsys, opt, value, needle):
    # --move bypasses the safety supervisor (no session): its values are what bounds it
    assert main(["hw", "check", "--backend", "sim", "--move", opt, value]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("sig, rc", [(signal.SIGTERM, 143), (signal.SIGHUP, 129),
                                     (signal.SIGINT, 130)])
def test_a_signal_during_hw_check_move_vents_the_valves(tmp_path, sig, rc):
    log = tmp_path / "valves.txt"
    env = dict(os.environ, EXOAPP_TEST_VALVE_LOG=str(log),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.Popen([sys.executable, "-m", "exoapp", "hw", "check", "--backend",
                          "tests.io._paced_sim:PacedLoggingSim", "--samples", "20", "--move",
                          "--move-s", "2"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while not (log.exists() and " check" in log.read_text()):   # valve a is open
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
            time.sleep(0.01)
        time.sleep(0.3)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    last = log.read_text().splitlines()[-1]
    assert p.returncode == rc, err
    assert last == "0.0 0.0 safe", last                    # vented on the way out
    assert "valves vented" in err and "Traceback" not in err


def test_the_can_extra_brings_what_udp_multicast_needs():
    # can-box --interface udp_multicast (README, docs/hardware.md) needs msgpack, which
    # python-can has only through its 'multicast' extra
    import tomllib
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert any(r.replace(" ", "").startswith("python-can[multicast]") for r in extras["can"])


@pytest.mark.parametrize("argv", [
    ["can-box", "--interface", "udp_multicast", "--duration", "0.01"],
    ["hw", "check", "--backend", "can", "--interface", "udp_multicast", "--samples", "1"],
])
def test_udp_multicast_without_msgpack_names_msgpack_and_the_extra(capsys, monkeypatch, argv):
    # python-can installed, msgpack not: the hint named python-can as the one to install
    from can.interfaces.udp_multicast import utils
    monkeypatch.setattr(utils, "msgpack", None)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "msgpack" in err and "pip install 'exoapp[can]'" in err, err
    assert "python-can[multicast]" in err and "install python-can" not in err, err


def test_a_bus_that_cannot_open_otherwise_does_not_ask_for_python_can():
    from exoapp.io.can_config import install_hint
    hint = install_hint(OSError("[Errno 19] No such device: vcan0"))
    assert "install python-can" not in hint and "driver of your CAN adapter" in hint
    assert "'serial'" in install_hint(ModuleNotFoundError("No module named 'serial'",
                                                          name="serial"))
    assert "install python-can" in install_hint(None)


def test_calibrate_reaches_a_can_rig_by_the_bus_options_and_asks_for_realtime(capsys):
    # calibrate had no --interface/--channel/--hardware (only python-can's own config),
    # and without --realtime it failed as "key 'lockstep'"
    ch = _channel()
    bus = can.Bus(interface="virtual", channel=ch)
    box = CanBox(bus).start()
    try:
        rc = main(["calibrate", "valve", "--backend", "can", "--hardware", "exo_box_can",
                   "--interface", "virtual", "--channel", ch])
    finally:
        box.stop()
        bus.shutdown()
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "add --realtime" in err, err
    assert box.stats.get("setpoints", 0) == 0          # the box was reached, not moved
    assert main(["calibrate", "valve", "--interface", "virtual"]) == 2    # sim: refused
    assert "options of a hardware backend" in capsys.readouterr().err
