"""The session state table (exoapp.session.states): the table itself, each guard, and a
hypothesis state machine firing random triggers and context changes."""

from __future__ import annotations

import math
from collections import deque

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from exoapp.cli import main
from exoapp.io.channels import SAFE_COMMAND, Command
from exoapp.session import diagram
from exoapp.session.codes import State
from exoapp.session.recorder import Recorder, read_session
from exoapp.session.states import (ACTION, AUTO_TRIGGERS, FINAL_STATES, OPERATOR_TRIGGERS,
                                   TRANSITIONS, TRIGGERS, SessionContext, SessionMachine,
                                   UnknownTrigger, recorder_callback)

S = State
FORCE_CMD = Command(7.0, 3.0)


def _sources(t) -> list[State]:
    src = t["source"]
    return list(src) if isinstance(src, (list, tuple)) else [src]


def _edges() -> set[tuple[State, State]]:
    return {(s, t["dest"]) for t in TRANSITIONS for s in _sources(t)}


def _ctx(**kw) -> SessionContext:
    base = dict(reps_per_set=(2, 3), rest_s=(1.0, 0.5), dither_s=0.5, hold_s=0.2,
                max_stiction_N=100.0)
    base.update(kw)
    return SessionContext(**base)


def _tracking(ctx: SessionContext | None = None) -> SessionMachine:
    """A machine driven to TRACK (set 0, rep 0)."""
    c = ctx or _ctx()
    m = SessionMachine(c)
    c.stiction_N = 40.0
    assert m.fire("start")
    c.now_s = 1.0
    assert m.poll() == "dither_done"
    c.emg_above_since_s = 1.0
    c.now_s = 1.25
    assert m.poll() == "emg_ok"
    assert m.state is S.TRACK
    return m


# ------------------------------------------------------------------------------ the table
def test_states_are_the_recorder_codes():
    assert [s.name for s in State] == ["IDLE", "CALIBRATE_STICTION", "DITHER", "WAIT_EMG",
                                       "TRACK", "REST", "DONE", "PAUSED", "FAULT", "ABORTED"]
    assert [int(s) for s in State] == list(range(10))
    assert set(ACTION) == set(State)


def test_every_state_reachable_from_idle():
    edges = _edges()
    seen, todo = {S.IDLE}, deque([S.IDLE])
    while todo:
        a = todo.popleft()
        for x, b in edges:
            if x is a and b not in seen:
                seen.add(b)
                todo.append(b)
    assert seen == set(State)


def test_fault_reachable_from_every_state_unconditionally():
    faults = [t for t in TRANSITIONS if t["trigger"] == "fault"]
    assert len(faults) == 1
    assert set(_sources(faults[0])) == set(State)
    assert not faults[0].get("conditions") and not faults[0].get("unless")
    for s in State:
        m = SessionMachine(_ctx())
        m._machine.set_state(s)  # place the machine anywhere
        assert m.fire("fault", cause="test") and m.state is S.FAULT


def test_final_states_and_exits():
    assert FINAL_STATES == {S.DONE, S.ABORTED}
    for t in TRANSITIONS:
        for s in _sources(t):
            if s in FINAL_STATES:
                assert t["trigger"] == "fault"
    assert {t["trigger"] for t in TRANSITIONS if S.FAULT in _sources(t)} == {"fault", "reset"}


def test_abort_from_every_nonfinal_state_except_fault():
    (ab,) = [t for t in TRANSITIONS if t["trigger"] == "abort"]
    assert set(_sources(ab)) == set(State) - FINAL_STATES - {S.FAULT}


def test_no_auto_transitions_and_queued():
    m = SessionMachine(_ctx())
    mach = m._machine
    assert not mach.auto_transitions and mach.has_queue and mach.send_event
    assert not any(name.startswith("to_") for name in mach.events)
    assert set(mach.events) == set(TRIGGERS)
    assert set(OPERATOR_TRIGGERS) | set(AUTO_TRIGGERS) <= set(TRIGGERS)


def test_every_guard_and_action_exists():
    m = SessionMachine(_ctx())
    for t in TRANSITIONS:
        for key in ("conditions", "unless", "before", "after"):
            for name in t.get(key, []):
                assert callable(getattr(m._model, name)), (t, name)


