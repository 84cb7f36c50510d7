"""The session engine: the per-tick planner that drives one session through its states.

It is the control loop's *tick hook* (:class:`exoapp.control.loop.ControlLoop`, ``hook=``):
each tick, ``before()`` estimates the knee state from the rod (through the linkage), updates
the target muscle's EMG envelope, advances the state machine (:mod:`exoapp.session.states`)
and returns the desired actuator (cylinder) force for the controller - or the safe command
where the state must vent. ``after()`` records the tick. It never writes to the backend and
never sees the valves: every command still goes through the safety supervisor.

What each state asks of the actuator (SEED-NOTES 6, thesis Fig. 32):

* ``DITHER``: no force on a still leg, the hold's damping on a moving one (``-D xdot``;
  the controller's dither keeps the rod from sticking). At plain zero force the unloaded
  leg swung up (seal stick-slip, the chamber feedforward, a barely damped 2 Hz hold of the
  subject): 1.4 rad/s after the default 1 s of dither, 4 rad/s after 3 s.
* ``WAIT_EMG``: the machine holds the leg where it is while the subject engages the target
  muscle: the start load (the force that gives the set's desired muscle force at the start
  posture) ramped in over ``engage_ramp_s``, plus the hold impedance about the rod position
  at entry (:mod:`exoapp.session.hold`), so the leg stays put whether the subject pushes
  less or more. The EMG counts only once the start load is fully in. When the target
  muscle's EMG envelope stays above the threshold (fraction of MVC) for the hold time,
  tracking starts. A missing (NaN) or
  implausible (above ``emg_max_frac`` x MVC, or stuck flat) EMG is a fault, not a trigger.
* ``TRACK``: the cylinder force of :mod:`exoapp.session.planner` (direct mode: the
  profile's force through the exact inverse, or the force bank with ``banks``, one
  :class:`~exoapp.session._bank.SetBank` a set; indirect mode, Sec. 9.1: the knee muscle
  torque held at the value the direct method starts from) at the knee estimate (the
  tracker's latency and hold undone, :class:`~exoapp.control.estimate.KneeEstimator`)
  one control period ahead: the force planned now acts during the next tick (each ms of
  plan latency moved Table 4's mean muscle force by ~0.7 %).
  Repetitions are counted by :mod:`exoapp.session.repetitions`. Entering TRACK blends
  from the hold force to the profile's over ``blend_s`` (bumpless transfer).
* ``REST``: the force the set ended with fades out over ``unload_s`` while the hold
  impedance keeps the leg (its rest point following the leg, so it lets go too), and the
  virtual subject holds still until 1.5 ``unload_s``, then lets go (``rest_action =
  "zero_force"``), or that force is held (``"hold"``). After the last set it always
  unloads, and DONE (vented) follows after ``2 unload_s`` (``final_rest_s``): venting at
  once, at the set's full load, kicked the knee (1.7 rad/s in quick_demo).

A simulated backend (one with a ``plant``) additionally tells the virtual subject what to do
(:mod:`exoapp.session.coach`: engage, start the repetitions, hold, relax) and gives ground
truth (true muscle forces, true knee angle) for the recording; on hardware those columns are
NaN and the person follows the operator's instructions instead.
"""

from __future__ import annotations

import collections
import math
from typing import Any

from exoapp.control.estimate import KneeEstimator
from exoapp.control.safety import cause_code
from exoapp.io.channels import SAFE_COMMAND
from exoapp.model.leg import SEATED_HIP_RAD    # the rig's seated posture (re-exported)
from exoapp.session.coach import SubjectCoach
from exoapp.session.codes import Mode, State
from exoapp.session.columns import session_columns
from exoapp.session.emg_gate import EmgGate
from exoapp.session.hold import HoldImpedance
from exoapp.session.planner import ForcePlanner
from exoapp.session.repetitions import RepetitionCounter
from exoapp.session.states import SessionMachine


