"""The force planner: from a set's muscle-force profile to the cylinder force, per tick.

Owned here (the session engine calls it; docs/conventions.md has the signs):

* Direct mode: the profile's desired target-muscle force at the knee state, the exact
  inverse (quasi-static Eq. 14 with the velocity terms and the subject's passive joint
  viscosity: ``tau_muscle + tau_act + p + c qd = 0``), the linkage to cylinder force.
* Indirect mode (thesis Sec. 9.1): the knee muscle torque held at the value the direct
  method starts from (at ``indirect_reference_rad``, else the start of the range), so the
  target force follows the moment arms.
* Profiles are defined on their set's range of motion: outside it (a leg resting a few
  degrees below the start, an overshoot past the end) the profile's value at the nearer
  end is asked for, at the posture the leg is really in (moment arms, gravity, linkage;
  within the model's range and the device's knee limits), so entering the range is
  seamless. The engine clamps the resulting force to the protocol's force limit.
* The way back: while the knee is not extending (flexing, or still at a turn), a *rise*
  of an angle-only profile's target force is limited to what the profile asks at the set's
  knee speed (``max |dF/dq| x knee_velocity_rad_s``, :meth:`ForcePlanner.return_rate`).
  A profile that grows toward flexion (Table 4 sets 8 and 9) otherwise pulls harder the
  further the knee gives way - a negative stiffness of ~500 N m/rad on set 8, beyond what
  the leg holds: the simulated knee collapsed into flexion at 4.6 rad/s and rebounded.
  Extension is never limited; the limit restarts when TRACK is entered from another state
  (:meth:`ForcePlanner.restart`; not between repetitions, where the knee may still be
  coming back). The plan's desired force stays the profile's (what is
  recorded and reported); the planned and predicted force is the limited one.
* The force bank (``inverse_method = "bank"``, :mod:`exoapp.session._bank`): direct mode
  takes the cylinder force from the set's bank at the knee and velocity instead of the
  exact inverse; the predicted muscle forces are the forward static optimization's for
  that force. A tick whose target the way back's limit lowered, or whose knee is outside
  the set's range, is solved exactly (the bank holds the profile's force over the range
  only; ``bank_limited_ticks``).
* A declarative profile of the knee angle alone is evaluated at ``TABLE_POINTS`` angles when
  the planner is built and interpolated linearly per tick (exact for the constant and linear
  Table 4 sets; 80 ms of evaluation would be an overrun inside a tick); any other profile
  is evaluated every tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from exoapp.errors import ProfileError
from exoapp.profile.api import ProfileState
from exoapp.session.codes import Direction, Mode

__all__ = ["ForcePlanner", "Plan", "TABLE_POINTS"]

#: angle-only profiles are evaluated at this many points per set, then interpolated
TABLE_POINTS = 2001


@dataclass
class Plan:
    """One tick's plan: cylinder force (N), actuator torque (N m), desired and predicted
    target-muscle force (N), and the predicted force of every muscle (N, model order)."""

    force_N: float
    torque_Nm: float
    muscle_desired_N: float
    muscle_predicted_N: float
    predicted_N: list


class ForcePlanner:
    """Cylinder force for a set at a knee state (see the module doc)."""

    def __init__(self, protocol, *, model, leg, linkage, inverse, posture,
                 knee_limits_rad: tuple[float, float] | None = None, banks=None) -> None:
        self.p = protocol
        self.banks = dict(banks or {})     # set index -> session._bank.SetBank
        self.bank_limited_ticks = 0
        self.leg, self.link, self.inv = leg, linkage, inverse
        self.hip, self.ankle = float(posture[0]), float(posture[1])
        self.j = model.index(protocol.target_muscle)
        self._f_max = float(model.f_max[self.j])
        self._damping = getattr(leg, "joint_damping_Nms_rad", 0.0)   # the knee's viscosity
        # where the physics may be evaluated: the model's range within the device's
        lo, hi = model.joint_ranges_rad["knee"]
        if knee_limits_rad is not None:
            lo, hi = max(lo, knee_limits_rad[0]), min(hi, knee_limits_rad[1])
        self._knee_lo, self._knee_hi = lo, hi
        self._tables: dict[int, Any] = {cs.index: self._tabulate(cs) for cs in protocol.sets}
        self._rates = {cs.index: self._max_rise(cs) for cs in protocol.sets}
        self.restart()

    def restart(self) -> None:
        """Forget the return-rate limit's state (a new TRACK entry)."""
        self._f_held, self._t_held = math.nan, math.nan

    def return_rate(self, cs) -> float:
        """The fastest rise of the target force the way back may take (N/s; see the module
        doc); inf for a profile that is not a function of the knee angle alone."""
        return self._rates[cs.index]

    def _max_rise(self, cs) -> float:
        tab = self._tables[cs.index]
        if tab is False:
            return math.inf
        _, step, vals = tab
        slope = max((abs(b - a) for a, b in zip(vals, vals[1:])), default=0.0) / step
        return slope * cs.knee_velocity_rad_s

    def _limit(self, cs, f_d: float, now_s: float, direction: int) -> float:
        held, t = self._f_held, self._t_held
        if direction != Direction.EXTENDING and math.isfinite(held) and now_s > t:
            f_d = min(f_d, held + self._rates[cs.index] * (now_s - t))
        self._f_held, self._t_held = f_d, now_s
        return f_d

    def plan(self, cs, knee: float, knee_v: float, *, tau_muscle_Nm: float | None = None,
             time_s: float = 0.0, repetition: int = 0, direction: int = 0,
             now_s: float | None = None, lead_s: float = 0.0) -> Plan:
        """The plan for set ``cs`` at ``knee`` (rad) and ``knee_v`` (rad/s); indirect mode
        holds ``tau_muscle_Nm`` (default :meth:`indirect_torque`). ``time_s`` (since the
        repetition started), ``repetition`` and ``direction`` reach profiles that use them;
        ``now_s`` (the session clock) turns on the way back's rate limit (module doc).
        ``lead_s``: plan the force for the knee that far ahead (``knee + knee_v lead_s``;
        the desired force reported stays the profile's at ``knee``)."""
        if not math.isfinite(knee):
            nan = math.nan
            return Plan(nan, nan, nan, nan, [nan] * len(self.inv.model.names))
        v = knee_v if math.isfinite(knee_v) else 0.0
        ahead = knee + v * lead_s
        kq, kp = self._angles(cs, ahead)
        q = (self.hip, kp, self.ankle)
        p_act = self.leg.knee_passive(q, v) + self._damping * v
        f_a = self.profile_force(cs, kq, v, time_s, repetition, direction)
        f_d = f_a if ahead == knee else self.profile_force(
            cs, self._angles(cs, knee)[0], v, time_s, repetition, direction)
        if cs.mode is Mode.INDIRECT:
            tau_m = self.indirect_torque(cs) if tau_muscle_Nm is None else tau_muscle_Nm
            preds = self.inv.forces_for_torque(q, tau_m)
            tau = -p_act - tau_m
        else:
            f_plan = f_a if now_s is None else self._limit(cs, f_a, now_s, direction)
            bank = self.banks.get(cs.index)
            if bank is not None and not f_plan < f_a and bank.covers(kp):
                force = bank.force(kp, v)
                tau = self.link.torque_from_force(kp, force)
                preds = self.inv.forces_for_torque(q, -p_act - tau)
                return Plan(force, tau, f_d, preds[self.j], preds)
            if bank is not None:      # a target or knee the bank does not hold: exact
                self.bank_limited_ticks += 1
            tau, preds = self.inv.tick_forces(self.j, f_plan, q, p_act)
        return Plan(self.link.force_from_torque(kp, tau), tau, f_d, preds[self.j], preds)

    def profile_force(self, cs, knee: float, v: float = 0.0, time_s: float = 0.0,
                      repetition: int = 0, direction: int = 0) -> float:
        """The profile's desired target-muscle force (N) at ``knee``."""
        tab = self._tables[cs.index]
        if tab is not False:          # angle-only profile: exact values, interpolated
            lo, step, vals = tab
            x = (knee - lo) / step
            i = int(x)
            if i < 0:
                return vals[0]
            if i >= len(vals) - 1:
                return vals[-1]
            w = x - i
            return vals[i] + w * (vals[i + 1] - vals[i])
        return self._evaluate(cs, knee, v, time_s, repetition, direction)

    def _angles(self, cs, knee: float) -> tuple[float, float]:
        """(the profile's argument: the knee within the set's range, the physics' knee:
        where the leg is, within the model's and the device's range)."""
        # min(max(knee, lo), hi) twice a tick, as conditionals (max(a, b) is ``b if b > a
        # else a``, min(a, b) ``b if b < a else a``: the same result, NaN included)
        lo, hi = cs.range_rad
        kq = lo if lo > knee else knee
        lo, hi_p = self._knee_lo, self._knee_hi
        kp = lo if lo > knee else knee
        return (hi if hi < kq else kq), (hi_p if hi_p < kp else kp)

    def _at_rest(self, cs, k0: float | None) -> tuple[float, float, float]:
        """(physics knee, passive torque, actuator torque) giving the set's desired muscle
        force with the leg at rest at ``k0`` (default the start of the range)."""
        kq, kp = self._angles(cs, cs.range_rad[0] if k0 is None else k0)
        q = (self.hip, kp, self.ankle)
        p0 = float(self.leg.passive_torque(q, (0.0, 0.0, 0.0))[1])
        tau_act, _ = self.inv.tick_forces(self.j, self.profile_force(cs, kq), q, p0)
        return kp, p0, tau_act

    def start_force(self, cs, k0: float | None = None) -> float:
        """Cylinder force that gives the set's desired muscle force at knee ``k0`` (default
        the start of the range), at rest."""
        k0, _, tau_act = self._at_rest(cs, k0)
        return self.link.force_from_torque(k0, tau_act)

    def start_muscle_torque(self, cs, k0: float | None = None) -> float:
        """Knee muscle torque that gives the set's desired force at knee ``k0`` (default
        the start of the range), at rest."""
        _, p0, tau_act = self._at_rest(cs, k0)
        return -p0 - tau_act

    def indirect_torque(self, cs) -> float:
        """The knee muscle torque the direct method starts from (thesis Sec. 9.1)."""
        k0 = cs.indirect_reference_rad if cs.indirect_reference_rad is not None \
            else cs.range_rad[0]
        return self.start_muscle_torque(cs, k0)

    def _tabulate(self, cs):
        """(lo, step, values) for a declarative profile that depends on the knee angle only
        (TABLE_POINTS exact evaluations over the set's range), else False."""
        uses = cs.profile_impl.uses()
        if uses is None or not set(uses) <= {"knee", "knee_deg", "s"}:
            return False
        lo, hi = cs.range_rad
        step = (hi - lo) / (TABLE_POINTS - 1)
        return lo, step, [self._evaluate(cs, lo + i * step, 0.0, 0.0, 0, 0)
                          for i in range(TABLE_POINTS)]

    def _evaluate(self, cs, knee, v, time_s, repetition, direction) -> float:
        st = ProfileState(knee_rad=knee, knee_velocity_rad_s=v, time_s=max(0.0, time_s),
                          repetition=repetition, set_index=cs.index,
                          direction=Direction(direction) if direction else None)
        f = float(cs.profile_impl.desired(st, cs.parameters)[self.p.target_muscle])
        if f > self._f_max or f < 0.0:   # `profile check` refuses it; a profile can lie
            raise ProfileError(f"profile '{cs.profile}' asked {f:g} N of "
                               f"{self.p.target_muscle}, outside 0..{self._f_max:g} N "
                               f"(its f_max) at knee {knee:.4f} rad, repetition "
                               f"{repetition}, t {time_s:.3f} s")
        return f
