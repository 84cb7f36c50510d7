"""I/O bus: lifecycle, typed errors, registry."""

from __future__ import annotations

import math

import pytest

from exoapp.errors import BackendIOError, BackendTimeout, BackendUnavailable
from exoapp.io.bus import Backend, BusState, BusStateError
from exoapp.io.channels import (CHANNEL_UNITS, SAFE_COMMAND, Command, Sample, channel_unit)
from exoapp.io.registry import (available_backends, backend_class, open_backend,
                                register_backend)
from tests.doubles import FirstOrderBackend


def test_lifecycle_and_safe_command_on_transitions():
    b = FirstOrderBackend()
    assert b.state is BusState.UNCONFIGURED
    with pytest.raises(BusStateError):
        b.read()
    b.configure({})
    assert b.state is BusState.CONFIGURED
    b.read()                                        # reading allowed while configured
    with pytest.raises(BusStateError, match="only while active"):
        b.write(Command(6.0, 4.0))
    b.activate()
    assert b.writes[-1][1] == SAFE_COMMAND         # activation writes the safe command
    b.write(Command(6.0, 4.0))
    assert b.cmd == Command(6.0, 4.0)
    b.deactivate()
    assert b.cmd.is_safe() and b.state is BusState.CONFIGURED
    b.activate()
    b.write(Command(9.0, 1.0))
    b.close()
    assert b.cmd.is_safe() and b.state is BusState.CLOSED
    b.close()                                       # idempotent
    with pytest.raises(BusStateError):
        b.activate()


def test_write_refuses_non_finite_and_clips():
    b = FirstOrderBackend().configure({})
    b.activate()
    with pytest.raises(BackendIOError, match="valve_b_V"):
        b.write(Command(5.0, math.nan))
    b.write(Command(12.0, -3.0))
    assert b.cmd == Command(10.0, 0.0)


class _Flaky(Backend):
    name = "flaky"

    def __init__(self, exc):
        super().__init__()
        self.exc = exc

    def _read(self):
        raise self.exc

    def _write(self, command):
        pass


def test_vendor_errors_are_wrapped():
    b = _Flaky(TimeoutError("no answer")).configure()
    with pytest.raises(BackendTimeout, match="flaky.*read timed out") as ei:
        b.read()
    assert isinstance(ei.value.__cause__, TimeoutError)
    b = _Flaky(OSError("usb gone")).configure()
    with pytest.raises(BackendIOError, match="usb gone"):
        b.read()


def test_read_must_return_sample():
    class Bad(_Flaky):
        def _read(self):
            return {"force_N": 1.0}
    with pytest.raises(BackendIOError, match="not a Sample"):
        Bad(None).configure().read()


def test_registry_builtin_names_and_runtime_registration():
    assert {"sim", "nidaq", "can"} <= set(available_backends())
    register_backend("double", FirstOrderBackend)
    b = open_backend("double", {"supply_Pa": 6e5})
    assert isinstance(b, FirstOrderBackend) and b.supply_Pa == 6e5
    assert backend_class("tests.doubles:FirstOrderBackend") is FirstOrderBackend
    with pytest.raises(BackendUnavailable, match="unknown backend 'nope'.*sim"):
        backend_class("nope")


@pytest.mark.parametrize("name, hint", [("nidaq", "nidaq"), ("can", "can")])
def test_hardware_backends_fail_loudly_never_fall_back(name, hint):
    with pytest.raises(BackendUnavailable, match=f"backend '{hint}'"):
        open_backend(name)


def test_nidaq_without_driver_gives_install_hint(monkeypatch):
    import builtins
    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "nidaqmx":
            raise ImportError("No module named 'nidaqmx'")
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(BackendUnavailable, match=r"pip install 'exoapp\[nidaq\]'"):
        open_backend("nidaq")


def test_channels_units_and_effort_split():
    assert channel_unit("pressure_a_Pa") == "Pa" and channel_unit("emg_vasti_V") == "V"
    assert set(CHANNEL_UNITS) >= {"valve_a_V", "force_N", "rod_position_m"}
    with pytest.raises(KeyError, match="bogus"):
        channel_unit("bogus")
    c = Command.from_effort(2.0)
    assert (c.valve_a_V, c.valve_b_V) == (7.0, 3.0)
    c = Command.from_effort(-9.0)
    assert (c.valve_a_V, c.valve_b_V) == (0.0, 10.0)
    assert SAFE_COMMAND.is_safe() and not Command(5.0, 5.0).is_safe()
    s = Sample(0.0, 1e5, 1e5, 0.0, 0.1)
    assert s.channel("force_N") == 0.0


def test_double_vented_force_is_zero():
    b = FirstOrderBackend().configure({})
    b.activate()
    b.write(Command(10.0, 0.0))
    b.sync(0.5)
    assert b.read().force_N > 100
    b.write(SAFE_COMMAND)
    b.sync(3.0)
    assert abs(b.read().force_N) < 1e-3
