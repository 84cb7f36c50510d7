"""The ``[bus]`` keys of a CAN hardware file (and the ``can`` backend's ``bus`` option)
checked against python-can before a bus opens (:mod:`exoapp.io.can_bus_keys`): python-can
passed every key on and its ``BusABC`` dropped the ones the interface does not take, so a
typo was lost and the bus opened on python-can's defaults."""

from __future__ import annotations

import uuid

import can
import pytest

from exoapp.cli import main
from exoapp.errors import ConfigError
from exoapp.io.can_backend import CanBackend
from exoapp.io.can_bus_keys import interface_keys
from exoapp.io.hwfile import HARDWARE_DIR

HW = HARDWARE_DIR / "exo_box_can.toml"


def hw_file(tmp_path, bus_lines: str):
    """The shipped CAN hardware file with ``bus_lines`` as its [bus] table."""
    text = HW.read_text()
    head, rest = text.split("[bus]\n", 1)
    rest = rest[rest.index("\n[timing]"):]
    p = tmp_path / "box.toml"
    p.write_text(f"{head}[bus]\n{bus_lines}\n{rest}")
    return p


@pytest.fixture
def no_python_can_config(monkeypatch):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "load_file_config", lambda *a, **k: {})


def refused(p, **config) -> ConfigError:
    """The ConfigError of both the check without the bus and configure (nothing opens)."""
    with pytest.raises(ConfigError) as ei:
        CanBackend().check_config({"hardware": str(p), **config})
    with pytest.raises(ConfigError) as ej:
        CanBackend().configure({"hardware": str(p), **config})
    assert str(ei.value) == str(ej.value)
    assert len(str(ei.value).splitlines()) == 1, str(ei.value)
    return ei.value


@pytest.mark.parametrize("lines, key, value, hint", [
    ('interface = "virtual"\nchanel = "can0"', "bus.chanel", "can0", "'channel'"),
    ('interface = "socketcan"\nchannel = "can0"\nrecieve_own_messages = false',
     "bus.recieve_own_messages", False, "'receive_own_messages'"),
    ('interface = "socketcan"\nchannel = "can0"\nlocal_loopbak = true', "bus.local_loopbak",
     True, "'local_loopback'"),                 # an interface's own key, misspelt
])
def test_a_misspelt_key_is_refused_naming_file_key_value_and_the_close_match(
        tmp_path, lines, key, value, hint):
    e = refused(hw_file(tmp_path, lines))
    assert e.key == key and e.value == value and e.file.endswith("box.toml")
    assert f"did you mean {hint}" in str(e) and "its options:" in str(e), str(e)


def test_a_misspelt_interface_key_is_named_not_just_no_usable_interface(
        tmp_path, no_python_can_config):
    e = refused(hw_file(tmp_path, 'interfce = "socketcan"\nchannel = "can0"'))
    assert e.key == "bus.interfce" and e.value == "socketcan"
    assert "did you mean 'interface'" in str(e) and "no interface is configured" in str(e)


def test_an_unknown_interface_is_refused_listing_the_valid_ones(tmp_path):
    e = refused(hw_file(tmp_path, 'interface = "socketcann"\nchannel = "can0"'))
    assert e.key == "bus.interface" and e.value == "socketcann"
    assert "did you mean 'socketcan'" in str(e)
    assert all(i in str(e) for i in ("virtual", "pcan", "kvaser", "udp_multicast"))
    assert "did you mean 'socketcan'" in str(refused(hw_file(
        tmp_path, 'interface = "SocketCAN"\nchannel = "can0"')))


def test_a_key_of_another_interface_is_refused_with_this_ones_options(tmp_path):
    e = refused(hw_file(tmp_path, 'interface = "socketcan"\nchannel = "can0"\n'
                                  'tty_baudrate = 115200'))       # slcan's
    assert e.key == "bus.tty_baudrate" and "interface 'socketcan'" in str(e)
    assert "local_loopback" in str(e) and "ignore_rx_error_frames" in str(e)


@pytest.mark.parametrize("lines, key, why", [
    ('interface = "virtual"\nchannel = "x"\nfd = "false"', "bus.fd", "true or false"),
    ('interface = "virtual"\nchannel = "x"\nreceive_own_messages = 1',
     "bus.receive_own_messages", "true or false"),
    ('interface = "virtual"\nchannel = "x"\npreserve_timestamps = "yes"',
     "bus.preserve_timestamps", "true or false"),              # bool by its signature
    ('interface = "virtual"\nchannel = "x"\nrx_queue_size = 10.5', "bus.rx_queue_size",
     "integer"),
    ('interface = "virtual"\nchannel = true', "bus.channel", "string"),
    ('interface = "virtual"\nchannel = 1.5', "bus.channel", "string"),
    ('interface = "virtual"\nchannel = "x"\nbitrate = "1M"', "bus.bitrate", "bit/s"),
    ('interface = 3\nchannel = "x"', "bus.interface", "not a python-can interface"),
    ('interface = "virtual"\nchannel = "x"\ncan_filters = [{ can_id = 0x100 }]',
     "bus.can_filters", "can_mask"),
    ('bustype = "virtual"\nchannel = "x"', "bus.bustype", "write interface"),
    ('interface = "virtual"\nchannel = "x"\nconfig_context = "lab"', "bus.config_context",
     "python_can_context"),
])
def test_wrong_types_and_keys_that_belong_elsewhere_are_refused(tmp_path, lines, key, why):
    e = refused(hw_file(tmp_path, lines))
    assert e.key == key and why in str(e), str(e)


