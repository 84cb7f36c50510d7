"""Sessions end to end over the CAN backend against the actuator-box emulator (virtual bus)."""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np
import pytest

from exoapp.model.device import load_device
from exoapp.session.codes import State
from exoapp.session.emulated import open_emulated_can
from exoapp.session.protocol import load_protocol
from exoapp.session.run import build_subject, run_session
from exoapp.session.samples import read_session

from tests.session.test_session_run import _protocol

SETS = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 2\n'


def _stats(directory):
    """Mean true target force, the median and 90th percentile of its absolute error, and
    the RMS actuator tracking error. The error's tail (a few samples at stroke starts and
    stuck dwells) differs between any two noise realizations -- its RMS over two
    repetitions ranges 10-34 N over seeds on either backend -- so the comparison uses
    the distribution's body, which is stable (median ~2 N, p90 ~7-11 N)."""
    s = read_session(directory)
    sel = (s.column("state") == State.TRACK) & (s.column("direction") > 0)
    ft = s.column("f_true_rectus_femoris")[sel]
    err = np.abs(ft - s.column("desired_muscle_force_N")[sel])
    fa, fm = s.column("desired_actuator_force_N")[sel], s.column("force_N")[sel]
    return (float(np.mean(ft)), float(np.median(err)), float(np.percentile(err, 90)),
            float(np.sqrt(np.mean((fm - fa) ** 2))), s)


def test_same_session_over_can_as_over_sim(tmp_path):
    p = dataclasses.replace(load_protocol(_protocol(tmp_path, SETS)), loop_rate_Hz=1000)
    sim = run_session(p, out_dir=tmp_path / "sim", seed=5)
    pc = dataclasses.replace(p, backend="can",
                             backend_options=MappingProxyType({"emulator": True}))
    over_can = run_session(pc, out_dir=tmp_path / "can", seed=5)
    assert sim.outcome == over_can.outcome == "completed"
    m_sim, med_sim, p90_sim, fa_sim, _ = _stats(sim.directory)
    m_can, med_can, p90_can, fa_can, s_can = _stats(over_can.directory)
    assert s_can.manifest["backend"] == "can"
    # same results within noise: mean target force, its error and the actuator tracking
    assert m_can == pytest.approx(m_sim, rel=0.08)
    assert med_can == pytest.approx(med_sim, rel=0.3, abs=1.0)
    assert p90_can == pytest.approx(p90_sim, rel=0.5, abs=3.0)
    assert fa_can == pytest.approx(fa_sim, rel=0.5, abs=10.0)


@pytest.mark.parametrize("kind", ["silent", "drop_tx", "corrupt_tx", "corrupt_rx", "bus_off"])
def test_can_fault_mid_session_vents_and_is_recorded(tmp_path, kind):
    p = dataclasses.replace(load_protocol(_protocol(tmp_path, SETS)), loop_rate_Hz=1000,
                            backend="can")
    device = load_device(p.device)
    plant = {"emg_muscles": (p.target_muscle,),
             "posture_rad": (math.pi / 2, p.range_rad[0], 0.0)}
    backend = open_emulated_can(device, build_subject(p), plant, 7, 1000, {})
    backend.box.inject(kind, start_s=7.0)
    try:
        res = run_session(p, backend=backend, out_dir=tmp_path, max_duration_s=30)
    finally:
        backend.close()
    assert res.outcome == "fault"
    s = read_session(res.directory)
    faults = s.manifest["faults"]
    assert faults and faults[0]["cause"] in ("backend_io", "sensor_stale")
    # the box itself vented: its valves are at 0 V at the end
    assert backend.plant.command.valve_a_V == 0.0 and backend.plant.command.valve_b_V == 0.0
