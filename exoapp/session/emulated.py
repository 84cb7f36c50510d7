"""A session's backend on the CAN actuator-box emulator, in process (tests, benchmarks).

``backend = "can"`` with ``[backend_options] emulator = true`` runs the whole stack over
python-can's ``virtual`` interface against :class:`exoapp.sim.canbox.CanBox`: the same
simulated plant and virtual subject as the ``sim`` backend, but every setpoint, sensor
sample, heartbeat and fault crosses the DBC protocol (encoding, alive counters, CRC,
timeouts). The box is stepped in lockstep with the loop, so runs are deterministic.

The emulator's plant is attached to the backend as ``backend.plant`` *for ground truth and
the virtual subject's intent only* (a real box has neither); the control path never reads
it.
"""

from __future__ import annotations

import itertools
import os

__all__ = ["open_emulated_can"]

_channels = itertools.count()


def open_emulated_can(device, subject, plant_options: dict, seed: int, rate_Hz: float,
                      options: dict):
    """A configured :class:`~exoapp.io.can_backend.CanBackend` wired to a fresh emulator."""
    import can

    from exoapp.io.can_backend import CanBackend
    from exoapp.sim.canbox import CanBox, CanBoxConfig
    from exoapp.sim.config import PlantConfig
    from exoapp.sim.plant import SimPlant

    # the box samples at >= 1 kHz (a loop or a calibration at 1 kHz must see fresh frames)
    box_rate = max(1000.0, float(rate_Hz))
    plant_options = dict(plant_options, control_period_s=1.0 / box_rate)
    ch = f"exoapp-emulated-{os.getpid()}-{next(_channels)}"
    box_bus = can.Bus(interface="virtual", channel=ch)
    host_bus = can.Bus(interface="virtual", channel=ch)
    plant = SimPlant(device, subject, PlantConfig(mechanics="knee", seed=int(seed),
                                                  **plant_options))
    box = CanBox(box_bus, plant=plant, device=device,
                 config=CanBoxConfig(rate_hz=box_rate, seed=int(seed)))
    cfg = {k: v for k, v in options.items() if k not in ("emulator", "plant")}
    cfg.update(bus=host_bus, lockstep_box=box)
    backend = CanBackend()
    backend.configure(cfg)
    backend.plant = plant            # ground truth / subject intent only (module doc)
    backend.box = box                # the emulator itself (fault injection in tests)
    _close = backend.close

    def close() -> None:
        try:
            _close()
        finally:
            host_bus.shutdown()
            box_bus.shutdown()

    backend.close = close
    return backend
