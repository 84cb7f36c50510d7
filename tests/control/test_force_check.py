"""A dead load cell with live pressure sensors (``force_mismatch``,
exoapp.control.force_check): before, nothing tripped - the force limit reads the load cell,
and a force controller closed on a cell reading 0 N opened its valve until the supply's
full force was on the leg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exoapp.control.safety import CAUSES, SafetyLimits, SafetySupervisor, cause_code
from exoapp.io.channels import Command, Sample
from exoapp.model.device import load_device

DEV = load_device("sim_rig_pfc")
CYL = DEV.cylinder
PATM = DEV.supply.atmosphere_Pa


def _pressures_for(force_N: float) -> tuple[float, float]:
    """Chamber pressures (b at atmosphere) whose force on the rod is ``force_N``."""
    return (force_N + PATM * (CYL.area_b_m2 + CYL.area_rod_m2)) / CYL.area_a_m2, PATM


def _run(chamber_N, cell_N, rod_m=lambda t: 0.15, seconds=0.5, limits=None):
    sup = SafetySupervisor(limits or SafetyLimits.for_running(DEV, 1000.0))
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        pa, pb = _pressures_for(chamber_N(t))
        out = sup.filter(Sample(t, pa, pb, cell_N(t), rod_m(t), seq=k + 1),
                         Command(6.0, 4.0), loop_t_s=t)
        if sup.fault is not None:
            return sup, t, out
    return sup, None, None


def test_a_load_cell_reading_nothing_while_the_chambers_push_is_a_fault():
    # the chambers push 800 N from t = 0.1 s, the load cell reads 0 (a DAQ's open input)
    sup, t, out = _run(lambda t: 800.0 if t >= 0.1 else 0.0, lambda t: 0.0)
    assert sup.fault.cause == "force_mismatch" and out.is_safe()
    assert t == pytest.approx(0.11, abs=2e-3)          # FORCE_MISMATCH_S after it began
    msg = sup.fault.message
    assert "'force_N' reads 0 N" in msg and "give 800 N" in msg and "load cell" in msg


def test_what_friction_noise_and_sensor_errors_explain_is_no_fault():
    # the seals' breakaway and sensor errors: 200 N off at 100 N, 400 N off at 1000 N
    sup, _, _ = _run(lambda t: 100.0, lambda t: 100.0 - 200.0 * (math.sin(t * 40) > 0))
    assert sup.fault is None
    sup, _, _ = _run(lambda t: 1000.0, lambda t: 600.0 + 5.0 * math.sin(t * 300))
    assert sup.fault is None
    # a disagreement shorter than FORCE_MISMATCH_S (a spike, a transient) is none either
    sup, _, _ = _run(lambda t: 800.0, lambda t: 0.0 if 0.2 <= t < 0.209 else 800.0)
    assert sup.fault is None


def test_at_the_ends_of_the_stroke_the_cap_takes_the_force():
    # against the end cap the chambers push and the load cell reads little: not checked
    for rod in (0.0, CYL.stroke_m):
        sup, _, _ = _run(lambda t: 800.0, lambda t: 0.0, rod_m=lambda t, r=rod: r)
        assert sup.fault is None
    # ... and the clock restarts when the rod leaves the end
    sup, t, _ = _run(lambda t: 800.0, lambda t: 0.0,
                     rod_m=lambda t: 0.0 if t < 0.3 else 0.15)
    assert sup.fault.cause == "force_mismatch" and t == pytest.approx(0.31, abs=2e-3)


def test_off_in_the_generic_supervisor_on_in_what_runs_a_device():
    sup, _, _ = _run(lambda t: 800.0, lambda t: 0.0, limits=SafetyLimits())
    assert sup.fault is None
    lim = SafetyLimits.for_running(DEV, 1000.0)
    assert lim.force_mismatch_s == 0.01 and lim.chamber_areas_m2 == (
        CYL.area_a_m2, CYL.area_b_m2, CYL.area_rod_m2)
    # 60 N breakaway + 1 % of 10 bar on each sensor over the 80 mm piston + 5 x 2 N + 50 N
    assert lim.force_mismatch_N == pytest.approx(60 + 0.02 * 1e6 * CYL.area_a_m2 + 60)
    # a new cause keeps the recorded codes of the old ones
    assert CAUSES[-1] == "force_mismatch" and cause_code("no_pressure") == 17


def test_a_session_whose_load_cell_dies_while_tracking_faults_within_a_fraction_of_a_second(
        tmp_path):
    """On the simulator: the load cell reads 0 N from the middle of a repetition on. The
    session faults (force_mismatch) and vents within a few ticks (the cylinder at -870 N
    for -670 N planned). Before, the controller opened valve b fully: -1770 N within 50 ms,
    the rectus femoris at 1000 N for 200 N asked, until the knee's velocity limit
    tripped."""
    from exoapp.session.codes import State
    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import run_session
    from exoapp.session.samples import read_session

    when = {}

    def progress(engine):
        if not when and engine.state is State.TRACK and engine.knee > -1.2:
            when["t"] = engine.ctx.now_s
            engine.backend.plant.inject_fault("force_N", "dropout", start_s=0.0)

    res = run_session(load_protocol("thesis_table4"), out_dir=tmp_path, seed=0,
                      progress=progress, max_duration_s=60)
    assert res.outcome == "fault", res
    assert [f["cause"] for f in res.faults] == ["force_mismatch"], res.faults
    d = read_session(res.directory)
    t, st = d.column("t_s"), d.column("state")
    fault_t = t[np.argmax(st == int(State.FAULT))]
    assert 0.0 < fault_t - when["t"] < 0.05, (when, fault_t)
    after = t >= fault_t
    assert (d.column("valve_a_V")[after] == 0).all() and (d.column("valve_b_V")[after] == 0).all()

