"""``sim`` backend: the simulated plant (:class:`exoapp.sim.plant.SimPlant`) behind the bus.

Time: :meth:`~exoapp.io.bus.Backend.sync` advances the plant to the loop's time with the
last written command held (zero-order hold, as a DAQ's analog outputs): in real time that is
the wall clock since the loop started, in lockstep a virtual clock. ``read()`` returns the
plant's sensor readings (noise, latency, quantization, injected faults).

Configuration keys (all optional):

=================  ======================================================================
``device``         device file or shipped name (default: the default device, ``sim_rig``)
``mechanics``      ``knee`` (default) | ``leg3`` | ``clamped`` | ``free_rod``
``subject``        None (passive leg, default) | ``"default"`` | a VirtualSubject
``seed``           seed of every random stream
``plant``          mapping of further :class:`exoapp.sim.config.PlantConfig` fields
                   (``clamp_rod_m``, ``sensor_noise``, ``friction``, ``faults``, ...)
=================  ======================================================================

Unknown keys raise ConfigError naming the key. The plant stays reachable as ``.plant``
(ground truth for tests, fault injection with ``.plant.inject_fault``).
"""

from __future__ import annotations

import dataclasses
import operator
from typing import Any

from exoapp.errors import ConfigError
from exoapp.io.bus import Backend
from exoapp.io.channels import SAFE_COMMAND, Command, Sample

__all__ = ["SimBackend"]

_KEYS = ("device", "mechanics", "subject", "seed", "plant")


class SimBackend(Backend):
    name = "sim"
    supports_lockstep = True

    def check_config(self, config=None) -> dict[str, Any]:
        """The keys and the plant options checked as :meth:`configure` checks them (the
        plant's values by :class:`~exoapp.sim.config.PlantConfig`), nothing built."""
        config = dict(config or {})
        self._plant_fields(config)
        return {"emg_muscles": (), "checked": "its options (the simulator)",
                "not_checked": "nothing more"}

    @staticmethod
    def _plant_fields(config: dict[str, Any]) -> dict[str, Any]:
        from exoapp.sim.config import PlantConfig

        for k in config:
            if k not in _KEYS:
                raise ConfigError(f"unknown sim backend option (known: {', '.join(_KEYS)})",
                                  key=f"backend.{k}", value=config[k])
        plant = config.get("plant") or {}
        if not isinstance(plant, dict):
            raise ConfigError("must be a table of plant options", key="backend.plant",
                              value=plant)
        fields = dict(plant)
        known = {f.name for f in dataclasses.fields(PlantConfig)}
        for k in fields:
            if k not in known:
                raise ConfigError("unknown plant option", key=f"backend.plant.{k}",
                                  value=fields[k])
        if "mechanics" in config:
            fields["mechanics"] = config["mechanics"]
        if "seed" in config:
            seed = config["seed"]
            try:
                if isinstance(seed, bool):
                    raise TypeError
                fields["seed"] = operator.index(seed)
            except TypeError:
                raise ConfigError("must be an integer", key="backend.seed",
                                  value=seed) from None
        fields.setdefault("initial_spool_V", SAFE_COMMAND.valve_a_V)
        try:
            PlantConfig(**fields)
        except TypeError as e:
            raise ConfigError(f"bad plant option: {e}", key="backend.plant",
                              value=None) from e
        return fields

    def _configure(self, config: dict[str, Any]) -> None:
        from exoapp.model.device import Device, load_device
        from exoapp.sim.config import PlantConfig
        from exoapp.sim.plant import SimPlant
        from exoapp.sim.subject import VirtualSubject

        fields = self._plant_fields(config)
        dev = config.get("device")
        device = dev if isinstance(dev, Device) else load_device(dev)
        subject = config.get("subject")
        if subject == "default":
            subject = VirtualSubject()
        elif subject is not None and not isinstance(subject, VirtualSubject):
            raise ConfigError("must be None, 'default' or a VirtualSubject",
                              key="backend.subject", value=subject)
        self.device = device
        self.plant = SimPlant(device, subject, PlantConfig(**fields))
        self.emg_muscles = tuple(self.plant.emg_muscles)
        self._command = SAFE_COMMAND

    def _activate(self) -> None:
        # each activation's loop clock starts at 0: map it onto the plant's own time so the
        # plant continues (e.g. a calibration run, then the session) instead of stalling
        self._offset = None

    def _sync(self, t_s: float) -> None:
        if getattr(self, "_offset", None) is None:
            # a clock that starts behind the plant is a new loop's: continue from here
            self._offset = self.plant.t - t_s if t_s < self.plant.t - 1e-9 else 0.0
        dt = t_s + self._offset - self.plant.t
        if dt > 1e-9:
            self.plant.step(self._command, dt)

    def _read(self) -> Sample:
        return self.plant.sample()

    def _write(self, command: Command) -> None:
        self._command = command
