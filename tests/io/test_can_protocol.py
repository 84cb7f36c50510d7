"""The actuator-box CAN protocol: DBC mapping, CRC, alive counters, sample assembly,
hardware-file validation, adapter error classification."""

from __future__ import annotations

import errno
import math
import shutil

import can
import pytest

from exoapp.errors import ConfigError
from exoapp.io.can_errors import (ERR_CLASSES, classify_error_frame, classify_exception,
                                  error_frame)
from exoapp.io.can_protocol import (AliveCounter, SensorAssembler, crc8_sae_j1850,
                                    load_protocol)
from exoapp.io.channels import Sample
from exoapp.io.hwfile import CAN_DATA_DIR, HARDWARE_DIR, load_hardware


@pytest.fixture(scope="module")
def proto():
    return load_protocol("exo_box_can")[0]


def test_crc8_sae_j1850_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B      # the catalogued check value
    assert crc8_sae_j1850(b"") == 0x00


def test_sensor_frames_round_trip(proto):
    s = Sample(0.5, 523456.0, 120020.0, -1234.4, 0.15432, -1.2345, (0.4321,), 9)
    msgs = proto.encode_sensors(s, 9, ("rectus_femoris",))
    assert [m.arbitration_id for m in msgs] == [0x180, 0x181]
    frames = [proto.decode(m) for m in msgs]
    assert all(f.ok and f.counter == 9 for f in frames)
    v = {**frames[0].values, **frames[1].values}
    assert v["pressure_a_Pa"] == pytest.approx(523456.0, abs=10.0)
    assert v["force_N"] == pytest.approx(-1234.4, abs=0.1)
    assert v["rod_position_m"] == pytest.approx(0.15432, abs=5e-6)
    assert v["knee_angle_rad"] == pytest.approx(-1.2345, abs=5e-5)
    assert v["emg_rectus_femoris_V"] == pytest.approx(0.4321, abs=2.5e-4)


def test_not_measured_and_out_of_range_values(proto):
    s = Sample(0.0, 2.0e6, -5.0, 1.0e5, 0.1, math.nan, (0.0,), 1)
    v = {}
    for m in proto.encode_sensors(s, 1, ("rectus_femoris",)):
        v.update(proto.decode(m).values)
    assert math.isnan(v["knee_angle_rad"])                  # raw -32768 sentinel
    assert v["pressure_a_Pa"] == pytest.approx(65535 * 20)  # clamped at the signal's range
    assert v["pressure_b_Pa"] == 0.0
    assert v["force_N"] == pytest.approx(32767 * 0.2)


def test_setpoint_clamped_to_dbc_range_and_counter_wraps(proto):
    m = proto.encode("setpoint", {"valve_a_V": 12.0, "valve_b_V": -1.0, "epoch": 7}, 258)
    f = proto.decode(m)
    assert f.values == {"valve_a_V": 10.0, "valve_b_V": 0.0, "epoch": 7.0}
    assert f.counter == 2                                    # 258 mod 256


@pytest.mark.parametrize("byte", range(8))
def test_any_corrupted_byte_is_rejected(proto, byte):
    m = proto.encode("setpoint", {"valve_a_V": 6.5, "valve_b_V": 3.5, "epoch": 1}, 5)
    m.data[byte] ^= 0x10
    f = proto.decode(m)
    assert not f.ok and f.reason == "crc"


def test_crc_covers_the_frame_id(proto):
    m = proto.encode("host_heartbeat", {"state": 1, "epoch": 3}, 1)
    m.arbitration_id = proto.roles["setpoint"].frame_id       # same bytes, another id
    m.data = m.data[:8]
    assert not proto.decode(m).ok


def test_wrong_length_unknown_ids_and_error_frames(proto):
    m = proto.encode("setpoint", {"valve_a_V": 1, "valve_b_V": 1, "epoch": 1}, 1)
    short = can.Message(arbitration_id=m.arbitration_id, data=m.data[:6], is_extended_id=False)
    assert proto.decode(short).reason == "length"
    assert proto.decode(can.Message(arbitration_id=0x123, data=bytes(8),
                                    is_extended_id=False)) is None
    assert proto.decode(error_frame("bus_off")) is None