def test_actuator_allowed_and_gate():
    safe = {S.IDLE, S.DONE, S.PAUSED, S.FAULT, S.ABORTED}
    for s in State:
        m = SessionMachine(_ctx())
        m._machine.set_state(s)
        assert m.actuator_allowed() is (s not in safe)
        assert m.gate(FORCE_CMD) is (SAFE_COMMAND if s in safe else FORCE_CMD)


# ------------------------------------------------------------------------------ the guards
def test_start_needs_valid_calibration():
    c = _ctx()
    m = SessionMachine(c)
    assert not m.fire("start") and m.state is S.IDLE
    c.stiction_N = 150.0                        # beyond the device limit
    assert not m.fire("start")
    c.stiction_N = math.nan
    assert not m.fire("start")
    c.stiction_N = 20.0
    assert m.fire("start") and m.state is S.DITHER


def test_calibration_routine():
    c = _ctx()
    m = SessionMachine(c)
    assert m.fire("calibrate") and m.state is S.CALIBRATE_STICTION
    assert m.actuator_allowed()
    assert not m.fire("calibrated")
    c.stiction_N = 30.0
    assert not m.fire("calibration_failed")
    assert m.fire("calibrated") and m.state is S.DITHER
    m2 = SessionMachine(_ctx())
    m2.fire("calibrate")
    assert m2.fire("calibration_failed") and m2.state is S.IDLE


def test_dither_time_and_calibration():
    c = _ctx(stiction_N=10.0)
    m = SessionMachine(c)
    m.fire("start")
    assert c.dither_until_s == pytest.approx(0.5)
    c.now_s = 0.4
    assert not m.fire("dither_done")
    c.now_s = 0.5
    assert m.fire("dither_done") and m.state is S.WAIT_EMG


@pytest.mark.parametrize("where,trigger", [(S.DITHER, "dither_done"), (S.WAIT_EMG, "emg_ok"),
                                           (S.REST, "rest_over"), (S.REST, "skip_rest"),
                                           (S.IDLE, "start")])
def test_calibration_guards_every_way_into_force_states(where, trigger):
    c = _ctx(stiction_N=None, emg_above_since_s=-10.0, now_s=50.0, dither_until_s=0.0,
             rest_until_s=0.0, sets_completed=1)
    m = SessionMachine(c)
    m._machine.set_state(where)
    assert not m.allowed(trigger) and not m.fire(trigger) and m.state is where
    c.stiction_N = 12.0
    assert m.fire(trigger) and m.state is not where


def test_emg_hold():
    c = _ctx(stiction_N=10.0)
    m = SessionMachine(c)
    m.fire("start")
    c.now_s = 1.0
    m.fire("dither_done")
    assert not m.fire("emg_ok")                 # never above threshold
    c.emg_above_since_s = 0.9
    assert not m.fire("emg_ok")                 # above for 0.1 s < hold 0.2 s
    c.now_s = 1.1
    assert m.fire("emg_ok") and m.state is S.TRACK


def test_repetitions_sets_rest_done():
    c = _ctx(final_rest_s=0.8)
    m = _tracking(c)
    assert m.fire("rep_done") and m.state is S.TRACK and c.rep == 1
    assert m.fire("rep_done") and m.state is S.REST and c.sets_completed == 1
    assert m.history[-1].rep == 2        # the transition counts both repetitions done
    assert c.rest_until_s == pytest.approx(c.now_s + 1.0)
    assert not m.fire("rest_over")              # rest not elapsed
    c.now_s += 1.0
    assert m.fire("rest_over") and m.state is S.WAIT_EMG
    assert (c.set_index, c.rep, c.emg_above_since_s) == (1, 0, None)
    c.emg_above_since_s = c.now_s
    c.now_s += 0.2
    assert m.fire("emg_ok")
    for _ in range(2):
        assert m.fire("rep_done") and m.state is S.TRACK
    assert m.fire("rep_done") and m.state is S.REST and c.sets_completed == 2
    assert not m.fire("skip_rest")              # no set left
    # the last REST lasts final_rest_s (the actuator unloads before DONE vents), not the
    # set's rest
    assert c.rest_until_s == pytest.approx(c.now_s + 0.8)
    assert not m.fire("rest_over") and m.state is S.REST
    c.now_s += 0.8
    assert m.fire("rest_over") and m.state is S.DONE
    assert not m.actuator_allowed()
    assert not m.fire("abort") and not m.fire("start")


