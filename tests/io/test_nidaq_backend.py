"""``nidaq`` backend against the nidaqmx fake (no NI hardware, no NI driver)."""

from __future__ import annotations

import shutil
import sys
import time

import numpy as np
import pytest

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import COL
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.errors import BackendIOError, BackendTimeout, BackendUnavailable, ConfigError
from exoapp.io.channels import Command
from exoapp.io.hwfile import HARDWARE_DIR
from exoapp.io.nidaq_backend import DaqmxIOError, DaqmxTimeout, NidaqBackend
from exoapp.io.registry import open_backend
from exoapp.model.device import load_device
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant
from plugins.pi import PIController, PIParams
from tests.io.test_nidaq_fake import (FakeDevice, FakeDriver, TerminalConfiguration)

HW = HARDWARE_DIR / "thesis_rig_nidaq.toml"


def backend(device=None, **config):
    drv = FakeDriver(device or FakeDevice())
    return NidaqBackend(driver=drv).configure(config), drv


def dev(drv) -> FakeDevice:
    return drv.devices["dev1"]


def test_channel_map_tasks_and_safe_outputs_at_configure():
    b, drv = backend()
    ai, ao = drv.tasks
    assert [c.phys for c in ai.ai] == ["Dev1/ai0", "Dev1/ai1", "Dev1/ai2", "Dev1/ai3",
                                       "Dev1/ai4"]
    assert ai.ai[2].term is TerminalConfiguration.DIFF and ai.ai[0].range == 10.0
    assert ai.rate == 1000.0 and ai.buffer == 1000
    assert [c.phys for c in ao.ao] == ["Dev1/ao0", "Dev1/ao1"]
    assert dev(drv).ao_log[-2:] == [(0.0, "dev1/ao0", 0.0), (0.0, "dev1/ao1", 0.0)]
    rep = b.watchdog_report
    assert "-200662" in rep["hardware_watchdog"] and "host heartbeat" in rep["hardware_watchdog"]
    assert "-200452" in rep["idle_output"]
    assert b.emg_muscles == ("rectus_femoris",)
    b.close()
    assert all(t.closed for t in drv.tasks)


def test_reads_scale_to_si_and_keep_up_with_the_device_clock():
    b, drv = backend()
    d = dev(drv)
    d.signals.update({"dev1/ai0": 4.0, "dev1/ai1": 1.0, "dev1/ai2": -2.0, "dev1/ai3": 5.0,
                      "dev1/ai4": lambda t: 0.1})
    s = b.read()
    assert s.pressure_a_Pa == pytest.approx(4.0e5 + 101325.0, abs=50.0)
    assert s.force_N == pytest.approx(-44.48, abs=0.05)
    assert s.rod_position_m == pytest.approx(0.0889, abs=1e-4)
    assert s.emg_V == pytest.approx((0.1,), abs=1e-3)
    assert s.seq == 1 and b.last_volts["pressure_a_Pa"] == pytest.approx(4.0, abs=1e-3)
    d.clock.advance(0.0105)                 # the loop was away for 10 samples
    s2 = b.read()
    assert s2.seq == 11 and len(b.last_block_V[0]) == 10      # all of them read at once
    assert s2.t_s - s.t_s == pytest.approx(0.010, abs=1e-9)    # device clock
    b.close()


def test_read_timeout_is_backend_timeout_with_daqmx_code():
    b, drv = backend(daq={"read_timeout_s": 0.0})
    with pytest.raises(BackendTimeout, match="-200284") as ei:
        b.read()
    assert isinstance(ei.value, DaqmxTimeout) and ei.value.error_code == -200284
    b.close()


def test_buffer_overflow_is_backend_io_error_with_daqmx_code():
    b, drv = backend()
    b.read()
    dev(drv).clock.advance(1.5)             # 1500 samples unread > 1000-sample buffer
    with pytest.raises(BackendIOError, match="-200279.*did not read fast enough") as ei:
        b.read()
    assert isinstance(ei.value, DaqmxIOError) and ei.value.error_code == -200279
    assert isinstance(ei.value.__cause__, drv.errors.DaqError)
    b.activate()                            # activation restarts the acquisition
    assert b.read().seq > 0
    b.close()


