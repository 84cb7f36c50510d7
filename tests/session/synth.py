"""Synthetic recorded sessions with known statistics (written by the real Recorder)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from exoapp.session.codes import Direction, Mode, State
from exoapp.session.recorder import Recorder, session_columns

MUSCLES = ["rectus_femoris", "vasti"]
N_EXT = 40          # extending tracking samples per repetition (even: alternations cancel)
N_FLEX = 10         # flexing samples per repetition (TRACK, direction -1: not analysed)


@dataclass
class SetSpec:
    index: int
    profile: str
    mode: str                       # "direct" / "indirect"
    desired: float                  # N (constant) or callable(s) with s in [0, 1]
    force_alt: float                # achieved = desired +- force_alt (alternating)
    emg_rep: list                   # mean EMG of each repetition
    emg_alt: float = 0.01           # +- alternation of EMG within a repetition
    extra: dict = field(default_factory=dict)

    def desired_at(self, s):
        return self.desired(s) if callable(self.desired) else np.full_like(s, self.desired)


def write_session(directory, specs: list[SetSpec], *, true_forces: bool = True,
                  dt: float = 0.01, manifest_sets: bool = True,
                  protocol: dict | None = None, subject: dict | None = None,
                  outcome: str = "completed", faults=(),
                  planned: list[dict] | None = None) -> dict:
    """Record the sets; returns {set index: dict of the arrays analysed}. ``planned``:
    the manifest's ``sets`` (default: the specs, with ``extra["parameters"]``);
    ``outcome``, ``faults``: how the recorder is closed."""
    cols = session_columns(MUSCLES, ["rectus_femoris"])
    ci = {c: i for i, c in enumerate(cols)}
    man = {"target_muscle": "rectus_femoris", "protocol": protocol or {"name": "synthetic"},
           "posture": {"hip_rad": 0.1, "ankle_rad": -0.05}}
    if subject is not None:
        man["subject"] = subject
    if manifest_sets:
        man["sets"] = planned if planned is not None else [
            {"index": s.index, "profile": s.profile, "mode": s.mode,
             "parameters": s.extra.get("parameters", {})} for s in specs]
    rec = Recorder(directory, cols, man)
    t = 0.0
    truth = {}

    def put(state, set_i, rep, direction, mode, knee, fd, fa, emg):
        nonlocal t
        row = [0.0] * len(cols)
        vals = {"t_s": t, "state": int(state), "set_index": set_i, "rep_index": rep,
                "direction": int(direction), "mode": int(mode), "knee_angle_rad": knee,
                "true_knee_angle_rad": knee + 0.001, "desired_muscle_force_N": fd,
                "predicted_muscle_force_N": fd + 1.0,  # differs from the true force
                "f_pred_rectus_femoris": fd + 1.0, "f_pred_vasti": 10 * fd,
                "f_true_rectus_femoris": fa if true_forces else math.nan,
                "f_true_vasti": 10 * fa if true_forces else math.nan,
                "emg_env_rectus_femoris": emg, "force_N": -fa}
        for k, v in vals.items():
            row[ci[k]] = v
        rec.append(row)
        t += dt

    put(State.IDLE, 0, 0, Direction.STILL, Mode.DIRECT, -math.pi / 2, 0, 0, 0.0)
    for spec in specs:
        mode = Mode.parse(spec.mode)
        ang, des, ach, emg, rep_i = [], [], [], [], []
        for r, e_r in enumerate(spec.emg_rep):
            for _ in range(3):      # waiting for EMG: not analysed
                put(State.WAIT_EMG, spec.index, r, Direction.STILL, mode, -math.pi / 2,
                    9999, 9999, 9.0)
            s = np.linspace(0, 1, N_EXT)
            knee = -math.pi / 2 + s * math.pi / 4
            fd = spec.desired_at(s)
            alt = np.where(np.arange(N_EXT) % 2, -1.0, 1.0)
            fa = fd + spec.force_alt * alt
            em = e_r + spec.emg_alt * alt
            for k in range(N_EXT):
                put(State.TRACK, spec.index, r, Direction.EXTENDING, mode, knee[k], fd[k],
                    fa[k], em[k])
            for k in range(N_FLEX):  # returning: TRACK but flexing, not analysed
                put(State.TRACK, spec.index, r, Direction.FLEXING, mode,
                    -math.pi / 4 - k * 0.01, 5000, 5000, 7.0)
            ang.append(knee), des.append(fd), ach.append(fa), emg.append(em)
            rep_i.append(np.full(N_EXT, r))
        for _ in range(5):
            put(State.REST, spec.index, 0, Direction.STILL, mode, -math.pi / 2, 0, 0, 0.0)
        truth[spec.index] = {k: np.concatenate(v) for k, v in
                             (("angle", ang), ("desired", des), ("achieved", ach),
                              ("emg", emg), ("rep", rep_i))}
    put(State.DONE, 0, 0, Direction.STILL, Mode.DIRECT, -math.pi / 2, 0, 0, 0.0)
    rec.close(outcome, faults=list(faults))
    return truth


def thesis_like_sets(rng: np.random.Generator, reps: int = 10) -> list[SetSpec]:
    """Sets 1, 3, 5 (constant 200, 375, 550 N, direct) and set 10 (375 N, indirect)."""
    def noise(center, sd):
        return list(center + sd * rng.standard_normal(reps))
    return [
        SetSpec(1, "constant_200", "direct", 200.0, 4.0, noise(0.20, 0.05)),
        SetSpec(3, "constant_375", "direct", 375.0, 2.0, noise(0.27, 0.05)),
        SetSpec(5, "constant_550", "direct", 550.0, 5.0, noise(0.31, 0.05)),
        SetSpec(10, "constant_375", "indirect", 375.0, 10.0, noise(0.27, 0.05),
                emg_alt=0.05),
    ]
