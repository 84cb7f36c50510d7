"""The virtual subject's nervous system at run time (see :mod:`exoapp.sim.subject`).

Every ``1 / ns_rate_Hz`` (5 ms) :meth:`NervousSystem.update`:

1. records the joint state and the felt pad torque; reads them back ``reaction_delay_s`` ago;
2. advances the intent (:class:`~exoapp.sim.intent.IntentControl`) and gets the intended
   knee angle/velocity/acceleration;
3. computes the wanted muscle torque (joint-torque convention, docs/conventions.md):
   ``tau = -g(q_int) - M qdd_int - (kp e + kd e' + I) - c_load L`` with ``e = q_int - q``
   on the delayed state, ``L`` the filtered delayed pad torque, clamped to the muscles'
   capacity at the current posture (``capacity_fraction`` of it);
4. shares it among the muscles by the static optimization with the subject's true model:
   knee only (hip/ankle held) by the exact single-joint breakpoint solution in plain Python
   (the same optimum as :meth:`StaticOptimizer.solve_dual`, tested; reference version and
   the moment-arm closures in :mod:`exoapp.sim.single_joint`, re-exported here), or all
   three joints (leg3) with :meth:`StaticOptimizer.solve_dual`;
5. activation dynamics of every muscle (excitation = force / f_max, first order, exact);
6. mechanical force = activation ``electromechanical_delay_s`` ago times f_max; the muscle
   torque on the leg ``A_true(q) F`` is held until the next update.
"""

from __future__ import annotations

import math

import numpy as np

from exoapp.errors import InfeasibleTarget, SolverError
from exoapp.model.muscles import MuscleModel
from exoapp.optimize.static_opt import StaticOptimizer, single_joint_multiplier
from exoapp.sim.intent import IntentControl, Phase
from exoapp.sim.single_joint import compile_arm, so_single_joint
from exoapp.sim.subject import VirtualSubject

__all__ = ["NervousSystem", "so_single_joint", "compile_arm"]

_MOVING, _HOLD, _ENGAGE, _MVC, _RELAXED = (Phase.MOVING, Phase.HOLD, Phase.ENGAGE, Phase.MVC,
                                           Phase.RELAXED)


