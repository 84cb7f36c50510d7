"""``can`` backend against the actuator-box emulator on python-can's ``virtual`` bus.

Also the rig used by the other CAN test modules (:func:`rig_factory`)."""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass

import can
import pytest

from exoapp.errors import BackendTimeout, BackendUnavailable, ConfigError
from exoapp.io.bus import BusState
from exoapp.io.can_backend import CanBackend
from exoapp.io.channels import Command
from exoapp.io.registry import open_backend
from exoapp.model.device import load_device
from exoapp.sim.canbox import CanBox, CanBoxConfig
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant

HB_TIMEOUT = 0.05


def channel() -> str:
    return f"exo-test-{uuid.uuid4().hex[:10]}"


@dataclass
class Rig:
    box: CanBox
    backend: CanBackend
    host_bus: can.BusABC
    box_bus: can.BusABC
    channel: str

    def step(self, n: int = 1, cmd: Command | None = None) -> None:
        """n lockstep ticks of 1 ms: sync, read, (write)."""
        b = self.backend
        for _ in range(n):
            self.t += 0.001
            b.sync(self.t)
            b.read()
            if cmd is not None:
                b.write(cmd)

    t: float = 0.0


@pytest.fixture
def rig_factory():
    made: list[Rig] = []

    def make(*, timing=None, box_config=None, mechanics="clamped", wrap=None,
             configure=True, hardware=None) -> Rig:
        ch = channel()
        box_bus = can.Bus(interface="virtual", channel=ch)
        plant = SimPlant(load_device("sim_rig"), None, PlantConfig(mechanics=mechanics, seed=3))
        box = CanBox(box_bus, plant=plant, config=box_config or CanBoxConfig())
        host_bus = can.Bus(interface="virtual", channel=ch)
        if wrap is not None:
            host_bus = wrap(host_bus)
        b = CanBackend()
        rig = Rig(box, b, host_bus, box_bus, ch)
        made.append(rig)
        if configure:
            cfg = {"bus": host_bus, "lockstep_box": box, "timing": timing or {}}
            if hardware:
                cfg["hardware"] = hardware
            b.configure(cfg)
        return rig

    yield make
    for r in made:
        r.backend.close()
        r.host_bus.shutdown()
        r.box_bus.shutdown()


def test_lockstep_lifecycle_arm_setpoints_disarm(rig_factory):
    r = rig_factory()
    b, box = r.backend, r.box
    assert b.state is BusState.CONFIGURED and box.state_name == "idle"
    assert b.status()["box_state"] == "idle" and b.supports_lockstep
    s0 = b.read()
    assert s0.seq > 0 and s0.pressure_a_Pa == pytest.approx(101325.0, abs=5000)
    b.activate()
    assert box.state_name == "armed" and box.epoch == b.status()["epoch"] == 1
    r.step(50, Command(8.0, 2.0))
    assert box.applied == Command(8.0, 2.0)
    s = b.read()
    assert s.pressure_a_Pa > 2.0e5 and s.seq > s0.seq + 40
    assert s.t_s == pytest.approx(s.seq * box.period)
    assert b.emg_muscles == ("rectus_femoris",) and len(s.emg_V) == 1
    b.deactivate()                               # safe command, then disarm
    box.advance(0.002)
    assert box.state_name == "idle" and box.vented
    b.activate()                                 # a new epoch each activation
    assert box.epoch == 2
    b.close()
    assert b.state is BusState.CLOSED


def test_host_silence_vents_the_box_within_its_timeout(rig_factory):
    r = rig_factory()
    r.backend.activate()
    r.step(20, Command(7.0, 3.0))
    t0 = r.box.t
    r.box.advance(0.2)                           # the host stops: no frames at all
    assert r.box.state_name == "fault" and r.box.fault_name == "host_timeout"
    assert r.box.first_vented_after(t0) - t0 <= HB_TIMEOUT + 0.002


def test_setpoints_stop_but_heartbeats_go_on_vents_the_box(rig_factory):
    r = rig_factory()
    r.backend.activate()
    r.step(20, Command(7.0, 3.0))
    t0 = r.box.t
    with pytest.raises(Exception):
        r.step(200)                              # sync + read, no write: a hung loop
    assert r.box.fault_name == "setpoint_timeout"
    assert r.box.first_vented_after(t0) - t0 <= HB_TIMEOUT + 0.002


def test_box_never_appears_lockstep_and_real_time(rig_factory):
    class Dead:                                  # an in-process "box" that never answers
        period = 0.001

        def advance(self, dt):
            pass
    ch = channel()
    bus = can.Bus(interface="virtual", channel=ch)
    b = CanBackend()
    with pytest.raises(BackendTimeout, match="never appeared.*heartbeat within 250 ms"):
        b.configure({"bus": bus, "lockstep_box": Dead()})
    assert b.state is BusState.UNCONFIGURED
    t0 = time.monotonic()
    with pytest.raises(BackendTimeout, match="never appeared"):
        CanBackend().configure({"bus": {"interface": "virtual", "channel": ch},
                                "timing": {"connect_timeout_s": 0.08}})
    assert time.monotonic() - t0 < 0.5
    bus.shutdown()


