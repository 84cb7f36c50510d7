"""Every CAN fault, injected in the emulator while the control loop runs over CAN (lockstep),
ends with the box's valves vented within the heartbeat timeout."""

from __future__ import annotations

import numpy as np
import pytest

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import COL
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.errors import BackendIOError, BackendTimeout, ExoError
from exoapp.io.channels import Command
from exoapp.sim.canlink import JammedBus
from plugins.pi import PIController, PIParams
from tests.io.test_can_backend import HB_TIMEOUT, rig_factory  # noqa: F401 (fixture)

INJECT_AFTER = 0.1       # s of normal running before the fault
PI = PIParams(kp_V_N=0.004, ki_V_Ns=0.03, plant_tau_s=0.1)
SLACK = 0.003            # box ticks between the host's last frame and the box acting on it


def run(rig, duration_s, *, stale_ticks=1, stop_on_fault=True, ref=400.0):
    sup = SafetySupervisor(SafetyLimits.for_device("sim_rig", stale_ticks=stale_ticks))
    loop = ControlLoop(rig.backend, PIController(PI), {"kind": "constant", "force_N": ref},
                       supervisor=sup, config=LoopConfig(lockstep=True, watchdog_s=None,
                                                         stop_on_fault=stop_on_fault))
    err = None
    try:
        res = loop.run(duration_s=duration_s)
    except ExoError as e:
        res, err = None, e
    rig.box.advance(0.005)            # the box reads what the host sent on its way out
    return loop, res, err


def vent_delay(box, t_inject):
    before = [h for h in box.history if t_inject - 0.02 <= h[0] < t_inject]
    assert before and all((a, b) != (0.0, 0.0) for _t, _s, a, b in before), \
        "the box was not commanding before the fault"
    tv = box.first_vented_after(t_inject)
    assert tv is not None, "the box never vented"
    return tv - t_inject


@pytest.mark.parametrize("kind", ["silent", "drop_tx", "corrupt_tx", "replay", "bus_off"])
def test_box_side_loss_host_faults_and_vents(rig_factory, kind):
    r = rig_factory()
    t_inj = r.box.t + INJECT_AFTER
    r.box.inject(kind, start_s=t_inj)
    loop, res, err = run(r, 0.4, stale_ticks=0)      # staleness off: the backend decides
    assert isinstance(err, (BackendTimeout, BackendIOError)), (kind, err, res)
    assert loop.supervisor.fault.cause == "backend_io"
    assert vent_delay(r.box, t_inj) <= HB_TIMEOUT + SLACK
    assert r.backend.last_command.is_safe()
    h = r.backend.health
    if kind == "corrupt_tx":
        assert h["rx_rejected_crc"] > 10
    if kind == "replay":
        assert h["rx_rejected_duplicate"] > 10
    if kind == "bus_off":
        assert h["error_frame_bus_off"] == 1 and isinstance(err, BackendIOError)
        assert r.box.fault_name == "bus_off"
        assert vent_delay(r.box, t_inj) <= 0.0011    # the box vents at once


def test_silent_box_with_the_supervisors_staleness_check(rig_factory):
    r = rig_factory()
    t_inj = r.box.t + INJECT_AFTER
    r.box.inject("silent", start_s=t_inj)
    loop, res, err = run(r, 0.4, stale_ticks=3)
    assert err is None and res.stopped_by == "fault" and res.fault.cause == "sensor_stale"
    assert vent_delay(r.box, t_inj) <= 0.01


@pytest.mark.parametrize("kind", ["drop_rx", "corrupt_rx"])
def test_host_frames_lost_box_vents_itself_host_sees_it(rig_factory, kind):
    r = rig_factory()
    t_inj = r.box.t + INJECT_AFTER
    r.box.inject(kind, start_s=t_inj)
    loop, res, err = run(r, 0.4)
    assert r.box.fault_name == "host_timeout"
    assert vent_delay(r.box, t_inj) <= HB_TIMEOUT + SLACK
    assert isinstance(err, BackendIOError) and "vented itself" in str(err)
    if kind == "corrupt_rx":
        assert r.box.stats["rx_rejected_crc"] > 10


def test_sporadic_drops_and_reordering_are_tolerated_and_counted(rig_factory):
    r = rig_factory()
    r.box.inject("drop_tx", start_s=r.box.t + 0.05, probability=0.03)
    r.box.inject("reorder", start_s=r.box.t + 0.05)
    loop, res, err = run(r, 0.5, stale_ticks=5)
    assert err is None and res.fault is None, res.fault
    seq = res.log.data[:, COL["seq"]]
    assert np.all(np.diff(seq) >= 0)                 # never a sample from the past
    h = r.backend.health
    assert h["rx_rejected_old"] > 100                # the late copies were refused
    assert r.backend._assembler.incomplete + sum(
        c.lost for c in r.backend._counters.values()) > 0
    assert abs(res.log.data[-50:, COL["force_N"]].mean() - 400.0) < 20.0


