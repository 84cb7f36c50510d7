"""The console's textual-free parts: telemetry view, braille raster, key map, helpers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from exoapp.session.codes import State
from exoapp.tui.calib_job import fit_curves, result_objects, summary_lines
from exoapp.tui.keys import KEYMAP
from exoapp.tui.raster import nice_limits, render
from exoapp.tui.screens.setup import field_of_error
from exoapp.tui.view import TelemetryView, cause_name
from tests.tui.fakes import STICTION, VALVE, VISCOUS, rows

DOC = Path(__file__).resolve().parents[2] / "docs" / "tui.md"


def test_view_window_counters_health():
    v = TelemetryView(nominal_Hz=500, window_s=10)
    assert v.empty and v.state is None and "starting" in v.reason()
    v.push(rows(State.TRACK, 0.0, 30.0, rep=1), skipped=7)
    t, (f,) = v.window("force_N")
    assert t[0] >= -10.0 - 1e-9 and t[-1] == 0.0 and len(f) == len(t) == 5001
    c = v.counters()
    assert (c["set"], c["sets"], c["rep"], c["reps"]) == (1, 2, 2, 2)
    h = v.health()
    assert h.rate_Hz == pytest.approx(500, rel=1e-6) and h.ui_missed == 7
    assert h.late_ticks == 0 and h.lateness_p99_ms < 0.01
    assert v.reason() == "tracking set 1, repetition 2 of 2"
    late = rows(State.TRACK, 30.0, 1.0)
    late[5, 14] = 0.004                       # lateness_s: two periods late
    v.push(late)
    assert v.health().late_ticks == 1


def test_view_emg_wait_rest_and_fault_texts():
    v = TelemetryView(nominal_Hz=500)
    v.push(rows(State.WAIT_EMG, 0.0, 1.0))
    assert "s: let the subject start" in v.reason()
    v.hold = False
    assert v.reason().startswith("waiting for EMG: 0.0") and "< 0.050" in v.reason()
    v.push(rows(State.REST, 1.0, 0.5, rest_s=0.4))
    assert v.reason() == "rest after set 1: 0.4 s left (n: skip)"
    assert v.safety() == (True, "OK: all limits hold")
    v.event({"kind": "transition", "trigger": "fault", "source": "rest", "dest": "fault",
             "reason": "external: operator emergency stop", "cause": "external"})
    v.push(rows(State.FAULT, 1.5, 0.5, fault_code=14))
    assert v.safety() == (False, "FAULT (external)\noperator emergency stop")
    assert v.last_reason() == ("fault: rest -> fault (external: operator emergency stop)")
    v.event({"kind": "transition", "trigger": "reset", "source": "fault", "dest": "idle",
             "reason": "operator"})
    v.push(rows(State.IDLE, 2.0, 0.1))
    assert v.safety()[0] and v.fault_cause is None


def test_a_session_that_ended_on_a_fault_before_any_telemetry_shows_it():
    # the supervisor stopped the in-session stiction test (an overrun): no FAULT state
    # or fault code ever reached the console, and it said "OK: all limits hold"
    v = TelemetryView(nominal_Hz=500)
    v.ended({"outcome": "calibration_failed", "directory": "d", "faults": [
        {"cause": "overrun", "reason": "overrun: tick started 160.949 ms late > 5.000 ms "
                                       "(sample 12, backend t=0.0120 s)"}]})
    ok, text = v.safety()
    assert not ok and text.startswith("FAULT (overrun)\ntick started 160.949 ms late")
    v = TelemetryView(nominal_Hz=500)
    v.ended({"outcome": "completed", "directory": "d", "faults": []})
    assert v.safety() == (True, "OK: all limits hold")
    # a fault reset before the session completed is history, not the state at the end
    v = TelemetryView(nominal_Hz=500)
    v.push(rows(State.DONE, 0.0, 0.5))
    v.ended({"outcome": "completed", "directory": "d", "faults": [
        {"cause": "velocity_limit", "reason": "velocity_limit: knee 3.2 rad/s"}]})
    assert v.safety() == (True, "OK: all limits hold")


def test_cause_names():
    assert cause_name(0) is None and cause_name(math.nan) is None
    assert cause_name(14) == "external" and cause_name(4) == "overrun"
    assert cause_name(99) == "other"


def test_raster_is_connected_and_deterministic():
    x = np.linspace(0, 1, 7)                  # sparse: interpolated, no gaps
    a = render(30, 4, [(x, x)], (0, 1), (0, 1))
    b = render(30, 4, [(x, x)], (0, 1), (0, 1))
    assert a.chars == b.chars
    cols = {c for row in a.chars for c, ch in enumerate(row) if ch != " "}
    assert cols == set(range(30))
    assert all(len(r) == 30 for r in a.chars)
    runs = a.runs(0)
    assert "".join(t for t, _ in runs) == a.chars[0]
    h = render(10, 2, [], (0, 1), (0, 1), hlines=[0.5])
    assert any(ch != " " for row in h.chars for ch in row)
    assert nice_limits(1.0, 1.0)[0] < 1.0 < nice_limits(1.0, 1.0)[1]
    assert nice_limits(math.nan, 1.0) == (-1.0, 1.0)


def test_nan_breaks_lines():
    x = np.linspace(0, 1, 200)
    y = np.where((x > 0.4) & (x < 0.6), np.nan, 0.5)
    c = render(20, 2, [(x, y)], (0, 1), (0, 1))
    col = ["".join(r[i] for r in c.chars) for i in range(20)]
    assert col[10].strip() == "" and col[2].strip() != ""


def test_calibration_texts_and_fits():
    assert summary_lines("stiction", STICTION)[0] == "stiction 62.0 N"
    assert summary_lines("viscous", VISCOUS)[0] == "C_v 199.2 N s/m"
    assert len(summary_lines("valve", VALVE)) == 3
    for kind, res in (("stiction", STICTION), ("viscous", VISCOUS), ("valve", VALVE)):
        series, labels, axes = fit_curves(kind, res)
        assert len(series) == len(labels) and {"x", "y"} <= set(axes)
    objs = result_objects({"valve": VALVE, "stiction": STICTION})
    assert objs["valve"].taus_s == (0.25, 0.14, 0.1)


def test_field_of_error():
    assert field_of_error("device", "x") == "device"
    assert field_of_error("controller.gains.kp", "x") == "controller"
    assert field_of_error("sets[0].profile", "x") == "protocol"
    assert field_of_error(None, "unknown backend 'foo'; known: sim") == "backend"


def test_docs_list_every_key():
    text = DOC.read_text(encoding="utf-8")
    for _, keys, _ in KEYMAP:
        assert f"`{keys}`" in text, keys