def test_registry_and_python_can_configuration(monkeypatch):
    ch = channel()
    box_bus = can.Bus(interface="virtual", channel=ch)
    box = CanBox(box_bus).start()
    try:
        monkeypatch.setenv("CAN_INTERFACE", "virtual")     # python-can's own config
        monkeypatch.setenv("CAN_CHANNEL", ch)
        b = open_backend("can")
        try:
            assert b.bus_label == f"interface 'virtual' channel '{ch}'"
            assert b.read().seq > 0
        finally:
            b.close()
    finally:
        box.stop()
        box_bus.shutdown()


def test_no_interface_or_bad_interface_is_unavailable_with_hint(monkeypatch):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})
    # python-can is installed (imported): the hint is the adapter's driver, not python-can
    with pytest.raises(BackendUnavailable,
                       match="no usable CAN interface.*driver of your CAN adapter"):
        open_backend("can")
    # an interface name python-can does not have is the option's fault: named, with the
    # valid ones (tests/io/test_can_bus_keys.py)
    with pytest.raises(ConfigError, match="not a python-can interface.*socketcan") as ei:
        open_backend("can", {"bus": {"interface": "warp_drive", "channel": "x"}})
    assert ei.value.key == "backend.bus.interface" and ei.value.value == "warp_drive"


def test_unknown_options_and_bad_timing_name_the_key(rig_factory):
    with pytest.raises(ConfigError, match="unknown can backend option") as ei:
        CanBackend().configure({"bogus": 1})
    assert ei.value.key == "backend.bogus"
    with pytest.raises(ConfigError) as ei:
        CanBackend().configure({"bus": {"interface": "virtual", "channel": channel()},
                                "timing": {"heartbeat_period_s": 0.1}})
    assert ei.value.key == "timing.heartbeat_period_s" and "exo_box_can.toml" in ei.value.file
    with pytest.raises(ConfigError, match="advance"):
        CanBackend().configure({"bus": {"interface": "virtual", "channel": channel()},
                                "lockstep_box": object()})
    # a timing in ms where seconds are meant: refused with the hint, not a minute's wait
    for key, v in (("heartbeat_timeout_s", 50), ("connect_timeout_s", 250),
                   ("sample_period_s", 1), ("read_wait_s", 0.5)):
        with pytest.raises(ConfigError, match="not ms") as ei:
            CanBackend().configure({"bus": {"interface": "virtual", "channel": channel()},
                                    "timing": {key: v}})
        assert ei.value.key == f"timing.{key}" and ei.value.value == v


def test_real_time_with_threaded_box():
    ch = channel()
    box_bus = can.Bus(interface="virtual", channel=ch)
    box = CanBox(box_bus).start()
    # box and host share one interpreter here: a generous timeout against GIL stalls on CI
    b = CanBackend().configure({"bus": {"interface": "virtual", "channel": ch},
                                "timing": {"heartbeat_timeout_s": 0.2}})
    try:
        b.activate()
        seqs = []
        t_end = time.monotonic() + 0.25
        while time.monotonic() < t_end:
            s = b.read()
            seqs.append(s.seq)
            b.write(Command(7.0, 3.0))
            time.sleep(0.001)
        assert seqs == sorted(seqs) and seqs[-1] - seqs[0] > 100
        assert box.state_name == "armed" and box.applied == Command(7.0, 3.0)
        b.deactivate()
        time.sleep(0.03)
        assert box.state_name == "idle" and box.vented
    finally:
        b.close()
        box.stop()
        box_bus.shutdown()
    assert box.stats["setpoints"] > 100


def test_emergency_stop_latches_the_box(rig_factory):
    r = rig_factory()
    r.backend.activate()
    r.step(5, Command(7.0, 3.0))
    assert r.backend.emergency_stop()
    r.box.advance(0.002)
    assert r.box.fault_name == "estop" and r.box.vented
    with pytest.raises(Exception, match="vented itself.*estop"):
        r.step(1, Command(7.0, 3.0))


@pytest.mark.parametrize("bitrate", ["1M", -500, 0, 1e6, True])
def test_a_bitrate_that_is_no_positive_integer_is_refused(bitrate):
    # "1M" or -500 in [bus] passed every check and reached python-can
    with pytest.raises(ConfigError, match="bit/s") as ei:
        CanBackend().configure({"bus": {"interface": "virtual", "channel": channel(),
                                        "bitrate": bitrate}})
    assert ei.value.key == "backend.bus.bitrate" and ei.value.value == bitrate


def test_a_box_on_other_frame_ids_is_said_so_not_just_never_appeared():
    # a DBC/hardware file mismatch: thousands of frames arrived, "rejected frames: 0"
    import threading

    ch = channel()
    other = can.Bus(interface="virtual", channel=ch)
    stop = threading.Event()

    def chatter():
        while not stop.is_set():
            other.send(can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False))
            time.sleep(0.001)
    th = threading.Thread(target=chatter, daemon=True)
    th.start()
    try:
        with pytest.raises(BackendTimeout, match="ids the hardware file's protocol does not"):
            CanBackend().configure({"bus": {"interface": "virtual", "channel": ch}})
    finally:
        stop.set()
        th.join(2.0)
        other.shutdown()