def test_alive_counter_rejects_duplicates_and_older_counts_lost():
    c = AliveCounter(256)
    assert [c.check(x) for x in (250, 251, 251, 249, 255, 3)] == \
        ["ok", "ok", "duplicate", "old", "ok", "ok"]
    assert c.lost == 3 + 3                                   # 252-254 and 0-2 missing
    c.reset()
    assert c.check(77) == "ok"                               # re-synchronizes


def test_sensor_assembler_joins_pairs_and_never_goes_back(proto):
    a = SensorAssembler(proto.sensor_names, 256)

    def frames(k):
        s = Sample(0.0, 2e5 + k, 1e5, float(k), 0.1, math.nan, (0.0,), k)
        return [proto.decode(m) for m in proto.encode_sensors(s, k, ("rectus_femoris",))]
    f1, f2 = frames(1)
    assert a.add(f1) is None and a.add(f2)["force_N"] == pytest.approx(1.0)
    g1, g2 = frames(2)
    h1, h2 = frames(3)
    assert a.add(h1) is None and a.add(g1) is None            # 2 is incomplete
    assert a.add(h2)["force_N"] == pytest.approx(3.0)
    assert a.seq == 3
    assert a.add(g2) is None                                  # sample 2 came too late
    assert a.incomplete == 1


def _copy_hw(tmp_path, text_edit=None, dbc_edit=None):
    hw = (HARDWARE_DIR / "exo_box_can.toml").read_text()
    dbc = (CAN_DATA_DIR / "exo_box.dbc").read_text()
    if text_edit:
        hw = text_edit(hw)
    if dbc_edit:
        dbc = dbc_edit(dbc)
    (tmp_path / "exo_box.dbc").write_text(dbc)
    p = tmp_path / "box.toml"
    p.write_text(hw)
    return p


@pytest.mark.parametrize("edit, key, match", [
    (lambda t: t.replace('message = "HOST_SETPOINT"', 'message = "NOPE"'),
     "protocol.setpoint.message", "no such message"),
    (lambda t: t.replace('force_N = "Force"', 'force_N = "Farce"'),
     "protocol.sensors[0].force_N.signal", "no such signal"),
    (lambda t: t.replace('force_N = "Force"', ''),
     "protocol.sensors", "force_N"),
    (lambda t: t.replace('force_N = "Force"', 'speed = "Force"'),
     "protocol.sensors[0].speed", "not a sensor channel"),
    (lambda t: t.replace('valve_b_V = "ValveB"\n', ''),
     "protocol.setpoint.valve_b_V", "missing field"),
    (lambda t: t.replace('dbc = "exo_box.dbc"', 'dbc = "missing.dbc"'),
     "protocol.dbc", "not found"),
    (lambda t: t.replace('nan_raw = -32768', 'nan_raw = 99999'),
     "protocol.sensors[1].knee_angle_rad.nan_raw", "raw range"),
    (lambda t: t.replace('algorithm = "crc8_sae_j1850"', 'algorithm = "md5"'),
     "protocol.integrity.algorithm", "must be one of"),
])
def test_hardware_file_errors_name_file_key_value(tmp_path, edit, key, match):
    p = _copy_hw(tmp_path, edit)
    with pytest.raises(ConfigError, match=match) as ei:
        load_protocol(p)
    assert ei.value.file == str(p) and ei.value.key == key