class SessionEngine:
    """Per-tick planner for one session (see the module doc)."""

    def __init__(self, protocol, *, model, leg, device, inverse, backend, recorder=None,
                 emg_processor=None, posture=(SEATED_HIP_RAD, 0.0),
                 hold_stiffness_N_m=5.0e3, hold_damping_N_s_m=800.0, engage_ramp_s=1.5,
                 hold_filter_s=0.02, blend_s=0.4, unload_s=0.5,
                 emg_max_frac=3.0, rep_timeout_s=60.0, stop_at_end=True, banks=None):
        self.p = protocol
        self.model, self.device = model, device
        self.link = device.linkage
        self.backend = backend
        self.plant = getattr(backend, "plant", None)
        self.recorder = recorder
        self._last_t, self._last_sample = math.nan, None   # the last tick's (vented())
        self.hold = HoldImpedance(hold_stiffness_N_m, hold_damping_N_s_m,
                                  protocol.limits.max_force_N)
        self.engage_ramp_s, self.hold_filter_s = engage_ramp_s, hold_filter_s
        self._xf = math.nan
        # the knee now: the position sensor's latency and hold undone for the force target
        self._knee_est = KneeEstimator(self.link, device.sensors.position, hold_filter_s)
        self.blend_s, self.unload_s = blend_s, unload_s
        self.rate_filter_s = 0.02
        self.period_s = 1.0 / float(protocol.loop_rate_Hz)
        self._t_ref, self._ref_rate = math.nan, 0.0
        self._track_t0, self._F_enter = -math.inf, 0.0
        self._F_start = 0.0
        self._xv = math.nan
        self.reps = RepetitionCounter(rep_timeout_s)
        self.stop_at_end = stop_at_end
        self.names = model.names
        self.emg_names = tuple(backend.emg_muscles)
        self.emg = EmgGate(emg_processor, self.emg_names, protocol.target_muscle,
                           emg_max_frac)
        self.ctx = protocol.session_context()
        self.ctx.final_rest_s = 2.0 * unload_s      # the last REST unloads before DONE
        self.machine = SessionMachine(self.ctx, on_transition=self._on_transition)
        self.columns = session_columns(self.names, self.emg_names)
        self._ops: collections.deque = collections.deque()
        self._noted_fault = None        # the supervisor's fault last put on record
        self.finished = False
        self.outcome = "running"
        self.end_as = "aborted"         # the outcome of ABORTED (unattended.py: interrupted)
        self.faults: list[dict[str, Any]] = []
        # per-tick state
        self.knee = self.knee_v = math.nan
        self.f_des = self.f_pred = self.tau_des = self.F_des = 0.0
        self.preds = [0.0] * len(self.names)
        self.direction = 0
        self._state_t0 = 0.0
        self._tau_m_indirect = None
        self._last_F = 0.0
        self.supervisor = None                        # set by the runner (fault reset)
        self.on_refused = None          # (trigger, state, reason): a front end is told
        lim = device.limits
        self.planner = ForcePlanner(protocol, model=model, leg=leg, linkage=self.link,
                                    inverse=inverse, posture=posture,
                                    knee_limits_rad=(lim.knee_min_rad, lim.knee_max_rad),
                                    banks=banks)
        self.coach = SubjectCoach(self.plant, self.planner)
        self.subject_name = getattr(self.plant.subject, "name", "?") \
            if self.plant is not None and self.plant.subject is not None else "?"

    # ------------------------------------------------------------------ operator path
    def request(self, trigger: str, reason: str = "operator",
                faults_seen: int | None = None) -> None:
        """Queue an operator trigger (thread-safe); handled at the start of a tick, after a
        fault latched meanwhile has taken the machine to FAULT. A ``reset`` clears the
        fault it was asked for only: one latched after the request (or, with
        ``faults_seen``, after the operator's console was told of its ``faults_seen``-th
        fault) is not reset by it."""
        n = len(self.faults)
        self._ops.append((trigger, reason, n if faults_seen is None else min(faults_seen, n)))

    @property
    def state(self) -> State:
        return self.machine.state

    def current_set(self):
        sets = self.p.sets
        i, last = self.ctx.set_index, len(sets) - 1
        return sets[last if last < i else i]      # min(i, last): a few calls a tick

    # ------------------------------------------------------------------ the tick
    def before(self, t: float, s, rod_v: float):
        ctx = self.ctx
        ctx.now_s = t
        self._estimate(s, rod_v)
        self._update_emg(t, s)
        self._latch_fault()             # before the operator's triggers (request())
        while self._ops:
            trig, reason, n_faults = self._ops.popleft()
            state = self.machine.state
            if trig == "reset" and (state is not State.FAULT or len(self.faults) > n_faults):
                ok = False              # not in FAULT, or a newer fault than it was for
            else:
                if trig == "reset" and self.supervisor is not None:
                    self.supervisor.reset()
                    ctx.fault_cause = None
                ok = self.machine.fire(trig, reason=reason)
            if not ok and self.recorder is not None:
                # an operator action the table refused (abort in FAULT: reset first) is
                # on record too, with the state that refused it
                self.recorder.event("refused", t, trigger=trig, state=state.name.lower(),
                                    reason=reason)
            if not ok and self.on_refused is not None:
                self.on_refused(trig, state, reason)
        self.machine.poll()
        st = self.machine.state
        if st is State.TRACK:
            self._track_progress(t)
            st = self.machine.state
        self._apply_state_end(st)
        ref = self._reference(st, t)
        if not self.machine.actuator_allowed() or not math.isfinite(ref):
            self._t_ref, self._ref_rate = math.nan, 0.0
            return 0.0, 0.0, SAFE_COMMAND
        # reference rate (N/s, low-pass filtered difference) for feedforward controllers
        if math.isfinite(self._t_ref):
            dt = t - self._t_ref
            if dt > 0:
                raw = (ref - self._last_F) / dt
                a = dt / (dt + self.rate_filter_s)
                self._ref_rate += a * (raw - self._ref_rate)
        self._t_ref = t
        self._last_F = ref
        return ref, self._ref_rate, None

    def _latch_fault(self) -> None:
        """A fault the supervisor latched takes the machine to FAULT; one latched while
        the machine is there already (after a fault of the session's own) is on record
        too (and counts against a reset asked before it)."""
        sup = self.supervisor
        if sup is None or not sup.latched or sup.fault is self._noted_fault:
            return
        f = self._noted_fault = sup.fault
        if self.machine.state is not State.FAULT:
            self.ctx.fault_cause = f.cause
            self.machine.fire("fault", reason=str(f), cause=f.cause)
        else:
            t = self.ctx.now_s
            self.faults.append({"t_s": t, "cause": f.cause, "reason": str(f)})
            if self.recorder is not None:
                self.recorder.event("fault", t, cause=f.cause, reason=str(f))

    def after(self, t, s, cmd, out, timing, fault) -> None:
        rec = self.recorder
        if rec is None:
            return
        self._last_t, self._last_sample = t, s
        rec.append(self._row(t, self.machine.state, s, out, timing, fault))
        if rec.alarm and self.machine.state is not State.FAULT:
            self.ctx.fault_cause = "recorder"
            self.machine.fire("fault", reason=f"recording alarm: {rec.alarm}",
                              cause="recorder")

    def vented(self, t: float, fault) -> None:
        """The loop stopped on a signal and vented the valves (at loop time ``t``): a last
        row says so one period after the last one (the sensors as last read, both valves
        0 V, state FAULT, the fault's code)."""
        s = self._last_sample
        if self.recorder is not None and s is not None:
            t = self._last_t + self.period_s
            self.recorder.append(self._row(t, State.FAULT, s, SAFE_COMMAND, (t, t, t), fault))

    def _row(self, t, st, s, out, timing, fault) -> tuple:
        """One recording row, in column order (session_columns)."""
        cs = self.current_set()
        plant = self.plant
        if plant is not None:
            truth, knee_true = plant.muscle_forces_total_N, plant.knee_angle_rad
        else:
            truth, knee_true = (math.nan,) * len(self.names), math.nan
        emg = s.emg_V
        if len(emg) != len(self.emg_names):
            emg = (math.nan,) * len(self.emg_names)
        # one tuple in column order (session_columns); rep_index: the repetition's index
        # (the last one's through the REST after it, where ctx.rep counts them all)
        rep = self.ctx.rep
        return (t, float(int(st)), float(cs.index + 1),
                float(rep if rep < cs.repetitions else cs.repetitions - 1),
                float(self.direction), float(int(cs.mode)), s.pressure_a_Pa,
                s.pressure_b_Pa, s.force_N, s.rod_position_m, self.knee, self.knee_v,
                out.valve_a_V, out.valve_b_V, self.F_des, self.tau_des, self.f_des,
                self.f_pred, *self.preds, *truth, knee_true, *emg, *self.emg.env,
                timing[0], timing[1], timing[2],
                float(cause_code(fault.cause) if fault is not None else 0))

    # ------------------------------------------------------------------ estimation
    def _estimate(self, s, rod_v: float) -> None:
        est = self._knee_est
        est.update(s, rod_v)
        self.knee, self.knee_v, self.direction = est.knee_rad, est.knee_velocity_rad_s, \
            est.direction
        self._xf, self._xv = est.rod_filtered_m, rod_v

    def _update_emg(self, t: float, s) -> None:
        gate = self.emg
        if gate.processors is None:
            return
        gate.update(s.emg_V)
        if gate.target is None:
            return
        e = gate.target_env
        ctx = self.ctx
        if self.machine.state is State.WAIT_EMG:
            bad = gate.problem()
            if bad:
                ctx.fault_cause = "emg"
                self.machine.fire("fault", reason=bad, cause="emg")
                return
            thr = self.current_set().threshold_frac_mvc
            loaded = t - self._state_t0 >= self.engage_ramp_s   # the start load is in
            if e >= thr and loaded:
                if ctx.emg_above_since_s is None:
                    ctx.emg_above_since_s = t
            else:
                ctx.emg_above_since_s = None
        else:
            ctx.emg_above_since_s = None

    # ------------------------------------------------------------------ state logic
    def _on_transition(self, rec) -> None:
        if self.recorder is not None:
            d = rec.as_dict()
            d.pop("t_s", None)
            self.recorder.event("transition", rec.t_s, **d)
        dest = State(rec.dest) if not isinstance(rec.dest, State) else rec.dest
        self._state_t0 = rec.t_s
        coach = self.coach
        if dest is State.WAIT_EMG:
            cs = self.current_set()
            self._tau_m_indirect = None
            self.hold.capture(self._xf)
            # the start load at the posture the leg is in: the seals may hold a relaxed leg
            # off the range start after a rest, and a person resuming a paused repetition
            # has not gone back (a load planned for the range start gave the wrong muscle
            # force when tracking began: ~200 N on every set)
            k0 = self.knee if math.isfinite(self.knee) else None
            self._F_start = self.planner.start_force(cs, k0)
            coach.engage(cs, self.knee, k0)
        elif dest is State.TRACK:
            self.reps.start(rec.t_s)
            if rec.source is not State.TRACK:     # not between repetitions: no force step
                self.planner.restart()
            if rec.source is State.WAIT_EMG:
                self._track_t0, self._F_enter = rec.t_s, self._last_F
                coach.start_strokes(self.current_set().repetitions - self.ctx.rep)
        elif dest in (State.REST, State.DITHER):
            self._F_enter = self._last_F
            self.hold.capture(self._xf)
            lets_go = self.p.rest_action != "hold" or not self._more_sets()
            coach.hold(dest, rec.t_s, self.current_set().range_rad[0],
                       1.5 * self.unload_s if lets_go else math.inf)
        elif dest in (State.FAULT, State.ABORTED, State.PAUSED, State.IDLE, State.DONE):
            coach.stopped(dest)
        if dest is State.FAULT:
            self.faults.append({"t_s": rec.t_s, "cause": self.ctx.fault_cause,
                                "reason": rec.reason})

    def _more_sets(self) -> bool:
        """A set is left after this REST (else it is the last one, which always unloads)."""
        return self.ctx.sets_completed < self.ctx.n_sets

    def _apply_state_end(self, st: State) -> None:
        if not self.stop_at_end:
            return
        if st is State.DONE:
            self.finished, self.outcome = True, "completed"
        elif st is State.ABORTED:
            self.finished, self.outcome = True, self.end_as
        elif st is State.FAULT:
            self.finished, self.outcome = True, "fault"

    def _track_progress(self, t: float) -> None:
        cs = self.current_set()
        k = self.knee
        if not math.isfinite(k):
            return
        reps = self.reps
        if reps.update(t, k, *cs.range_rad):
            self.machine.fire("rep_done", reason=f"repetition {self.ctx.rep + 1} done")
            return
        self.coach.redo_missing(cs.repetitions - self.ctx.rep, reps.reached_end,
                                t - reps.t0_s)
        if reps.overdue(t):
            self.ctx.fault_cause = "stall"
            self.machine.fire("fault", reason=f"no repetition completed in "
                              f"{reps.timeout_s:g} s (subject blocked?)", cause="stall")

    def _reference(self, st: State, t: float) -> float:
        self.tau_des = self.f_des = self.f_pred = 0.0
        if st is State.WAIT_EMG:
            ramp = min(1.0, (t - self._state_t0) / self.engage_ramp_s) \
                if self.engage_ramp_s > 0 else 1.0
            self.F_des = self._hold_force(ramp * self._F_start)
            return self.F_des
        if st is State.TRACK:
            F = self._desired_force(t)
            blend = (t - self._track_t0) / self.blend_s if self.blend_s > 0 else 1.0
            if blend < 1.0 and math.isfinite(F):   # bumpless hand-over from the hold
                F = self._F_enter + (F - self._F_enter) * max(0.0, blend)
                self.F_des = F
            return F
        if st is State.REST:
            if self.p.rest_action == "hold" and self._more_sets():
                return self._F_enter
            # unload gently: the subject is still pushing when the set ends
            fade = 1.0 - (t - self._state_t0) / self.unload_s if self.unload_s > 0 else 0.0
            self.coach.relax_if_due(t)
            # the hold's rest point follows the leg, so its spring lets go with the load
            if self.unload_s > 0:
                self.hold.follow(self._xf, self.period_s / (0.5 * self.unload_s))
            self.F_des = self._hold_force(self._F_enter * max(0.0, fade))
            return self.F_des
        if st is State.DITHER:     # the hold's damping only: its rest point is the leg
            self.F_des = self._hold_force(0.0, spring=False)
            return self.F_des
        self.F_des = 0.0
        return 0.0

    def _hold_force(self, feedforward_N: float, spring: bool = True) -> float:
        """Feedforward plus the hold impedance (:class:`HoldImpedance`), within the force
        limit."""
        return self.hold.force(feedforward_N, self._xf, self._xv, spring)

    def _desired_force(self, t: float) -> float:
        """Cylinder force for the current set at the current state (planner.py)."""
        cs = self.current_set()
        if not math.isfinite(self.knee):
            self.F_des = math.nan
            return math.nan
        if cs.mode is Mode.INDIRECT and self._tau_m_indirect is None:
            self._tau_m_indirect = self.planner.indirect_torque(cs)
        plan = self.planner.plan(cs, self.knee, self.knee_v, tau_muscle_Nm=self._tau_m_indirect,
                                 time_s=t - self.reps.t0_s, repetition=self.ctx.rep,
                                 direction=self.direction, now_s=t, lead_s=self.period_s)
        self.preds = plan.predicted_N
        self.f_des, self.f_pred = plan.muscle_desired_N, plan.muscle_predicted_N
        lim = self.p.limits.max_force_N
        F = plan.force_N
        F = -lim if -lim > F else F            # min(max(F, -lim), lim), per tick inline
        self.tau_des = plan.torque_Nm
        self.F_des = F = lim if lim < F else F
        return F