class NervousSystem:
    """Run-time motor control of one virtual subject on one plant.

    ``mech`` the plant's mechanics object (``gravity_torque(knee)``, ``k_imp``, ``b_imp``,
    ``q_ref``, ``tau_muscle``); ``joints3`` True for the 3-DOF leg; ``posture`` the held
    (hip, knee, ankle); ``mkk`` the knee inertia of the subject's internal model.
    """

    def __init__(self, subject: VirtualSubject, model: MuscleModel, mech, *, joints3: bool,
                 posture, mkk: float, intent_rng, t0: float = 0.0):
        mo = subject.motor
        self.subject, self.model, self.mech = subject, model, mech
        self.motor = mo
        self.joints3 = joints3
        self.posture = tuple(posture)
        self.mkk = mkk
        self.period = 1.0 / mo.ns_rate_Hz
        self.intent = IntentControl(subject.intent, intent_rng, t0)
        self.names = model.names
        self.fmax = [m.f_max_N for m in model.muscles]
        sig = model.specific_tension_N_per_cm2
        self.h = [0.5 * f * f / (sig * sig) for f in self.fmax]
        self.n = len(self.fmax)
        knee = [(i, a) for i, m in enumerate(model.muscles) for a in m.arms
                if a.joint == "knee"]
        self._k_idx = [i for i, _ in knee]
        self._k_fns = [compile_arm(a) for _, a in knee]
        self._k_h = [self.h[i] for i in self._k_idx]
        self._k_fmax = [self.fmax[i] for i in self._k_idx]
        # muscles that can ever be active: knee muscles (1-DOF) or all (3-DOF)
        self._play = list(range(self.n)) if joints3 else list(self._k_idx)
        self.so3 = StaticOptimizer(model, ("hip", "knee", "ankle")) if joints3 else None
        self.delay_steps = max(0, int(round(mo.reaction_delay_s / self.period)))
        self.emd_steps = max(0, int(round(mo.electromechanical_delay_s / self.period)))
        self.f_up = 1.0 - math.exp(-self.period / mo.activation_tau_s)
        self.f_down = 1.0 - math.exp(-self.period / mo.deactivation_tau_s)
        self.f_load = 1.0 - math.exp(-self.period / mo.load_tau_s)
        self.f_load_hold = 1.0 - math.exp(-self.period / mo.load_tau_hold_s)
        self._k0, self._b0 = mo.intrinsic_stiffness[1], mo.intrinsic_damping[1]
        self._kp, self._kd, self._ki_dt = mo.kp_Nm_rad, mo.kd_Nms_rad, mo.ki_Nm_rad_s * self.period
        self._lc, self._frac = mo.load_compensation, mo.capacity_fraction
        self._spt, self._dpt = mo.stiffness_per_torque, mo.damping_per_torque
        self.reset(t0)

    def reset(self, t0: float) -> None:
        self.next_t = t0
        self._hist_n = self.delay_steps + 1
        self._hist: list = [None] * self._hist_n
        self._hist_pos = 0
        self._hist_full = False
        self.excitation = [0.0] * self.n
        self.activation = [0.0] * self.n
        # ring of the activations of the playing muscles, EMD deep
        self._emd = [[0.0] * len(self._play) for _ in range(self.emd_steps)]
        self._emd_pos = 0
        self.forces = [0.0] * self.n
        self.integral = [0.0, 0.0, 0.0]
        self.load = 0.0
        self.tau_command = [0.0, 0.0, 0.0]
        self.q_int = (self.posture[0], self.intent.params.start_rad, self.posture[2])
        self.saturated = False
        self._active = None

    # ------------------------------------------------------------------ one update
    def update(self, t: float, q, qd, pad_torque: float) -> None:
        """One nervous-system update at time ``t``: joint state ``q``/``qd`` (3 each), the
        felt pad torque (N m, joint-torque convention). The knee-only case goes to
        :meth:`_update_knee`; the general path below serves the 3-DOF leg."""
        if not self.joints3:
            self._update_knee(t, q, qd[1], pad_torque)
            return
        mo, mech = self.motor, self.mech
        # sensed state, reaction_delay_s ago (ring of delay_steps + 1 entries)
        ring, pos = self._hist, self._hist_pos
        ring[pos] = (q[0], q[1], q[2], qd[0], qd[1], qd[2], pad_torque)
        pos += 1
        if pos == len(ring):
            pos = 0
        self._hist_pos = pos
        d = ring[pos] if self._hist_full or pos == 0 else ring[0]
        if pos == 0:
            self._hist_full = True
        intent = self.intent
        intent.update(t, q[1], d[1])
        phase = intent.phase
        qi, qdi, qddi = intent.reference(t)
        if phase is Phase.MOVING:
            self.load += (d[6] - self.load) * self.f_load
        elif phase is Phase.HOLD or phase is Phase.ENGAGE:
            # ENGAGE too: the load felt while pushing against the machine's hold carries
            # into the motion, so starting to move does not drop the effort
            self.load += (d[6] - self.load) * self.f_load_hold
        active = phase is not Phase.RELAXED
        # knee moment arms (true model) at the current posture, and the capacity
        knee = q[1]
        arms = [f(knee) for f in self._k_fns]
        kfm = self._k_fmax
        lo = hi = 0.0
        for a, fm in zip(arms, kfm):
            if a > 0.0:
                hi += a * fm
            else:
                lo += a * fm
        frac = mo.capacity_fraction
        lo *= frac
        hi *= frac
        if phase is Phase.MOVING or phase is Phase.HOLD or phase is Phase.ENGAGE:
            e = qi - d[1]
            tau_k = (-mech.gravity_torque(qi) - self.mkk * qddi
                     - (mo.kp_Nm_rad * e + mo.kd_Nms_rad * (qdi - d[4]) + self.integral[1])
                     - mo.load_compensation * self.load)
            if phase is Phase.ENGAGE:
                # push at least with the intended effort (beyond the felt load)
                tau_k -= max(0.0, intent.engage_effort(t) - mo.load_compensation * self.load)
            elif lo < tau_k < hi:
                self.integral[1] += mo.ki_Nm_rad_s * e * self.period
        elif phase is Phase.MVC:
            tau_k = lo
        else:                                   # RELAXED
            tau_k = 0.0
            self.integral[1] = 0.0
        if tau_k <= lo:
            tau_k = lo
            self.saturated = True
        elif tau_k >= hi:
            tau_k = hi
            self.saturated = True
        else:
            self.saturated = False
        self.q_int = (self.posture[0], qi, self.posture[2])
        fmax, exc, act, fo = self.fmax, self.excitation, self.activation, self.forces
        up, down = self.f_up, self.f_down
        emd = self._emd
        if emd:
            slot = self._emd_pos
            old = emd[slot]                   # activations EMD ago (play order)
            self._emd_pos = slot + 1 if slot + 1 < len(emd) else 0
        forces = self._so3(q, d, tau_k, active)
        for k, i in enumerate(self._play):
            u, a = forces[i] / fmax[i], act[i]
            a += (u - a) * (up if u > a else down)
            exc[i], act[i] = u, a
            if emd:
                old[k], a = a, old[k]
            fo[i] = a * fmax[i]
        tau = self.model.moment_arms(q) @ np.array(fo)
        mech.tau_muscle = [float(tau[0]), float(tau[1]), float(tau[2])]
        # intrinsic impedance of the active muscles about the intended trajectory
        if active is not self._active:
            self._active = active
            mech.k_imp = list(mo.intrinsic_stiffness) if active else [0.0, 0.0, 0.0]
            mech.b_imp = list(mo.intrinsic_damping) if active else [0.0, 0.0, 0.0]
        if active:
            ta = -tau_k if tau_k < 0.0 else tau_k
            mech.k_imp[1] = self._k0 + mo.stiffness_per_torque * ta
            mech.b_imp[1] = self._b0 + mo.damping_per_torque * ta
        mech.q_ref[1] = qi
        mech.qd_ref[1] = qdi        # the mechanics advances q_ref with it until the next update

    def _update_knee(self, t: float, q, wk: float, pad: float) -> None:
        """:meth:`update` for the knee-only case (the default): the same computation with
        scalars prepared at construction and the single-joint optimum inlined."""
        mech = self.mech
        qk = q[1]
        ring, pos = self._hist, self._hist_pos
        ring[pos] = (qk, wk, pad)
        pos += 1
        if pos == self._hist_n:
            pos = 0
            self._hist_full = True
        self._hist_pos = pos
        dq, dw, dpad = ring[pos] if self._hist_full else ring[0]
        intent = self.intent
        intent.update(t, qk, dq)
        phase = intent.phase
        qi, qdi, qddi = intent.reference(t)
        if phase is _MOVING:
            self.load += (dpad - self.load) * self.f_load
        elif phase is _HOLD or phase is _ENGAGE:
            # ENGAGE too: the load felt while pushing against the machine's hold carries
            # into the motion, so starting to move does not drop the effort
            self.load += (dpad - self.load) * self.f_load_hold
        arms = [f(qk) for f in self._k_fns]
        kfm = self._k_fmax
        lo = hi = 0.0
        for a, fm in zip(arms, kfm):
            if a > 0.0:
                hi += a * fm
            else:
                lo += a * fm
        frac = self._frac
        lo *= frac
        hi *= frac
        integral = self.integral
        if phase is _MOVING or phase is _HOLD or phase is _ENGAGE:
            e = qi - dq
            tau = (-(mech.gc * math.cos(qi) + mech.gs * math.sin(qi)) - self.mkk * qddi
                   - (self._kp * e + self._kd * (qdi - dw) + integral[1])
                   - self._lc * self.load)
            if phase is _ENGAGE:
                # push at least with the intended effort (beyond the felt load)
                tau -= max(0.0, intent.engage_effort(t) - self._lc * self.load)
            elif lo < tau < hi:
                integral[1] += self._ki_dt * e
        elif phase is _MVC:
            tau = lo
        else:                                   # RELAXED
            tau = 0.0
            integral[1] = 0.0
        if tau <= lo:
            tau = lo
            self.saturated = True
        elif tau >= hi:
            tau = hi
            self.saturated = True
        else:
            self.saturated = False
        self.q_int = (self.posture[0], qi, self.posture[2])
        self.tau_command[1] = tau
        # static optimum (exact single-joint solution, as so_single_joint)
        kh = self._k_h
        lam = single_joint_multiplier(arms, kh, kfm, tau)
        # activation dynamics, electromechanical delay, muscle torque
        act, exc, fo = self.activation, self.excitation, self.forces
        up, down = self.f_up, self.f_down
        emd = self._emd
        if emd:
            slot = self._emd_pos
            old = emd[slot]
            self._emd_pos = slot + 1 if slot + 1 < len(emd) else 0
        tk = 0.0
        j = 0
        for i in self._k_idx:
            fm, a_arm = kfm[j], arms[j]
            u = a_arm * kh[j] * lam
            u = 0.0 if u <= 0.0 else (1.0 if u >= fm else u / fm)
            a = act[i]
            exc[i] = u
            if u != a:
                a += (u - a) * (up if u > a else down)
                act[i] = a
            if emd:
                old[j], a = a, old[j]
            f = a * fm
            fo[i] = f
            tk += f * a_arm
            j += 1
        mech.tau_muscle[1] = tk
        if (phase is not _RELAXED) is not self._active:
            self._active = phase is not _RELAXED
            mo = self.motor
            mech.k_imp = list(mo.intrinsic_stiffness) if self._active else [0.0, 0.0, 0.0]
            mech.b_imp = list(mo.intrinsic_damping) if self._active else [0.0, 0.0, 0.0]
        if self._active:
            ta = -tau if tau < 0.0 else tau
            mech.k_imp[1] = self._k0 + self._spt * ta
            mech.b_imp[1] = self._b0 + self._dpt * ta
        mech.q_ref[1] = qi
        mech.qd_ref[1] = qdi        # the mechanics advances q_ref with it until the next update

    def _so3(self, q, d, tau_k: float, active: bool) -> list[float]:
        """Hip and ankle hold + knee torque, shared by the 3-joint static optimization."""
        mo = self.motor
        tau = [0.0, tau_k, 0.0]
        if active:
            g = self.mech.leg.gravity(list(self.q_int))
            for j, k in ((0, 0), (2, 1)):
                e, ed = self.posture[j] - d[j], -d[3 + j]
                tau[j] = -float(g[j]) - (mo.hold_kp_Nm_rad[k] * e + mo.hold_kd_Nms_rad[k] * ed)
        arms = self.model.moment_arms(q)
        cap = self.so3.capacity(q, arms) * mo.capacity_fraction
        tc = np.clip(np.array(tau), cap[:, 0], cap[:, 1])
        self.tau_command = [float(v) for v in tc]
        for _ in range(6):
            try:
                f, _lam = self.so3.solve_dual(arms, tc)
                return [float(v) for v in f]
            except (InfeasibleTarget, SolverError):
                tc = tc * 0.8      # jointly infeasible corner: back off
        return [0.0] * self.n

    # ------------------------------------------------------------------ read-outs
    def muscle_torque(self, q) -> np.ndarray:
        """A_true(q) F at all three joints (N m)."""
        return self.model.moment_arms(q) @ np.array(self.forces)
