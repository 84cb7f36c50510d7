"""What the simulator's virtual subject is told as a session goes from state to state.

On hardware the operator instructs the person (push against the pad, start the
repetitions, hold still, relax); on a simulated backend with a virtual subject
(:class:`exoapp.sim.plant.Plant` with ``subject``) the session engine tells the subject's
intent the same through a :class:`SubjectCoach`. Without a subject every method here does
nothing, so the engine calls them unconditionally.

* entering WAIT_EMG: engage as hard as the set's start asks, from where the leg is, and
  move over the set's range at the set's speed (:meth:`engage`);
* entering TRACK from WAIT_EMG: do the set's strokes still to do (:meth:`start_strokes`;
  a resumed set redoes the interrupted one), and again if one was not counted
  (:meth:`redo_missing`: the subject stopped short of the range);
* entering REST: hold still while the machine unloads (its hold spring following the
  leg), then let go at ``relax_at_s`` (:meth:`relax_if_due`; letting go at once, under a
  set's full load, slammed the knee into flexion at 3.4 rad/s); entering DITHER: hold the
  range's start;
* FAULT, ABORTED, PAUSED, IDLE: relax; DONE: hold still.
"""

from __future__ import annotations

import dataclasses
import math

from exoapp.session.codes import State


class SubjectCoach:
    """The virtual subject's instructions (see the module doc)."""

    def __init__(self, plant, planner):
        self.intent = plant.intent if plant is not None and plant.subject is not None \
            else None
        self.planner = planner
        self.relax_at_s = math.inf

    def engage(self, cs, knee_rad: float, start_knee_rad) -> None:
        """WAIT_EMG: push as hard as set ``cs``'s start asks at ``start_knee_rad`` (None: the
        range start), from ``knee_rad`` (NaN: from ``start_knee_rad``) - a person told to
        push against the pad does not first seek the exact start angle."""
        intent = self.intent
        if intent is None:
            return
        effort = abs(self.planner.start_muscle_torque(cs, start_knee_rad))
        lo, hi = cs.range_rad
        intent.params = dataclasses.replace(
            intent.params, engage_torque_Nm=effort, start_rad=lo, end_rad=hi,
            velocity_rad_s=cs.knee_velocity_rad_s)
        intent.engage(knee_rad if math.isfinite(knee_rad) else start_knee_rad)

    def start_strokes(self, remaining: int) -> None:
        """TRACK from WAIT_EMG: the ``remaining`` strokes (at least one)."""
        if self.intent is not None:
            self.intent.start(max(1, remaining))

    def redo_missing(self, remaining: int, reached_end: bool, track_s: float) -> None:
        """The subject finished its strokes but one was not counted (it stopped short of
        the range end; ``track_s`` into the repetition): ask for those still missing."""
        intent = self.intent
        if intent is not None and intent.done and not reached_end and track_s > 1.0:
            intent.start(max(1, remaining))

    def hold(self, dest: State, t_s: float, start_rad: float, let_go_after_s: float) -> None:
        """REST (let go ``let_go_after_s`` after ``t_s``; inf: never) or DITHER (hold the
        range start ``start_rad``)."""
        if self.intent is not None:
            self.intent.hold(None if dest is State.REST else start_rad)
        self.relax_at_s = t_s + let_go_after_s if dest is State.REST else math.inf

    def relax_if_due(self, t_s: float) -> None:
        """REST: let go once ``relax_at_s`` is reached (once)."""
        if t_s >= self.relax_at_s:
            self.relax_at_s = math.inf
            if self.intent is not None:
                self.intent.relax()

    def stopped(self, dest: State) -> None:
        """FAULT, ABORTED, PAUSED, IDLE: relax; DONE: hold still."""
        if self.intent is not None:
            self.intent.relax() if dest is not State.DONE else self.intent.hold()
