"""The control loop end to end over CAN against the actuator-box emulator."""

from __future__ import annotations

import time
import uuid

import can
import numpy as np
import pytest

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import COL
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.io.can_backend import CanBackend
from exoapp.io.sim_backend import SimBackend
from exoapp.model.device import load_device
from exoapp.sim.canbox import CanBox, CanBoxConfig
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant
from plugins.pi import PIController
from tests.io.test_can_backend import rig_factory  # noqa: F401 (fixture)
from tests.io.test_can_faults import PI


def _loop(backend, lockstep=True, stale_ticks=1, rate_hz=1000.0, ref=500.0, **limits):
    sup = SafetySupervisor(SafetyLimits.for_device("sim_rig", stale_ticks=stale_ticks,
                                                   **limits))
    return ControlLoop(backend, PIController(PI), {"kind": "constant", "force_N": ref},
                       supervisor=sup,
                       config=LoopConfig(rate_hz=rate_hz, lockstep=lockstep,
                                         watchdog_s=None if lockstep else 0.05,
                                         stop_on_fault=True, freeze_gc=lockstep))


def test_pi_force_loop_over_can_tracks_like_the_sim_backend(rig_factory):
    r = rig_factory()
    res = _loop(r.backend).run(duration_s=0.8)
    assert res.fault is None and res.ticks == 800
    f = res.log.data[:, COL["force_N"]]
    assert abs(f[-100:].mean() - 500.0) < 10.0
    sim = SimBackend().configure({"device": "sim_rig", "mechanics": "clamped", "seed": 3})
    ref = _loop(sim).run(duration_s=0.8).log.data[:, COL["force_N"]]
    sim.close()
    r.box.advance(0.005)
    # same plant behind CAN: the same settling, up to the bus' one-tick delay/quantization
    assert abs(f[-100:].mean() - ref[-100:].mean()) < 5.0
    assert abs(np.argmax(f > 450.0) - np.argmax(ref > 450.0)) <= 20
    assert r.box.state_name == "idle" and r.box.vented        # left vented and disarmed


def test_knee_mechanics_and_position_from_the_box_frame(rig_factory):
    r = rig_factory(mechanics="knee")
    res = _loop(r.backend, ref=0.0).run(duration_s=0.3)
    d = res.log.data
    assert res.fault is None
    assert np.all(np.isfinite(d[:, COL["knee_angle_rad"]]))   # from BOX_SENSORS_2
    rod = d[-1, COL["rod_position_m"]]
    assert rod == pytest.approx(r.box.plant.rod_position_m, abs=2e-3)


@pytest.mark.realtime
def test_loop_over_can_in_real_time_with_a_threaded_box():
    ch = f"exo-rt-{uuid.uuid4().hex[:8]}"
    box_bus = can.Bus(interface="virtual", channel=ch)
    plant = SimPlant(load_device("sim_rig"), None, PlantConfig(mechanics="clamped", seed=3))
    box = CanBox(box_bus, plant=plant, config=CanBoxConfig(rate_hz=1000.0)).start()
    b = CanBackend().configure({"bus": {"interface": "virtual", "channel": ch},
                                "timing": {"heartbeat_timeout_s": 0.1}})
    try:
        # real time on a shared CI machine, box and loop in one interpreter (one GIL):
        # generous timing limits, no gc.collect() stall at the start (freeze_gc off: in
        # a large test process it holds the GIL for tens of ms, starving the box thread);
        # staleness tolerates the two unsynchronized clocks (box 1 kHz, loop 500 Hz)
        loop = _loop(b, lockstep=False, stale_ticks=20, rate_hz=500.0, max_lateness_s=0.05,
                     plugin_budget_s=0.05)
        res = loop.run(duration_s=0.6)
        assert res.fault is None, res.fault
        f = res.log.data[:, COL["force_N"]]
        assert f[-50:].mean() > 300.0
        assert box.stats["setpoints"] > 200
    finally:
        b.close()
        time.sleep(0.03)                       # the box reads the safe setpoint and disarm
        box.stop()
        box_bus.shutdown()
    assert box.vented and box.state_name == "idle"