def test_operator_skips_rest():
    c = _ctx()
    m = _tracking(c)
    m.fire("rep_done")
    m.fire("rep_done")
    assert m.fire("skip_rest", reason="operator") and m.state is S.WAIT_EMG
    assert m.history[-1].reason == "operator"


@pytest.mark.parametrize("where", [S.DITHER, S.WAIT_EMG, S.TRACK, S.REST])
def test_pause_resume_returns_to_origin(where):
    c = _ctx(stiction_N=10.0)
    m = SessionMachine(c)
    m._machine.set_state(where)
    assert m.fire("pause") and m.state is S.PAUSED and c.paused_from is where
    assert not m.actuator_allowed()
    assert not m.fire("pause")
    back = S.WAIT_EMG if where is S.TRACK else where   # tracking re-engages first
    assert m.fire("resume") and m.state is back and c.paused_from is None


def test_resume_after_a_tracking_pause_waits_for_emg_and_redoes_the_repetition():
    c = _ctx()
    m = _tracking(c)
    m.fire("rep_done")
    assert c.rep == 1
    m.fire("pause")
    assert m.fire("resume") and m.state is S.WAIT_EMG and c.rep == 1
    assert m.history[-1].source is S.PAUSED


def test_resume_to_track_needs_calibration():
    c = _ctx()
    m = _tracking(c)
    m.fire("pause")
    c.stiction_N = None
    assert not m.fire("resume") and m.state is S.PAUSED
    assert m.fire("abort") and m.state is S.ABORTED


def test_fault_latches_until_cause_cleared():
    c = _ctx()
    m = _tracking(c)
    assert m.fire("fault", reason="load cell", cause="force_limit")
    assert m.state is S.FAULT and c.fault_cause == "force_limit"
    assert not m.fire("reset") and not m.fire("abort") and not m.fire("start")
    assert m.poll() is None and m.state is S.FAULT
    c.fault_cause = None
    assert m.fire("reset") and m.state is S.IDLE
    assert (c.set_index, c.rep) == (0, 0)       # the interrupted set restarts


def test_poll_faults_on_context_cause_and_lost_calibration():
    c = _ctx()
    m = _tracking(c)
    c.fault_cause = "sensor_stale"
    assert m.poll() == "fault" and m.state is S.FAULT
    c2 = _ctx()
    m2 = _tracking(c2)
    c2.stiction_N = None
    assert m2.poll() == "fault" and c2.fault_cause == "calibration_invalid"


def test_unknown_trigger_raises_disallowed_returns_false():
    m = SessionMachine(_ctx())
    with pytest.raises(UnknownTrigger):
        m.fire("to_track")
    with pytest.raises(UnknownTrigger):
        m.allowed("jump")
    assert m.fire("resume") is False and m.state is S.IDLE
    assert m.allowed_triggers() == ["calibrate", "abort", "fault"]


def test_bad_protocol_sizes_rejected():
    with pytest.raises(ValueError):
        SessionMachine(SessionContext(reps_per_set=()))
    with pytest.raises(ValueError):
        SessionMachine(SessionContext(reps_per_set=(0,)))


def test_history_and_callback():
    seen = []
    c = _ctx(stiction_N=5.0)
    m = SessionMachine(c, on_transition=seen.append)
    m.fire("start", reason="go")
    c.now_s = 3.0
    m.fire("pause")
    assert [(r.trigger, r.source, r.dest) for r in m.history] == [
        ("start", S.IDLE, S.DITHER), ("pause", S.DITHER, S.PAUSED)]
    assert seen == m.history
    d = m.history[1].as_dict()
    assert d["t_s"] == 3.0 and d["source"] == "dither" and d["dest_code"] == int(S.PAUSED)


def test_transitions_reach_the_recorder(tmp_path):
    rec = Recorder(tmp_path / "s", ["t_s"])
    c = _ctx(stiction_N=5.0)
    m = SessionMachine(c, on_transition=recorder_callback(rec))
    m.fire("start", reason="operator")
    c.now_s = 0.7
    m.poll()
    m.fire("abort", reason="test over")
    rec.close("aborted")
    events = [e for e in read_session(tmp_path / "s").events if e["kind"] == "transition"]
    assert [(e["trigger"], e["source"], e["dest"]) for e in events] == [
        ("start", "idle", "dither"), ("dither_done", "dither", "wait_emg"),
        ("abort", "wait_emg", "aborted")]
    assert events[1]["t_s"] == 0.7 and events[2]["reason"] == "test over"
    assert events[2]["dest_code"] == int(S.ABORTED)


