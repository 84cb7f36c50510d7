"""A console's fault reset is for the faults it was shown: the session child reads the
operator queue every few ticks, so a fault latched between the operator's press and that
read was reset by it (the operator never saw it; the session went on)."""

from __future__ import annotations

import queue
import threading

from exoapp.session.codes import State
from exoapp.session.process import split_trigger, trigger_message
from exoapp.session.protocol import load_protocol
from exoapp.session.samples import read_session
from exoapp.tui.link import _OperatorHook
from tests.session.quick import run_with_emg_lost


class _Ring:
    def push(self, row) -> None:
        pass


class _Console:
    """Plays the operator at a console: reads the child's events, presses reset for the
    faults it was told of; ``late_fault`` latches an e-stop right after the press (before
    the child reads it)."""

    def __init__(self, inner, engine, sup, late_fault: bool, estop_in_wait: bool = False,
                 lose_fault_events: bool = False):
        self.inbox, self.outbox, self.estop = queue.Queue(), queue.Queue(), threading.Event()
        self.op = _OperatorHook(inner, engine, sup, _Ring(), self.inbox, self.estop,
                                False, self.outbox)
        self.e, self.late_fault = engine, late_fault
        self.estop_in_wait, self.lose_fault_events = estop_in_wait, lose_fault_events
        self.events: list[dict] = []
        self.pressed: list[int] = []
        self.aborted = False

    def __getattr__(self, name):
        return getattr(self.op, name)

    def before(self, t, s, v):
        while True:
            try:
                ev = self.outbox.get_nowait()
            except queue.Empty:
                break
            if not (self.lose_fault_events and ev.get("kind") == "fault"):
                self.events.append(ev)
        if self.estop_in_wait and self.e.state is State.WAIT_EMG and not self.pressed:
            self.estop.set()                # lands in the tick the EMG fault fires
        seen = max((ev.get("faults", 0) for ev in self.events), default=0)
        in_fault = any(ev.get("dest") == "fault" for ev in self.events)
        if in_fault and (not self.pressed or self.pressed[-1] < seen) and self.op.k % 5 == 1:
            self.estop.clear()
            self.inbox.put(trigger_message("reset", faults_seen=seen))
            self.pressed.append(seen)
            if self.late_fault and len(self.pressed) == 1:
                self.estop.set()            # latches this tick; the queue is read later
        if self.e.state is State.IDLE and not self.aborted:
            self.aborted = True
            self.inbox.put("abort")
        return self.op.before(t, s, v)

    def after(self, *a):
        return self.op.after(*a)


def _run(tmp_path, late_fault: bool, **kw):
    consoles = []

    def wrap(inner, engine, sup):
        consoles.append(_Console(inner, engine, sup, late_fault, **kw))
        return consoles[0]
    res = run_with_emg_lost(load_protocol("quick_demo"), tmp_path, max_duration_s=8,
                            wrap_hook=wrap)
    return res, consoles[0], read_session(res.directory)


def _resets(s):
    return [e for e in s.events if e.get("kind") == "transition" and e.get("trigger") == "reset"]


def test_a_fault_latched_after_the_press_is_not_reset_by_it(tmp_path):
    res, con, s = _run(tmp_path, late_fault=True)
    causes = [f["cause"] for f in s.manifest["faults"]]
    assert causes[:2] == [causes[0], "external"] and len(causes) == 2
    # the console was told of the e-stop fault (latched while in FAULT) ...
    told = [ev for ev in con.events if ev.get("kind") == "fault"]
    assert told and told[0]["faults"] == 2 and "emergency stop" in told[0]["reason"]
    # ... its first press (for fault 1) was refused, the second (for both) taken
    assert con.pressed[:2] == [1, 2]
    refused = [e for e in s.events if e.get("kind") == "refused"]
    assert [e["trigger"] for e in refused] == ["reset"]
    assert len(_resets(s)) == 1
    assert res.outcome == "aborted"


def test_a_press_for_the_faults_shown_resets_them(tmp_path):
    res, con, s = _run(tmp_path, late_fault=False)
    assert con.pressed == [1]
    assert len(_resets(s)) == 1
    assert not [e for e in s.events if e.get("kind") == "refused"]
    assert res.outcome == "aborted"


def test_trigger_messages_round_trip():
    assert split_trigger(trigger_message("reset", faults_seen=3)) == ("reset", "operator", 3)
    assert split_trigger(trigger_message("abort", "SIGTERM")) == ("abort", "SIGTERM", None)
    assert split_trigger("reset@x:why") == ("reset", "why", None)
    assert split_trigger("reset@\u00b2") == ("reset", "operator", None)   # not a crash
    assert split_trigger("reset@1:a:b@c") == ("reset", "a:b@c", 1)


def _described(events) -> list[int]:
    """The fault counts the console was told the fault of (a FAULT transition or a fault
    event carries the count as of its own fault)."""
    return [ev["faults"] for ev in events
            if ev.get("dest") == "fault" or ev.get("kind") == "fault"]


def test_two_faults_in_one_tick_are_both_shown_before_a_reset_takes_both(tmp_path):
    """The EMG fault's transition and an e-stop latched in the same tick: the transition
    carried the count 2 and the e-stop was never shown, so reset@2 cleared it unseen."""
    res, con, s = _run(tmp_path, late_fault=False, estop_in_wait=True)
    assert [f["cause"] for f in s.manifest["faults"]] == ["emg", "external"]
    assert _described(con.events)[:2] == [1, 2]
    shown = [ev for ev in con.events if ev.get("kind") == "fault"]
    assert "emergency stop" in shown[0]["reason"]
    assert con.pressed[0] == 2 and len(_resets(s)) == 1


def test_a_lost_fault_event_cannot_block_the_reset_for_good(tmp_path):
    """The console that missed the e-stop's event presses for fault 1: refused, and told
    so with the newer fault, so its next press (for both) is taken."""
    res, con, s = _run(tmp_path, late_fault=True, lose_fault_events=True)
    refused = [ev for ev in con.events if ev.get("kind") == "refused"]
    assert refused and refused[0]["trigger"] == "reset" and refused[0]["faults"] == 2
    assert "emergency stop" in refused[0]["fault_reason"]
    assert con.pressed[:2] == [1, 2] and len(_resets(s)) == 1
    assert res.outcome == "aborted"