def test_error_passive_warns_or_faults_as_configured(rig_factory):
    r = rig_factory()
    r.box.inject("error_passive", start_s=r.box.t + 0.05, duration_s=0.1)
    loop, res, err = run(r, 0.3)
    assert err is None and res.fault is None
    assert r.backend.health["error_frame_error_passive"] == 1
    assert r.backend.health["error_frame_error_active"] == 1
    r2 = rig_factory(timing={"on_error_passive": "fault"})
    t_inj = r2.box.t + INJECT_AFTER
    r2.box.inject("error_passive", start_s=t_inj)
    loop, res, err = run(r2, 0.3)
    assert isinstance(err, BackendIOError) and "error-passive" in str(err)
    assert vent_delay(r2.box, t_inj) <= HB_TIMEOUT + SLACK


@pytest.mark.parametrize("flushable", [True, False])
def test_send_buffer_full_no_stale_setpoint_after_recovery(rig_factory, flushable):
    r = rig_factory(wrap=lambda bus: JammedBus(bus, queue_size=8, flushable=flushable))
    jam: JammedBus = r.host_bus
    b, box = r.backend, r.box
    b.activate()
    r.step(50, Command(7.0, 3.0))
    t_inj = box.t
    jam.jam()                                        # the adapter cannot transmit
    # whichever comes first: the box reports that it vented, or the host's own limit
    with pytest.raises(BackendIOError, match="send buffer full|vented itself"):
        r.step(200, Command(9.0, 1.0))               # the setpoints of the jam
    assert box.fault_name in ("setpoint_timeout", "host_timeout")
    assert vent_delay(box, t_inj) <= HB_TIMEOUT + SLACK
    assert b.health["send_tx_full"] > 0 and b.health["setpoints_dropped"] > 0
    b.deactivate()                                   # best effort while jammed: no raise
    jam.unjam()                                      # recovery
    box.advance(0.01)
    stale = [b.protocol.decode(m) for m in jam.stale_frames]
    stale_setpoints = [f.values for f in stale if f.role == "setpoint"
                       and (f.values["valve_a_V"], f.values["valve_b_V"]) != (0.0, 0.0)]
    if flushable:                                    # flushed when the link fault latched
        assert jam.flushes > 0 and not stale_setpoints
    else:                                            # stale setpoints went out: refused
        assert stale_setpoints and box.stats["setpoints_ignored"] >= len(stale_setpoints)
    assert all((a, b_) != (9.0, 1.0) for _t, _s, a, b_ in box.history)
    assert box.vented
    b.activate()                                     # re-arm: a new epoch
    r.step(20, Command(6.0, 4.0))
    assert box.applied == Command(6.0, 4.0) and box.state_name == "armed"


def test_host_bus_off_on_send_latches_and_recovers_with_new_epoch(rig_factory):
    r = rig_factory(wrap=lambda bus: JammedBus(bus, flushable=False))
    jam: JammedBus = r.host_bus
    b, box = r.backend, r.box
    b.activate()
    epoch = box.epoch
    r.step(20, Command(7.0, 3.0))
    t_inj = box.t
    jam.jam(bus_off=True)
    with pytest.raises(BackendIOError, match="bus-off"):
        r.step(1, Command(7.0, 3.0))
    b.write_safe()                                   # never raises on the way out
    with pytest.raises(BackendIOError, match="bus-off"):
        b.write(Command(7.0, 3.0))
    box.advance(0.1)
    assert vent_delay(box, t_inj) <= HB_TIMEOUT + SLACK
    jam.unjam()
    b.deactivate()
    b.activate()
    assert box.epoch == epoch + 1
    r.step(10, Command(6.0, 4.0))
    assert box.applied == Command(6.0, 4.0)


def test_bus_off_recovery_box_stays_vented_until_rearmed(rig_factory):
    r = rig_factory()
    b, box = r.backend, r.box
    b.activate()
    r.step(20, Command(7.0, 3.0))
    box.inject("bus_off", duration_s=0.02)
    with pytest.raises(BackendIOError, match="bus-off"):
        r.step(5, Command(7.0, 3.0))
    old_epoch = box.epoch
    box.advance(0.05)                                # the bus recovered meanwhile
    assert box.state_name == "fault"
    # a setpoint of the old epoch (e.g. still queued somewhere) is ignored
    r.host_bus.send(b.protocol.encode("setpoint", {"valve_a_V": 9.0, "valve_b_V": 1.0,
                                                   "epoch": old_epoch},
                                      b._tx_count["setpoint"] + 1))
    box.advance(0.002)
    assert box.vented and box.stats["setpoints_ignored"] >= 1
    b.deactivate()
    b.activate()
    r.step(10, Command(6.0, 4.0))
    assert box.applied == Command(6.0, 4.0)
    assert b.health["error_frame_restarted"] == 1
