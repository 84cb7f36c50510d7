"""The ``sim`` backend adapter over exoapp.sim.plant.SimPlant."""

from __future__ import annotations

import pytest

from exoapp.errors import ConfigError
from exoapp.io.channels import Command
from exoapp.io.registry import open_backend
from exoapp.io.sim_backend import SimBackend


def test_sim_backend_is_the_registered_sim():
    b = open_backend("sim", {"mechanics": "clamped"})
    assert isinstance(b, SimBackend) and b.supports_lockstep
    b.close()


def test_sync_holds_the_last_command_and_vents_to_zero_force():
    b = open_backend("sim", {"mechanics": "clamped", "plant": {"sensor_noise": False}})
    b.activate()
    b.write(Command(10.0, 0.0))
    for k in range(1, 501):                          # the DAQ latency is one tick
        b.sync(k * 1e-3)
    s = b.read()
    assert s.t_s == pytest.approx(0.5) and s.force_N > 1000 and s.seq >= 1
    assert b.plant.command == Command(10.0, 0.0)
    b.deactivate()                                   # writes the safe command
    b.activate()
    for k in range(1, 2001):
        b.sync(0.5 + k * 1e-3)
    assert abs(b.read().force_N) < 5.0
    b.close()


def test_unknown_keys_are_config_errors():
    with pytest.raises(ConfigError, match="backend.bogus"):
        open_backend("sim", {"bogus": 1})
    with pytest.raises(ConfigError, match="backend.plant.nope"):
        open_backend("sim", {"plant": {"nope": 1}})
