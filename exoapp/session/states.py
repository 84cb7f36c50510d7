"""The session state machine, as data: the table of states and transitions of one session.

States are :class:`exoapp.session.codes.State` (the recorder's ``state`` column codes).
The table is :data:`TRANSITIONS`, a list of plain dicts for the ``transitions`` package
(``Machine(..., queued=True, auto_transitions=False, send_event=True)``); every guard and
action it names is a method of :class:`_Guards` and reads or writes the
:class:`SessionContext`. ``exoapp session diagram`` draws it (:mod:`exoapp.session.diagram`).

Lifecycle of one session::

    IDLE --calibrate--> CALIBRATE_STICTION --calibrated--> DITHER --dither_done--> WAIT_EMG
    IDLE --start (calibration already valid, e.g. from a calibration file)--> DITHER
    WAIT_EMG --emg_ok (EMG above threshold for hold_s)--> TRACK
    TRACK --rep_done--> TRACK (next repetition) | REST (set complete)
    REST --rest_over (rest elapsed) | skip_rest (operator)--> WAIT_EMG (next set)
    REST --rest_over (no set left, ``final_rest_s`` elapsed: the actuator unloaded)--> DONE

Operator and safety triggers: ``pause`` from DITHER/WAIT_EMG/TRACK/REST -> PAUSED and
``resume`` back to the state it paused from (stored in ``context.paused_from``), except
that a paused TRACK resumes in WAIT_EMG: the pause vented the actuator and the person let
go, so the load comes back through the hold and its ramp and tracking waits for the target
muscle's EMG again (the interrupted repetition, never counted, is done again);
``abort`` from every state except DONE, ABORTED and FAULT -> ABORTED (a FAULT is left only
by ``reset``: reset first, then abort from IDLE); ``fault`` from EVERY state, FAULT
included (a second cause is recorded) -> FAULT, never refused; ``reset`` FAULT -> IDLE only
once the engine has cleared ``context.fault_cause`` (the supervisor was reset by the
operator). DONE and ABORTED are the final states: no protocol or operator trigger leaves
them; only ``fault`` does, because the supervisor keeps watching while the backend is open.

Actuator (:data:`ACTION`, :meth:`SessionMachine.actuator_allowed`): force may be produced in
CALIBRATE_STICTION (the slow stiction ramp), DITHER, WAIT_EMG (hold), TRACK and REST (the
protocol's rest force, normally zero, under closed-loop control). IDLE, DONE, PAUSED, FAULT
and ABORTED require the SAFE command (both chambers vented): PAUSED vents because an
operator pause means "stop loading the leg now", and trapped air (valves at closed centre)
would keep loading it; resume hands control back to the controller.

Counters are owned by the machine (changed only by transitions, so the history explains
them): ``set_index`` (0-based, the set being run or just finished), ``rep`` (0-based
repetition within it), ``sets_completed``. The engine owns the measurements: ``now_s``,
``stiction_N``, ``emg_above_since_s``, ``fault_cause``; it updates them every tick, then
calls :meth:`SessionMachine.poll` (the automatic triggers) or :meth:`SessionMachine.fire`.
``reset`` restarts the interrupted set from its first repetition (finished sets are kept).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable

from transitions import Machine

from exoapp.io.channels import SAFE_COMMAND, Command
from exoapp.session.codes import State

__all__ = ["State", "SessionContext", "TransitionRecord", "SessionMachine", "TRANSITIONS",
           "TRIGGERS", "OPERATOR_TRIGGERS", "AUTO_TRIGGERS", "FINAL_STATES", "ACTION",
           "UnknownTrigger", "recorder_callback"]

S = State
#: states in which a session has ended (only ``fault`` leaves them, see the module doc)
FINAL_STATES = frozenset({S.DONE, S.ABORTED})
#: what the actuator must do in each state; "safe" = vented (SAFE_COMMAND)
ACTION: dict[State, str] = {
    S.IDLE: "safe", S.CALIBRATE_STICTION: "stiction_ramp", S.DITHER: "dither",
    S.WAIT_EMG: "hold", S.TRACK: "track", S.REST: "rest", S.DONE: "safe",
    S.PAUSED: "safe", S.FAULT: "safe", S.ABORTED: "safe",
}
_PAUSABLE = (S.DITHER, S.WAIT_EMG, S.TRACK, S.REST)
_NEEDS_CALIBRATION = {S.DITHER, S.WAIT_EMG, S.TRACK}
#: where ``resume`` goes for a pause from each state, when not back to that state itself
_RESUME_INTO = {S.TRACK: S.WAIT_EMG}

TRANSITIONS: list[dict[str, Any]] = [
    {"trigger": "calibrate", "source": S.IDLE, "dest": S.CALIBRATE_STICTION,
     "conditions": ["sets_remaining", "fault_cleared"]},
    {"trigger": "start", "source": S.IDLE, "dest": S.DITHER,
     "conditions": ["calibration_valid", "sets_remaining", "fault_cleared"],
     "after": ["arm_dither"]},
    {"trigger": "calibrated", "source": S.CALIBRATE_STICTION, "dest": S.DITHER,
     "conditions": ["calibration_valid"], "after": ["arm_dither"]},
    {"trigger": "calibration_failed", "source": S.CALIBRATE_STICTION, "dest": S.IDLE,
     "unless": ["calibration_valid"]},
    {"trigger": "dither_done", "source": S.DITHER, "dest": S.WAIT_EMG,
     "conditions": ["calibration_valid", "dither_elapsed"]},
    {"trigger": "emg_ok", "source": S.WAIT_EMG, "dest": S.TRACK,
     "conditions": ["calibration_valid", "emg_held"]},
    {"trigger": "rep_done", "source": S.TRACK, "dest": S.TRACK,
     "conditions": ["calibration_valid", "more_reps"], "after": ["next_rep"]},
    {"trigger": "rep_done", "source": S.TRACK, "dest": S.REST,
     "unless": ["more_reps"], "after": ["end_set"]},
    {"trigger": "rest_over", "source": S.REST, "dest": S.WAIT_EMG,
     "conditions": ["sets_remaining", "rest_elapsed", "calibration_valid"],
     "after": ["next_set"]},
    {"trigger": "rest_over", "source": S.REST, "dest": S.DONE,
     "conditions": ["rest_elapsed"], "unless": ["sets_remaining"]},
    {"trigger": "skip_rest", "source": S.REST, "dest": S.WAIT_EMG,
     "conditions": ["sets_remaining", "calibration_valid"], "after": ["next_set"]},
    {"trigger": "pause", "source": list(_PAUSABLE), "dest": S.PAUSED,
     "before": ["store_paused_from"]},
    *({"trigger": "resume", "source": S.PAUSED, "dest": _RESUME_INTO.get(s, s),
       "conditions": [f"paused_from_{s.name.lower()}"]
       + (["calibration_valid"] if s in _NEEDS_CALIBRATION else []),
       "after": ["clear_paused_from"]} for s in _PAUSABLE),
    {"trigger": "abort", "source": [s for s in S if s not in FINAL_STATES and s is not S.FAULT],
     "dest": S.ABORTED, "after": ["clear_paused_from"]},
    {"trigger": "fault", "source": list(S), "dest": S.FAULT, "before": ["store_fault"]},
    {"trigger": "reset", "source": S.FAULT, "dest": S.IDLE, "conditions": ["fault_cleared"],
     "after": ["restart_set"]},
]
#: every trigger of the table, in first-appearance order
TRIGGERS: tuple[str, ...] = tuple(dict.fromkeys(t["trigger"] for t in TRANSITIONS))
#: triggers an operator (UI) gives
OPERATOR_TRIGGERS = ("calibrate", "start", "skip_rest", "pause", "resume", "abort", "reset")
#: time/measurement triggers :meth:`SessionMachine.poll` tries, in this order, after its
#: fault checks; the engine fires ``calibrated``/``calibration_failed`` (its stiction
#: routine), ``rep_done`` (knee back at the start of the range) and ``fault`` itself
AUTO_TRIGGERS = ("dither_done", "emg_ok", "rest_over")
#: a guard of every transition of each automatic trigger: poll() evaluates it first and
#: skips the machine's trigger (~20 us a call, most ticks of WAIT_EMG and REST) when it is
#: false; the guards are pure, so the outcome is the same
_AUTO_GUARD = {"dither_done": "dither_elapsed", "emg_ok": "emg_held", "rest_over": "rest_elapsed"}
assert all(_AUTO_GUARD[t["trigger"]] in t.get("conditions", ())
           for t in TRANSITIONS if t["trigger"] in AUTO_TRIGGERS)


class UnknownTrigger(KeyError):
    """A trigger name that is not in :data:`TRANSITIONS` (a programming error)."""


@dataclass
class SessionContext:
    """What the guards read (SI units). The engine writes the measurement fields every tick;
    the machine writes the counters, deadlines and ``paused_from``.

    Protocol sizes: ``reps_per_set`` (one entry per set), ``rest_s`` (rest after each set;
    a single value applies to all), ``dither_s``, ``hold_s`` (EMG above threshold this long
    before tracking). Calibration: ``stiction_N`` (None = not calibrated) must be finite and
    within ``[0, max_stiction_N]`` (the device's limit, e.g. its force limit).
    """

    reps_per_set: tuple[int, ...] = (10,)
    rest_s: tuple[float, ...] = (2.0,)
    dither_s: float = 1.0
    hold_s: float = 0.5
    max_stiction_N: float = math.inf
    #: how long the REST after the last set lasts before DONE vents (s): the actuator
    #: unloads first (the engine sets it; a REST that ended at once vented at full load)
    final_rest_s: float = 0.0
    # measurements (engine)
    now_s: float = 0.0
    stiction_N: float | None = None
    emg_above_since_s: float | None = None
    fault_cause: str | None = None
    # owned by the machine
    set_index: int = 0
    rep: int = 0
    sets_completed: int = 0
    dither_until_s: float = math.inf
    rest_until_s: float = math.inf
    paused_from: State | None = None

    @property
    def n_sets(self) -> int:
        return len(self.reps_per_set)

    def calibration_valid(self) -> bool:
        s = self.stiction_N
        return (s is not None and not isinstance(s, bool) and math.isfinite(s)
                and 0.0 <= s <= self.max_stiction_N)

    def rest_for(self, set_index: int) -> float:
        if not self.rest_s:
            return 0.0
        return float(self.rest_s[min(set_index, len(self.rest_s) - 1)])


@dataclass(frozen=True)
class TransitionRecord:
    """One executed transition: loop time, trigger, source and destination, the reason
    given, and the counters after it."""

    t_s: float
    trigger: str
    source: State
    dest: State
    reason: str
    set_index: int
    rep: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (states by name and code) for the recorder's events."""
        d = asdict(self)
        d.update(source=self.source.name.lower(), dest=self.dest.name.lower(),
                 source_code=int(self.source), dest_code=int(self.dest))
        return d


class _Guards:
    """The model the ``transitions`` Machine drives: guards and actions named in the table
    (each takes the EventData, ``send_event=True``)."""

    def __init__(self, ctx: SessionContext, record: Callable[[Any], None]) -> None:
        self.ctx = ctx
        self._record = record
        for s in _PAUSABLE:
            setattr(self, f"paused_from_{s.name.lower()}",
                    lambda ev, s=s: self.ctx.paused_from is s)

    # -- guards
    def calibration_valid(self, ev) -> bool:
        return self.ctx.calibration_valid()

    def sets_remaining(self, ev) -> bool:
        return self.ctx.sets_completed < self.ctx.n_sets

    def fault_cleared(self, ev) -> bool:
        return self.ctx.fault_cause is None

    def dither_elapsed(self, ev) -> bool:
        return self.ctx.now_s >= self.ctx.dither_until_s

    def emg_held(self, ev) -> bool:
        c = self.ctx
        return c.emg_above_since_s is not None and c.now_s - c.emg_above_since_s >= c.hold_s

    def more_reps(self, ev) -> bool:
        c = self.ctx
        return c.rep + 1 < c.reps_per_set[c.set_index]

    def rest_elapsed(self, ev) -> bool:
        return self.ctx.now_s >= self.ctx.rest_until_s

    # -- actions
    def arm_dither(self, ev) -> None:
        self.ctx.dither_until_s = self.ctx.now_s + self.ctx.dither_s

    def next_rep(self, ev) -> None:
        self.ctx.rep += 1

    def end_set(self, ev) -> None:
        c = self.ctx
        c.rep += 1              # the last repetition is complete too: rep counts them now
        c.sets_completed = c.set_index + 1
        c.rest_until_s = c.now_s + (c.rest_for(c.set_index) if c.sets_completed < c.n_sets
                                    else c.final_rest_s)

    def next_set(self, ev) -> None:
        c = self.ctx
        c.set_index, c.rep, c.emg_above_since_s = c.sets_completed, 0, None

    def store_paused_from(self, ev) -> None:
        self.ctx.paused_from = State[ev.transition.source]

    def clear_paused_from(self, ev) -> None:
        self.ctx.paused_from = None

    def store_fault(self, ev) -> None:
        cause = ev.kwargs.get("cause") or self.ctx.fault_cause or ev.kwargs.get("reason")
        self.ctx.fault_cause = str(cause or "unspecified")
        self.ctx.paused_from = None

    def restart_set(self, ev) -> None:
        c = self.ctx
        c.set_index = min(c.sets_completed, max(c.n_sets - 1, 0))
        c.rep, c.paused_from, c.emg_above_since_s = 0, None, None

    # -- machine-level callback
    def after_any(self, ev) -> None:
        self._record(ev)


class SessionMachine:
    """The session state machine over a :class:`SessionContext`.

    ``on_transition(record)`` is called after every executed transition (e.g. a recorder's
    event writer). :meth:`fire` never raises for a trigger the current state does not allow
    (it returns False) but raises :class:`UnknownTrigger` for a name not in the table.
    """

    def __init__(self, context: SessionContext,
                 on_transition: Callable[[TransitionRecord], None] | None = None) -> None:
        if not context.reps_per_set or any(
                isinstance(n, bool) or not isinstance(n, int) or n < 1
                for n in context.reps_per_set):
            raise ValueError(f"reps_per_set must be integers >= 1, got "
                             f"{context.reps_per_set!r}")
        self.context = context
        self.history: list[TransitionRecord] = []
        self._on_transition = on_transition
        self._model = _Guards(context, self._record)
        self._machine = Machine(
            model=self._model, states=State, transitions=TRANSITIONS, initial=S.IDLE,
            queued=True, auto_transitions=False, send_event=True,
            ignore_invalid_triggers=False, after_state_change="after_any")
        # the table is static: which triggers each state has, looked up per tick without
        # asking the machine (transitions' get_triggers scans every event each call)
        self._by_state: dict[State, frozenset[str]] = {
            st: frozenset(self._machine.get_triggers(st.name)) for st in S}
        self._auto_guard = {trig: getattr(self._model, g) for trig, g in _AUTO_GUARD.items()}

    @property
    def state(self) -> State:
        return self._model.state

    def allowed(self, trigger: str, **kw: Any) -> bool:
        """True if ``trigger`` would execute a transition now (guards evaluated)."""
        self._known(trigger)
        if trigger not in self._by_state[self.state]:
            return False
        return bool(getattr(self._model, f"may_{trigger}")(**kw))

    def allowed_triggers(self) -> list[str]:
        """The triggers that would execute now, in table order."""
        return [t for t in TRIGGERS if self.allowed(t)]

    def fire(self, trigger: str, reason: str = "", **kw: Any) -> bool:
        """Fire ``trigger`` (``reason`` goes to the record; ``cause=`` for ``fault``).

        Returns True if a transition executed (or, when called from inside a transition
        callback, was queued), False if the current state or a guard refused it.
        """
        self._known(trigger)
        if trigger not in self._by_state[self.state]:
            return False
        before = len(self.history)
        queued = bool(self._machine._transition_queue)
        self._model.trigger(trigger, reason=reason, **kw)
        return queued or len(self.history) > before

    def poll(self, reason: str = "") -> str | None:
        """The engine's per-tick step after updating the context: fault if the context holds
        a fault cause (or calibration became invalid where force depends on it), else the
        first automatic trigger that executes. Returns the trigger fired, or None."""
        c = self.context
        st = self._model.state             # self.state, read once (per tick)
        if c.fault_cause is not None and st is not S.FAULT:
            return "fault" if self.fire("fault", reason or c.fault_cause) else None
        if st in _NEEDS_CALIBRATION and not c.calibration_valid():
            self.fire("fault", reason or "calibration no longer valid",
                      cause="calibration_invalid")
            return "fault"
        here = self._by_state[st]
        for trig in AUTO_TRIGGERS:
            if trig in here and self._auto_guard[trig](None) and self.fire(trig, reason):
                return trig
        return None

    def action(self) -> str:
        """What the actuator must do now (:data:`ACTION`)."""
        return ACTION[self.state]

    def actuator_allowed(self) -> bool:
        """True where the actuator may produce force; False means SAFE (vented)."""
        return ACTION[self.state] != "safe"

    def gate(self, command: Command) -> Command:
        """``command`` where the actuator is allowed, else :data:`SAFE_COMMAND`."""
        return command if self.actuator_allowed() else SAFE_COMMAND

    # -- internals
    @staticmethod
    def _known(trigger: str) -> None:
        if trigger not in TRIGGERS:
            raise UnknownTrigger(f"unknown session trigger {trigger!r}; the table has: "
                                 f"{', '.join(TRIGGERS)}")

    def _record(self, ev) -> None:
        c = self.context
        rec = TransitionRecord(t_s=float(c.now_s), trigger=ev.event.name,
                               source=State[ev.transition.source],
                               dest=State[ev.transition.dest],
                               reason=str(ev.kwargs.get("reason", "")),
                               set_index=c.set_index, rep=c.rep)
        self.history.append(rec)
        if self._on_transition is not None:
            self._on_transition(rec)


def recorder_callback(recorder: Any, kind: str = "transition"
                      ) -> Callable[[TransitionRecord], None]:
    """An ``on_transition`` that writes each record as one event of ``recorder`` (an
    :class:`exoapp.session.recorder.Recorder`: ``event(kind, t_s, **data)``)."""
    def write(rec: TransitionRecord) -> None:
        data = rec.as_dict()
        recorder.event(kind, data.pop("t_s"), **data)
    return write