def test_writes_activate_deactivate_and_disconnect():
    b, drv = backend()
    d = dev(drv)
    b.activate()
    b.write(Command(7.0, 3.0))
    assert (d.ao_V["dev1/ao0"], d.ao_V["dev1/ao1"]) == (7.0, 3.0)
    b.deactivate()
    assert (d.ao_V["dev1/ao0"], d.ao_V["dev1/ao1"]) == (0.0, 0.0)
    b.activate()
    d.present = False
    with pytest.raises(BackendIOError, match="-201003.*disconnected") as ei:
        b.write(Command(6.0, 4.0))
    assert ei.value.error_code == -201003
    d.present = True
    b.close()


def test_host_heartbeat_vents_and_latches_when_the_host_stops_writing():
    b, drv = backend(watchdog={"timeout_s": 0.03})
    d = dev(drv)
    b.activate()
    b.write(Command(8.0, 2.0))
    time.sleep(0.15)                        # the loop hangs: no writes
    assert (d.ao_V["dev1/ao0"], d.ao_V["dev1/ao1"]) == (0.0, 0.0)
    with pytest.raises(BackendIOError, match="host heartbeat vented"):
        b.write(Command(8.0, 2.0))
    b.write_safe()                          # the safe command still goes out
    b.deactivate()
    b.activate()                            # re-activation clears the latch
    b.write(Command(6.0, 4.0))
    assert d.ao_V["dev1/ao0"] == 6.0
    b.close()


def test_hardware_watchdog_where_the_device_has_one():
    cdaq = FakeDevice(product_type="cDAQ-9185 + NI 9263", watchdog=True, idle_behavior=True)
    b, drv = backend(cdaq, watchdog={"timeout_s": 0.02},
                     daq={"product_type": "cDAQ-9185 + NI 9263"})
    assert b.watchdog_report["hardware_watchdog"].startswith("armed while active")
    assert b.watchdog_report["idle_output"] == "0 V when no generation runs"
    b.activate()
    b.write(Command(8.0, 2.0))
    cdaq.clock.advance(0.05)                # the host is silent past the expiry
    with pytest.raises(BackendIOError) as ei:
        b.write(Command(8.0, 2.0))
    assert ei.value.error_code in (-200678, -201003) or "-200678" in str(ei.value)
    assert (cdaq.ao_V["dev1/ao0"], cdaq.ao_V["dev1/ao1"]) == (0.0, 0.0)
    b.close()


def test_watchdog_mode_hardware_on_a_usb_6229_is_a_config_error():
    with pytest.raises(ConfigError, match="no hardware watchdog.*-200662") as ei:
        backend(watchdog={"mode": "hardware"})
    assert ei.value.key == "watchdog.mode" and ei.value.file == str(HW)