def test_misaligned_crc_signal_is_refused(tmp_path):
    p = _copy_hw(tmp_path, dbc_edit=lambda d: d.replace(
        "BO_ 256 HOST_SETPOINT: 8 HOST\n SG_ ValveA : 0|16@1+ (0.001,0) [0|10] \"V\" BOX\n"
        " SG_ ValveB : 16|16@1+ (0.001,0) [0|10] \"V\" BOX\n SG_ Epoch : 32|8@1+ (1,0) "
        "[0|255] \"\" BOX\n SG_ AliveCounter : 48|8@1+ (1,0) [0|255] \"\" BOX\n"
        " SG_ Crc : 56|8@1+",
        "BO_ 256 HOST_SETPOINT: 8 HOST\n SG_ ValveA : 0|16@1+ (0.001,0) [0|10] \"V\" BOX\n"
        " SG_ ValveB : 16|16@1+ (0.001,0) [0|10] \"V\" BOX\n SG_ Epoch : 32|8@1+ (1,0) "
        "[0|255] \"\" BOX\n SG_ AliveCounter : 48|8@1+ (1,0) [0|255] \"\" BOX\n"
        " SG_ Crc : 57|7@1+"))
    with pytest.raises(ConfigError, match="byte aligned"):
        load_protocol(p)


def test_another_lab_box_with_its_own_dbc_and_scaled_signals(tmp_path):
    """A box reporting gauge kPa and mm on other ids: only the DBC and mapping change."""
    def dbc(d):
        d = d.replace("BO_ 384 BOX_SENSORS_1", "BO_ 1025 LAB_PRESS").replace(
            "BO_ 385 BOX_SENSORS_2", "BO_ 1026 LAB_POS")
        d = d.replace('SG_ PressureA : 0|16@1+ (20,0) [0|1310700] "Pa"',
                      'SG_ PA_kPa : 0|16@1+ (0.02,0) [0|1310.7] "kPa"')
        d = d.replace('SG_ RodPosition : 0|16@1+ (1e-05,0) [0|0.65535] "m"',
                      'SG_ Rod_mm : 0|16@1+ (0.01,0) [0|655.35] "mm"')
        return d.replace("384", "1025").replace("385", "1026")

    def hw(t):
        t = t.replace('"BOX_SENSORS_1"', '"LAB_PRESS"').replace('"BOX_SENSORS_2"', '"LAB_POS"')
        t = t.replace('pressure_a_Pa = "PressureA"',
                      'pressure_a_Pa = { signal = "PA_kPa", scale = 1000.0, offset = 101325.0 }')
        return t.replace('rod_position_m = "RodPosition"',
                         'rod_position_m = { signal = "Rod_mm", scale = 0.001 }')
    p = _copy_hw(tmp_path, hw, dbc)
    proto = load_protocol(p)[0]
    s = Sample(0.0, 601325.0, 1e5, 10.0, 0.123, -1.0, (0.0,), 4)
    msgs = proto.encode_sensors(s, 4, ("rectus_femoris",))
    assert [m.arbitration_id for m in msgs] == [1025, 1026]
    assert msgs[0].data[0] | msgs[0].data[1] << 8 == 25000            # 500 kPa gauge raw
    v = {}
    for m in msgs:
        v.update(proto.decode(m).values)
    assert v["pressure_a_Pa"] == pytest.approx(601325.0, abs=20.0)
    assert v["rod_position_m"] == pytest.approx(0.123, abs=1e-5)


def test_shipped_hardware_file_loads_and_copies(tmp_path):
    root = load_hardware("exo_box_can")
    assert root.get("name") == "exo_box_can"
    shutil.copy(CAN_DATA_DIR / "exo_box.dbc", tmp_path / "exo_box.dbc")
    assert load_protocol(_copy_hw(tmp_path))[0].dbc_path.parent == tmp_path


@pytest.mark.parametrize("kind", ERR_CLASSES)
def test_error_frames_classify_round_trip(kind):
    assert classify_error_frame(error_frame(kind)) == kind


@pytest.mark.parametrize("exc, kind", [
    (can.CanOperationError("Transmit buffer full"), "tx_full"),
    (can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS), "tx_full"),
    (can.CanTimeoutError("send timed out"), "tx_full"),
    (can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN), "bus_off"),
    (can.CanOperationError("PCAN_ERROR_BUSOFF: bus-off"), "bus_off"),
    (can.CanOperationError("Failed to transmit: Bad file descriptor", errno.EBADF),
     "closed"),
    (can.CanOperationError("something odd", 5), "other"),
])
def test_send_exceptions_classify(exc, kind):
    assert classify_exception(exc) == kind
