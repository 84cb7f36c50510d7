"""The hold impedance and the repetition counter the session engine uses."""

from __future__ import annotations

import math

import pytest

from exoapp.session.hold import HoldImpedance
from exoapp.session.repetitions import EDGE_TOL_RAD, REACH_FRACTION, RepetitionCounter


def test_the_hold_pushes_back_towards_its_rest_point_and_damps():
    h = HoldImpedance(5.0e3, 800.0, max_force_N=1000.0)
    h.capture(0.10)
    # 2 mm past the rest point, still: 10 N back; moving further at 0.01 m/s: 8 N more
    assert h.force(0.0, 0.102, 0.0) == pytest.approx(-10.0)
    assert h.force(50.0, 0.102, 0.01) == pytest.approx(50.0 - 10.0 - 8.0)
    assert h.force(0.0, 0.102, math.nan) == pytest.approx(-10.0)     # velocity unknown


def test_the_hold_stays_within_the_force_limit_and_falls_back_to_the_feedforward():
    h = HoldImpedance(5.0e3, 800.0, max_force_N=100.0)
    h.capture(0.0)
    assert h.force(0.0, 1.0, 0.0) == -100.0
    assert h.force(90.0, -1.0, 0.0) == 100.0
    h.capture(0.0)
    assert h.force(30.0, math.nan, 0.0) == 30.0      # rod unknown: no impedance


def test_an_unset_rest_point_is_taken_where_the_rod_is_and_no_spring_means_damping_only():
    h = HoldImpedance(5.0e3, 800.0, max_force_N=1000.0)
    assert h.force(5.0, 0.05, 0.0) == 5.0            # NaN rest point: the rod's position
    assert h.x_hold_m == 0.05
    assert h.force(0.0, 0.06, -0.01, spring=False) == pytest.approx(8.0)
    assert h.x_hold_m == 0.06                        # the rest point follows the rod


def test_the_rest_point_follows_the_rod_by_the_fraction_asked():
    h = HoldImpedance(5.0e3, 800.0, max_force_N=1000.0)
    h.capture(0.0)
    h.follow(0.1, 0.25)
    assert h.x_hold_m == pytest.approx(0.025)
    h.follow(0.1, 3.0)                               # at most all the way
    assert h.x_hold_m == pytest.approx(0.1)
    h.follow(math.nan, 0.5)                          # an unknown rod moves nothing
    assert h.x_hold_m == pytest.approx(0.1)


def _stroke(lo, hi, n=50):
    up = [lo + (hi - lo) * i / n for i in range(n + 1)]
    return up + up[::-1]


def test_a_repetition_counts_once_the_knee_has_reached_the_far_part_and_come_back():
    lo, hi = -math.pi / 2, -math.pi / 4
    c = RepetitionCounter(timeout_s=60.0)
    c.start(0.0)
    done = [t for t, k in enumerate(_stroke(lo, hi)) if c.update(float(t), k, lo, hi)]
    assert len(done) == 1
    assert c.t0_s == done[0] and not c.reached_end          # the next one has started


def test_a_short_stroke_is_not_a_repetition():
    lo, hi = -math.pi / 2, -math.pi / 4
    c = RepetitionCounter()
    c.start(0.0)
    short = lo + (REACH_FRACTION - 0.05) * (hi - lo)
    assert not any(c.update(float(t), k, lo, hi) for t, k in enumerate(_stroke(lo, short)))
    assert not c.reached_end


def test_coming_back_means_within_the_edge_tolerance_of_the_start():
    lo, hi = -1.5, -0.8
    c = RepetitionCounter()
    c.start(0.0)
    assert not c.update(1.0, hi, lo, hi) and c.reached_end
    assert not c.update(2.0, lo + 1.5 * EDGE_TOL_RAD, lo, hi)
    assert c.update(3.0, lo + 0.5 * EDGE_TOL_RAD, lo, hi)


def test_a_repetition_longer_than_the_timeout_is_overdue():
    c = RepetitionCounter(timeout_s=5.0)
    c.start(10.0)
    assert not c.overdue(15.0)
    assert c.overdue(15.01)
