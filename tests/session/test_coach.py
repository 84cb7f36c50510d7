"""The virtual subject's instructions per state (exoapp.session.coach)."""

import math
from types import SimpleNamespace

from exoapp.session.coach import SubjectCoach
from exoapp.session.codes import State


class FakeIntent:
    def __init__(self):
        self.calls, self.done = [], False
        self.params = SimpleNamespace()

    def __getattr__(self, name):          # engage / start / hold / relax
        return lambda *a: self.calls.append((name, *a))


def _coach():
    plant = SimpleNamespace(intent=FakeIntent(), subject=object())
    return SubjectCoach(plant, planner=None), plant.intent


def test_without_a_subject_nothing_is_told():
    c = SubjectCoach(SimpleNamespace(intent=FakeIntent(), subject=None), planner=None)
    assert c.intent is None
    c.start_strokes(3)
    c.hold(State.REST, 1.0, 0.0, 0.5)
    c.relax_if_due(5.0)
    c.stopped(State.FAULT)        # no attribute errors: all no-ops


def test_rest_lets_go_once_after_the_delay():
    c, intent = _coach()
    c.hold(State.REST, 10.0, -1.5, 0.75)
    assert intent.calls == [("hold", None)]
    c.relax_if_due(10.7)
    assert intent.calls[-1] == ("hold", None)
    c.relax_if_due(10.75)
    c.relax_if_due(11.0)
    assert intent.calls.count(("relax",)) == 1


def test_dither_holds_the_range_start_and_never_lets_go():
    c, intent = _coach()
    c.hold(State.DITHER, 0.0, -1.5, 0.75)
    assert intent.calls == [("hold", -1.5)] and c.relax_at_s == math.inf


def test_strokes_and_stops():
    c, intent = _coach()
    c.start_strokes(0)                       # a resumed set redoes at least one
    intent.done = True
    c.redo_missing(2, reached_end=True, track_s=5.0)     # counted: nothing to redo
    c.redo_missing(2, reached_end=False, track_s=0.5)    # too early to tell
    c.redo_missing(2, reached_end=False, track_s=1.5)
    c.stopped(State.DONE)
    c.stopped(State.PAUSED)
    assert intent.calls == [("start", 1), ("start", 2), ("hold",), ("relax",)]