def test_daqmx_configuration_errors_name_the_file_and_key(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(HW.read_text().replace('"Dev1/ai3"', '"Dev1/ai40"'))
    with pytest.raises(ConfigError, match="-200170") as ei:
        backend(hardware=str(p))
    assert ei.value.file == str(p) and ei.value.key == "inputs.rod_position_m.physical_channel"
    assert ei.value.value == "Dev1/ai40"
    # no such device here: refused naming [daq] device (it was a BackendUnavailable from
    # the first AI channel, naming neither file nor key), before any task exists
    q = tmp_path / "dev7.toml"
    q.write_text(HW.read_text().replace('"Dev1', '"Dev7'))
    drv = FakeDriver(FakeDevice())
    with pytest.raises(ConfigError, match="-200220") as ei:
        NidaqBackend(driver=drv).configure({"hardware": str(q)})
    assert ei.value.file == str(q) and ei.value.key == "daq.device"
    assert ei.value.value == "Dev7" and "devices here: Dev1" in str(ei.value)
    assert len(str(ei.value).splitlines()) == 1 and drv.tasks == []
    # channels of another device than [daq] device: refused naming the channel's key
    with pytest.raises(ConfigError, match="not on the \\[daq\\] device 'Dev7'") as ei:
        backend(daq={"device": "Dev7"})
    assert ei.value.file == str(HW) and ei.value.key.endswith(".physical_channel")


@pytest.mark.parametrize("edit, key, match", [
    (lambda t: t.replace('max_V = 10.0\nscale = { slope = 1.0e5', 'max_V = 20.0\nscale = '
                         '{ slope = 1.0e5', 1), "inputs.pressure_a_Pa.max_V", "<= 10"),
    (lambda t: t.replace('"Dev1/ai3"', '"Dev1/ai10"'), "inputs.rod_position_m.physical_channel",
     "already used by 'force_N"),
    (lambda t: t.replace("[inputs.force_N]", "[inputs.torque_Nm]"), "inputs.torque_Nm",
     "not an input channel"),
    (lambda t: t.replace('terminal_config = "RSE"', 'terminal_config = "SE"', 1),
     "inputs.pressure_a_Pa.terminal_config", "must be one of"),
    (lambda t: t.replace('[outputs.valve_b_V]         ', '[outputs.valve_c_V]'),
     "outputs.valve_c_V", "not an output channel"),
    (lambda t: t.replace('physical_channel = "Dev1/ao1"\nmin_V = 0.0\nmax_V = 10.0',
                         'physical_channel = "Dev1/ao1"\nmin_V = 0.0\nmax_V = 5.0'),
     "outputs.valve_b_V.max_V", "must hold the valve command 10.0"),
    (lambda t: t.replace("scale = { slope = 22.2411, offset = 0.0 }", "scale = { slope = 0 }"),
     "inputs.force_N.scale.slope", "zero slope"),
])
def test_hardware_file_validation(tmp_path, edit, key, match):
    p = tmp_path / "rig.toml"
    p.write_text(edit(HW.read_text()))
    with pytest.raises(ConfigError, match=match) as ei:
        backend(hardware=str(p))
    assert ei.value.key == key and ei.value.file == str(p)


def test_missing_runtime_and_registry_with_the_fake_package(monkeypatch, tmp_path):
    with pytest.raises(BackendUnavailable, match=r"runtime is missing.*exoapp\[nidaq\]"):
        NidaqBackend(driver=FakeDriver(installed=False)).configure({})
    drv = FakeDriver(FakeDevice())
    mod = drv.module()
    for name, sub in (("nidaqmx", mod), ("nidaqmx.constants", drv.constants),
                      ("nidaqmx.errors", drv.errors), ("nidaqmx.system", drv.system),
                      ("nidaqmx.types", drv.types)):
        monkeypatch.setitem(sys.modules, name, sub)
    shutil.copy(HW, tmp_path / "mine.toml")
    b = open_backend("nidaq", {"hardware": str(tmp_path / "mine.toml")})
    assert isinstance(b, NidaqBackend) and b.read().seq == 1
    b.close()


def _thesis_rig_on_the_fake():
    """The fake USB-6229 wired to the simulated thesis rig through the channel map."""
    plant = SimPlant(load_device("thesis_rig"), None,
                     PlantConfig(mechanics="clamped", seed=2, emg_muscles=()))
    d = FakeDevice()
    gain = {"dev1/ai0": lambda p: (p.pressure_a_Pa - 101325.0) / 1e5,
            "dev1/ai1": lambda p: (p.pressure_b_Pa - 101325.0) / 1e5,
            "dev1/ai2": lambda p: p.actuator_force_N / 22.2411,
            "dev1/ai3": lambda p: p.rod_position_m / 0.1778 * 10.0,
            "dev1/ai4": lambda p: 0.0}

    def source(t, phys):
        if t > plant.t + 1e-9:
            plant.step(Command(d.ao_V["dev1/ao0"], d.ao_V["dev1/ao1"]), t - plant.t)
        return gain[phys.lower()](plant)
    d.source = source
    return d, plant


def test_control_loop_over_the_fake_daq_tracks_force():
    d, plant = _thesis_rig_on_the_fake()
    b, drv = backend(d, watchdog={"timeout_s": 5.0})   # wall-clock heartbeat vs fake clock
    b.supports_lockstep = True              # the fake's manual clock: a simulated DAQ
    pi = PIController(PIParams(kp_V_N=0.04, ki_V_Ns=0.3, plant_tau_s=0.097))  # rig's auto gains
    sup = SafetySupervisor(SafetyLimits.for_device("thesis_rig"))
    loop = ControlLoop(b, pi, {"kind": "constant", "force_N": 100.0}, supervisor=sup,
                       config=LoopConfig(lockstep=True, watchdog_s=None))
    res = loop.run(duration_s=0.8)          # each read waits for one new DAQ sample
    b.close()
    assert res.fault is None, res.fault
    f = res.log.data[:, COL["force_N"]]
    assert abs(f[-100:].mean() - 100.0) < 3.0
    assert np.all(np.diff(res.log.data[:, COL["seq"]]) == 1)
    assert (d.ao_V["dev1/ao0"], d.ao_V["dev1/ao1"]) == (0.0, 0.0)   # left vented


def test_a_watchdog_timeout_in_ms_is_refused_not_a_50_s_dead_man():
    with pytest.raises(ConfigError, match="not ms") as ei:
        backend(watchdog={"timeout_s": 50})
    assert ei.value.key == "watchdog.timeout_s" and ei.value.value == 50


def test_a_device_of_another_product_is_refused_before_anything_is_written(tmp_path):
    # [daq] product_type was read and never compared with the device DAQmx found: a file
    # for a USB-6229 drove whatever answered as Dev1
    d = FakeDevice(product_type="USB-6009")
    drv = FakeDriver(d)
    b = NidaqBackend(driver=drv)
    with pytest.raises(ConfigError) as ei:
        b.configure({})
    msg = str(ei.value)
    assert ei.value.file == str(HW) and ei.value.key == "daq.product_type"
    assert ei.value.value == "USB-6229" and len(msg.splitlines()) == 1
    assert "'USB-6229'" in msg and "'USB-6009'" in msg and "'Dev1'" in msg, msg
    assert drv.tasks == [] and d.ao_log == []             # no task, nothing written
    # the same product in other case and spacing is that product
    b, _ = backend(daq={"product_type": " usb-6229"})
    assert b.status()["product_type"] == "USB-6229"
    b.close()
    # ... and a variant of it in parentheses (NI's BNC or mass-termination models), but
    # not another product whose name starts the same
    b, _ = backend(FakeDevice(product_type="USB-6229 (BNC)"))
    assert b.status()["product_type"] == "USB-6229 (BNC)"
    b.close()
    with pytest.raises(ConfigError):
        backend(FakeDevice(product_type="USB-62290"))


def test_without_product_type_any_product_is_driven_and_reported(tmp_path):
    p = tmp_path / "rig.toml"
    text = HW.read_text()
    assert 'product_type = "USB-6229"\n' in text
    p.write_text(text.replace('product_type = "USB-6229"\n', ""))
    b, drv = backend(FakeDevice(product_type="PCIe-6363"), hardware=str(p))
    assert b.rig.product_type is None and b.status()["product_type"] == "PCIe-6363"
    b.close()


@pytest.mark.parametrize("value", ["6229", '""'])
def test_a_product_type_that_is_no_string_is_refused_without_the_daq(tmp_path, value):
    p = tmp_path / "rig.toml"
    p.write_text(HW.read_text().replace('product_type = "USB-6229"', f"product_type = {value}"))
    with pytest.raises(ConfigError, match="non-empty string") as ei:
        NidaqBackend(driver=FakeDriver()).check_config({"hardware": str(p)})
    assert ei.value.key == "daq.product_type" and ei.value.file == str(p)
