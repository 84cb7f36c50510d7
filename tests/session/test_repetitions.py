"""Which recorded repetitions count: a repetition interrupted by a pause (and redone) or
by a fault (the set restarted after an operator reset) is left out of the statistics,
and never merged with the attempt that completed it."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from exoapp.session.codes import Direction, Mode, State
from exoapp.session.extract import extract_sets, repetition_ids, reps_done
from exoapp.session.recorder import Recorder, read_session, session_columns

S = State


def _session(tmp_path, script):
    """Record ``script``: (state, set, rep, n samples, achieved force) runs, extending
    over the range in each TRACK run."""
    cols = session_columns(["rectus_femoris"], ["rectus_femoris"])
    ci = {c: i for i, c in enumerate(cols)}
    rec = Recorder(tmp_path / "s", cols, {"target_muscle": "rectus_femoris",
                                          "sets": [{"index": 1, "profile": "p",
                                                    "mode": "direct"}]})
    t = 0.0
    for state, set_i, rep, n, force in script:
        for k in range(n):
            row = [0.0] * len(cols)
            knee = -math.pi / 2 + (k + 0.5) / n * math.pi / 4 if state is S.TRACK \
                else -math.pi / 2
            for key, v in {"t_s": t, "state": int(state), "set_index": set_i,
                           "rep_index": rep, "direction": int(Direction.EXTENDING),
                           "mode": int(Mode.DIRECT), "knee_angle_rad": knee,
                           "desired_muscle_force_N": 200.0,
                           "f_true_rectus_femoris": force}.items():
                row[ci[key]] = v
            rec.append(row)
            t += 0.01
    rec.close("completed")
    return read_session(tmp_path / "s")


def test_a_repetition_paused_and_redone_counts_once(tmp_path):
    s = _session(tmp_path, [(S.WAIT_EMG, 1, 0, 3, 0), (S.TRACK, 1, 0, 20, 200.0),
                            (S.TRACK, 1, 1, 8, 999.0),          # paused part-way
                            (S.PAUSED, 1, 1, 3, 0), (S.WAIT_EMG, 1, 1, 3, 0),
                            (S.TRACK, 1, 1, 20, 201.0),         # redone in full
                            (S.REST, 1, 1, 3, 0)])
    ids, fin = repetition_ids(s)
    (d,) = extract_sets(s)
    assert d.unfinished_reps == 1 and np.unique(d.rep).tolist() == [0, 1]
    assert d.achieved.size == 40 and 999.0 not in d.achieved     # the torn stroke is out
    assert set(np.unique(ids[fin])) and -1 not in set(ids[fin])


def test_a_set_restarted_after_a_reset_keeps_its_attempts_apart(tmp_path):
    s = _session(tmp_path, [(S.TRACK, 1, 0, 20, 200.0), (S.TRACK, 1, 1, 7, 999.0),
                            (S.FAULT, 1, 1, 3, 0), (S.IDLE, 1, 0, 3, 0),
                            (S.WAIT_EMG, 1, 0, 3, 0),
                            (S.TRACK, 1, 0, 20, 202.0), (S.TRACK, 1, 1, 20, 203.0),
                            (S.REST, 1, 1, 3, 0)])
    (d,) = extract_sets(s)
    # three finished repetitions (0 of the first attempt, 0 and 1 of the second), apart
    assert np.unique(d.rep).tolist() == [0, 1, 2] and d.unfinished_reps == 1
    assert [float(np.mean(d.achieved[d.rep == r])) for r in range(3)] == [200.0, 202.0,
                                                                            203.0]


def test_reps_done_counts_since_the_set_restarted():
    ev = [{"kind": "transition", "trigger": "rep_done", "set_index": 0},
          {"kind": "transition", "trigger": "fault", "set_index": 0},
          {"kind": "transition", "trigger": "reset", "set_index": 0},
          {"kind": "transition", "trigger": "rep_done", "set_index": 0},
          {"kind": "transition", "trigger": "rep_done", "set_index": 0},
          {"kind": "transition", "trigger": "rep_done", "set_index": 1}]
    assert reps_done(SimpleNamespace(events=ev)) == {1: 2, 2: 1}
    # a reset after the last set's REST began (a fault there) restarts nothing: its
    # repetitions stay counted
    ev = [{"kind": "transition", "trigger": "rep_done", "set_index": 0, "dest": "track"},
          {"kind": "transition", "trigger": "rep_done", "set_index": 0, "dest": "rest"},
          {"kind": "transition", "trigger": "fault", "set_index": 0},
          {"kind": "transition", "trigger": "reset", "set_index": 0}]
    assert reps_done(SimpleNamespace(events=ev)) == {1: 2}


def test_the_extension_filter_is_per_set(tmp_path):
    """The 'extension samples only' filter was applied to the whole session: a set
    recorded without direction (STILL) dropped out of the statistics."""
    from exoapp.session.recorder import Recorder, read_session, session_columns

    cols = session_columns(["rectus_femoris"], ["rectus_femoris"])
    ci = {c: i for i, c in enumerate(cols)}
    rec = Recorder(tmp_path / "d", cols, {"target_muscle": "rectus_femoris"})
    for set_i, direction in ((1, Direction.EXTENDING), (2, Direction.STILL)):
        for k in range(10):
            row = [0.0] * len(cols)
            for key, v in {"state": int(S.TRACK), "set_index": set_i, "rep_index": 0,
                           "direction": int(direction), "knee_angle_rad": -1.2,
                           "mode": int(Mode.DIRECT), "desired_muscle_force_N": 100.0,
                           "f_true_rectus_femoris": 100.0}.items():
                row[ci[key]] = v
            rec.append(row)
        row = [0.0] * len(cols)
        row[ci["state"]], row[ci["set_index"]] = int(S.REST), set_i
        rec.append(row)
    rec.close("completed")
    sets = {d.index: d for d in extract_sets(read_session(tmp_path / "d"))}
    assert sorted(sets) == [1, 2]
    assert sets[1].achieved.size == 10 and sets[2].achieved.size == 10


def _strokes_session(tmp_path, knees_per_rep, force_of=lambda k: 200.0):
    """One set: each repetition's knee trajectory as given (TRACK, extending where the
    knee rises), then REST."""
    cols = session_columns(["rectus_femoris"], ["rectus_femoris"])
    ci = {c: i for i, c in enumerate(cols)}
    rec = Recorder(tmp_path / "s", cols, {"target_muscle": "rectus_femoris",
                                          "sets": [{"index": 1, "profile": "p",
                                                    "mode": "direct"}]})
    t, prev = 0.0, None
    rows = [(S.TRACK, r, k) for r, ks in enumerate(knees_per_rep) for k in ks]
    for state, rep, knee in rows + [(S.REST, len(knees_per_rep) - 1, -math.pi / 2)]:
        up = prev is not None and knee > prev
        row = [0.0] * len(cols)
        for key, v in {"t_s": t, "state": int(state), "set_index": 1, "rep_index": rep,
                       "direction": int(Direction.EXTENDING if up else Direction.FLEXING),
                       "mode": int(Mode.DIRECT), "knee_angle_rad": knee,
                       "desired_muscle_force_N": 200.0,
                       "f_true_rectus_femoris": force_of(knee)}.items():
            row[ci[key]] = v
        rec.append(row)
        prev, t = knee, t + 0.001
    rec.close("completed")
    return read_session(tmp_path / "s")


def _ramp(a, b, n=200):
    return list(np.linspace(a, b, n))


LO, HI = -math.pi / 2, -math.pi / 4


def test_a_stroke_turned_back_short_and_redone_is_left_out_and_counted(tmp_path):
    """A repetition whose first stroke stopped at 40 % of the range, went back and was
    done again in full: only the full stroke is scored (the short one's extension over
    the first part of the range was scored too: those angles counted twice)."""
    mid = LO + 0.4 * (HI - LO)
    full = _ramp(LO, HI) + _ramp(HI, LO)[1:]
    redone = _ramp(LO, mid, 80) + _ramp(mid, LO + 0.01, 80)[1:] + full[1:]
    s = _strokes_session(tmp_path, [full, redone, full])
    (d,) = extract_sets(s)
    assert d.turned_back_strokes == 1 and d.unfinished_reps == 0
    counts = [int(np.sum(d.rep == r)) for r in range(3)]
    # the redone one has one stroke's worth (its 80 samples of the short one are out)
    assert counts[0] == counts[2] and abs(counts[1] - counts[0]) <= 1
    from exoapp.session.analysis import set_stats
    st = set_stats(d)
    assert st["turned_back_strokes_left_out"] == 1
    from exoapp.session.report import write_report

    write_report(tmp_path / "s", tmp_path / "rep", figures=False)
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "Left out: set 1: 1 stroke(s) turned back short" in text


def test_reversal_flicker_and_a_start_still_flexing_are_no_turned_back_stroke(tmp_path):
    """A repetition that starts while the knee still flexes toward the range start (the
    counter restarts within its edge tolerance) or jitters by less than the hysteresis
    mid-stroke has one stroke."""
    flex_in = _ramp(LO + 0.035, LO, 20)
    jitter = _ramp(LO, -1.2, 100) + [-1.21, -1.205] + _ramp(-1.2, HI, 100) + _ramp(HI, LO)
    s = _strokes_session(tmp_path, [flex_in[1:] + jitter, jitter])
    (d,) = extract_sets(s)
    assert d.turned_back_strokes == 0


def test_extension_strokes_segmentation():
    from exoapp.session.strokes import extension_strokes

    k = [0.0, 0.1, 0.3, 0.28, 0.5, 0.2, 0.1, 0.15, 0.6, 0.55]
    # 0.3 -> 0.28 is within the 0.04 hysteresis: one stroke 0 .. 0.5; then 0.1 .. 0.6
    assert extension_strokes(k) == [(0, 4), (6, 8)]
    assert extension_strokes([0.0, 0.01, 0.02]) == []       # never rose past hysteresis
    assert extension_strokes([]) == []


def test_bumps_after_the_full_stroke_are_not_turned_back_strokes(tmp_path):
    """Only strokes before the one that reached the end were started again: a bump of
    the return to flexion (or a short push after the full stroke) stays in."""
    # two bumps on the way back (each more than the hysteresis): the first was flagged
    full = _ramp(LO, HI) + _ramp(HI, -1.2, 100)[1:] + _ramp(-1.2, -1.1, 20)[1:] \
        + _ramp(-1.1, -1.3, 40)[1:] + _ramp(-1.3, -1.2, 20)[1:] + _ramp(-1.2, LO, 100)[1:]
    s = _strokes_session(tmp_path, [full, full])
    (d,) = extract_sets(s)
    assert d.turned_back_strokes == 0