# ------------------------------------------------------------------------------ rendering
def test_diagrams_cover_every_edge():
    mm, gv = diagram.mermaid(), diagram.dot()
    assert mm.startswith("stateDiagram-v2")
    assert gv.startswith("digraph session {") and gv.rstrip().endswith("}")
    for a, b in _edges():
        assert f"{a.name.lower()} --> {b.name.lower()} :" in mm
        assert f"{a.name.lower()} -> {b.name.lower()} [" in gv
    assert len(diagram.table_rows()) == len(TRANSITIONS)


@pytest.mark.parametrize("suffix,marker", [(".md", "```mermaid"), (".mmd", "stateDiagram-v2"),
                                           (".dot", "digraph session")])
def test_cli_diagram(tmp_path, capsys, suffix, marker):
    out = tmp_path / f"sm{suffix}"
    assert main(["session", "diagram", "--out", str(out)]) == 0
    assert marker in out.read_text()
    assert "rep_done" in capsys.readouterr().out


def test_cli_diagram_bad_suffix(tmp_path, capsys):
    assert main(["session", "diagram", "--out", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ".txt" in err


def test_cli_diagram_never_overwrites_a_file_silently(tmp_path, capsys):
    mine = tmp_path / "notes.md"
    mine.write_text("my own notes\n")
    assert main(["session", "diagram", "--out", str(mine)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(mine) in err and "--force" in err
    assert mine.read_text() == "my own notes\n"
    assert main(["session", "diagram", "--out", str(tmp_path), "--format", "dot"]) == 2
    assert "a directory" in capsys.readouterr().err
    assert main(["session", "diagram", "--out", str(mine), "--force"]) == 0
    assert "```mermaid" in mine.read_text()


def test_cli_session_help_says_what_it_has(capsys):
    """`exoapp --help` said "state machine and protocols"; session has only `diagram`."""
    assert main(["--help"]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines()
               if ln.strip().startswith("session ")]
    assert "state table and diagram" in line and "protocol" not in line


def test_cli_diagram_refuses_a_missing_directory_before_printing(tmp_path, capsys):
    """--out in a directory that does not exist printed the whole table, then failed."""
    out = tmp_path / "nonexist" / "d.md"
    assert main(["session", "diagram", "--out", str(out)]) == 2
    o, err = capsys.readouterr()
    assert o == "" and err.count("\n") == 1 and f"--out {out}: no such directory" in err


# ------------------------------------------------------------------------------ property
_NEEDS_CAL = (S.DITHER, S.WAIT_EMG, S.TRACK)


class SessionRules(RuleBasedStateMachine):
    """Random triggers (any, or one the machine allows now) and random context changes, as
    an engine would make them: measurements change, then poll() or a direct fire()."""

    def __init__(self) -> None:
        super().__init__()
        self._new_session()

    def _new_session(self) -> None:
        self.seen: list = []
        self.ctx = SessionContext(reps_per_set=(2, 1, 3), rest_s=(0.5,), dither_s=0.3,
                                  hold_s=0.2, max_stiction_N=80.0)
        self.m = SessionMachine(self.ctx, on_transition=self._on_transition)
        self.dirty = False          # context changed since the last poll()

    @precondition(lambda self: self.m.state in FINAL_STATES)
    @rule()
    def next_session(self):
        """A finished session stays finished; the operator starts a new one."""
        for trig in TRIGGERS:
            if trig != "fault":
                assert not self.m.allowed(trig)
        self._new_session()

    def _on_transition(self, rec) -> None:
        # entering a force state that relies on the friction calibration needs a valid one
        if rec.dest in _NEEDS_CAL and rec.trigger != "fault":
            assert self.ctx.calibration_valid(), rec
        self.seen.append(rec)

    def _fire(self, trig: str, **kw) -> bool:
        before, n = self.m.state, len(self.m.history)
        ok = self.m.fire(trig, **kw)
        assert ok == (len(self.m.history) == n + 1)
        if not ok:
            assert self.m.state is before
        self._check_fault_latch(before)
        return ok

    def _check_fault_latch(self, before: State) -> None:
        if before is S.FAULT and self.m.state is not S.FAULT:
            assert self.m.history[-1].trigger == "reset"
            assert self.ctx.fault_cause is None

    @rule(trig=st.sampled_from(TRIGGERS), reason=st.sampled_from(["", "op"]))
    def fire_any(self, trig, reason):
        self._fire(trig, reason=reason)

    @rule(data=st.data())
    def fire_allowed(self, data):
        allowed = [t for t in self.m.allowed_triggers() if t not in ("fault", "abort")]
        if allowed:
            assert self._fire(data.draw(st.sampled_from(allowed)), reason="allowed")

    @rule(stiction=st.sampled_from([10.0, 10.0, 79.0, None, 200.0, math.nan]),
          emg=st.sampled_from([None, "now", "earlier", "earlier"]))
    def change_context(self, stiction, emg):
        """The engine updates measurements (its own triggers may follow before a poll)."""
        c = self.ctx
        c.stiction_N = stiction
        c.emg_above_since_s = {None: None, "now": c.now_s, "earlier": c.now_s - 0.5}[emg]
        self.dirty = True

    @rule(dt=st.sampled_from([0.0, 0.05, 0.2, 0.6]),
          cause=st.sampled_from([None] * 8 + ["sensor_stale"]))
    def engine_tick(self, dt, cause):
        c = self.ctx
        c.now_s += dt
        if cause is not None:
            c.fault_cause = cause
        before, n = self.m.state, len(self.m.history)
        fired = self.m.poll()
        assert (fired is not None) == (len(self.m.history) == n + 1)
        if cause is not None:
            assert self.m.state is S.FAULT
        self._check_fault_latch(before)
        self.dirty = False

    @rule()
    def engine_progress(self):
        """A cooperative subject: the repetition ends, or EMG is held and time passes."""
        step = {S.TRACK: "rep_done", S.IDLE: "start" if self.ctx.calibration_valid()
                else "calibrate", S.PAUSED: "resume", S.CALIBRATE_STICTION: "calibrated"}
        if self.m.state is S.CALIBRATE_STICTION:
            self.ctx.stiction_N = 25.0
        if self.m.state in step:
            self._fire(step[self.m.state], reason="engine")
            return
        c = self.ctx
        c.emg_above_since_s = c.now_s - 0.5
        c.now_s += 0.6
        before = self.m.state
        self.m.poll()
        self._check_fault_latch(before)
        self.dirty = False

    @precondition(lambda self: self.m.state is S.FAULT)
    @rule()
    def operator_reset(self):
        assert not self.m.fire("reset") or self.ctx.fault_cause is None
        self.ctx.fault_cause = None
        self._fire("reset", reason="operator")
        assert self.m.state is S.IDLE

    @invariant()
    def never_track_without_calibration(self):
        if not self.dirty and self.m.state in _NEEDS_CAL:
            assert self.ctx.calibration_valid()

    @invariant()
    def fault_has_a_cause(self):
        if self.m.state is S.FAULT:
            assert self.ctx.fault_cause

    @invariant()
    def safe_where_not_allowed(self):
        allowed = self.m.actuator_allowed()
        assert allowed == (self.m.state in {S.CALIBRATE_STICTION, S.DITHER, S.WAIT_EMG,
                                            S.TRACK, S.REST})
        if not allowed:
            assert self.m.gate(FORCE_CMD) is SAFE_COMMAND and SAFE_COMMAND.is_safe()

    @invariant()
    def history_complete(self):
        h = self.m.history
        assert self.seen == h
        if not h:
            assert self.m.state is S.IDLE
            return
        assert h[0].source is S.IDLE and h[-1].dest is self.m.state
        for a, b in zip(h, h[1:]):
            assert a.dest is b.source and a.t_s <= b.t_s
        for r in h:
            assert (r.source, r.dest) in _EDGES

    @invariant()
    def counters_in_range(self):
        c = self.ctx
        # rep: the repetition under way, or (the set done) the count of them all
        assert 0 <= c.set_index < c.n_sets and 0 <= c.rep <= c.reps_per_set[c.set_index]
        if c.rep == c.reps_per_set[c.set_index]:
            assert c.sets_completed > c.set_index
        assert 0 <= c.sets_completed <= c.n_sets
        assert (c.paused_from is not None) == (self.m.state is S.PAUSED)


_EDGES = _edges()
TestSessionRules = SessionRules.TestCase
TestSessionRules.settings = settings(max_examples=200, stateful_step_count=60,
                                     deadline=None,
                                     suppress_health_check=[HealthCheck.too_slow])