def test_bit_timing_keys_only_where_the_interface_takes_timing_and_as_a_whole_set(tmp_path):
    full = "f_clock = 8000000\nbrp = 1\ntseg1 = 5\ntseg2 = 2\nsjw = 1\nnof_samples = 1"
    e = refused(hw_file(tmp_path, f'interface = "virtual"\nchannel = "x"\n{full}'))
    assert e.key == "bus.f_clock" and "interface 'virtual'" in str(e)
    e = refused(hw_file(tmp_path, 'interface = "slcan"\nchannel = "/dev/ttyACM0"\nbrp = 1'))
    assert e.key == "bus.brp" and "whole set" in str(e) and "nof_samples" in str(e)
    got = CanBackend().check_config(
        {"hardware": str(hw_file(tmp_path, f'interface = "slcan"\nchannel = "/dev/ttyACM0"\n'
                                           f'{full}'))})
    assert "interface 'slcan'" in got["checked"]


def test_what_python_can_takes_passes(tmp_path):
    lines = ('interface = "socketcan"\nchannel = "can0"\nbitrate = 1000000\nfd = false\n'
             'local_loopback = true\nignore_rx_error_frames = false\n'
             'can_filters = [{ can_id = 0x100, can_mask = 0x700, extended = false }]')
    got = CanBackend().check_config({"hardware": str(hw_file(tmp_path, lines))})
    assert "interface 'socketcan' channel 'can0'" in got["checked"]
    got = CanBackend().check_config({"hardware": str(hw_file(
        tmp_path, 'interface = "virtual"\nchannel = 0\nrx_queue_size = 100\n'
                  'preserve_timestamps = false\nreceive_own_messages = false\n'
                  'ignore_config = true'))})
    assert "interface 'virtual' channel 0" in got["checked"]
    CanBackend().check_config({"hardware": str(HW), "bus": {"interface": "virtual",
                                                            "channel": "x"}})


def test_the_backend_bus_option_is_checked_naming_its_key():
    with pytest.raises(ConfigError, match="did you mean 'channel'") as ei:
        CanBackend().configure({"bus": {"interface": "virtual", "chanel": "x"}})
    assert ei.value.key == "backend.bus.chanel" and ei.value.file is None


def test_interface_keys_come_from_the_bus_class_signature_kwargs_and_docstrings():
    sc = interface_keys("socketcan")
    assert sc["local_loopback"] == "bool" and sc["channel"] == "str"
    assert interface_keys("kvaser")["accept_virtual"] == "bool"      # read from **kwargs
    assert "f_clock_mhz" in interface_keys("pcan")                   # its docstring only
    assert interface_keys("virtual")["rx_queue_size"] == "int"
    assert interface_keys("warp_drive") is None


def test_hw_check_and_can_box_refuse_a_typo_in_bus_as_one_line(tmp_path, capsys):
    p = hw_file(tmp_path, f'interface = "virtual"\nchanel = "exo-{uuid.uuid4().hex[:8]}"')
    for argv in (["hw", "check", "--backend", "can", "--hardware", str(p)],
                 ["can-box", "--hardware", str(p), "--duration", "0.01"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert f"{p}: key 'bus.chanel'" in err and "did you mean 'channel'" in err, err


def test_the_bus_opens_with_the_configuration_file_chosen_not_python_cans_default_again(
        tmp_path, monkeypatch):
    """python-can's configuration is read once, from the file python_can_config names: the
    bus opened with can.Bus(**cfg), which read python-can's default files (~/.canrc) again
    and added what they had (here receive_own_messages: a bus echoing its own frames)."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setenv("HOME", str(tmp_path))       # ~/.canrc: one of python-can's files
    (tmp_path / ".canrc").write_text("[default]\nreceive_own_messages = True\n")
    chosen = tmp_path / "rig.ini"
    chosen.write_text(f"[default]\ninterface = virtual\nchannel = exo-{uuid.uuid4().hex[:8]}\n")
    from exoapp.io.can_config import open_bus
    from exoapp.io.can_protocol import load_protocol

    _, root = load_protocol(str(hw_file(tmp_path, "")))
    bus, owned, _label = open_bus(root.table("bus", required=False),
                                  {"python_can_config": str(chosen)})
    try:
        assert owned and bus.channel_id.startswith("exo-")
        assert bus.receive_own_messages is False
    finally:
        bus.shutdown()


@pytest.mark.parametrize("argv, option", [
    (["hw", "check", "--backend", "can", "--interface", "bogus"], "--interface"),
    (["can-box", "--interface", "virtual", "--bitrate", "-5", "--duration", "0.01"],
     "--bitrate"),
    (["calibrate", "stiction", "--backend", "can", "--interface", "bogus"], "--interface"),
])
def test_a_bus_option_of_the_command_line_is_named_as_that_option(argv, option, capsys):
    """It was "key 'backend.bus.interface'": a key the user never wrote."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"exoapp: error: {option}: "), err
    assert "backend.bus" not in err
