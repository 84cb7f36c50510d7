"""The inverse problem (thesis Ch. 7): the actuator torque that makes the nervous system's
optimal solution put a desired force into one target muscle.

Given the target muscle j, the desired force f_d, the joint state (q, qd, optionally qdd)
and the actuated joint, find the actuator torque such that the static optimization of
:mod:`exoapp.optimize.static_opt` predicts f_j = f_d. Torques follow
``docs/conventions.md``: the muscle torque at the constrained joints is

    tau_muscle = -p(q, qd, pelvis_acc) - M(q) qdd - tau_actuator        (Eq. 13/14)

and only the actuated joint's actuator torque is free.

``method="exact"`` (default) uses the optimum's structure: f_i = clip((A_c^T lam)_i/(2 w_i),
0, f_max_i), so f_j = f_d fixes one linear equation on the multipliers lam,
``a_j . lam = 2 w_j f_d``. With one constrained joint that *is* the answer (closed form,
no iteration); with several, the remaining rows ``A_r f(lam) = tau_r`` are a piecewise-
linear system solved by semismooth Newton on a k x k matrix (finite, no QP;
:mod:`exoapp.optimize.inverse_multi`). The actuator torque then follows from the actuated
row. At f_d = 0 (or f_max) a whole interval of torques gives that force; exact returns the
boundary, i.e. the least muscle effort (at f_d = 0 and one constrained joint, zero muscle
torque).

``method="iterative"`` is the thesis method kept as the reference: guess the actuator torque,
solve the QP, compare f_j with f_d, adjust (Brent's method on the torque), repeat.

A desired force outside [0, f_max] or beyond what any torque within the muscles' capacity
yields gives status ``unattainable`` with the nearest attainable force, never a silent
wrong number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exoapp.errors import InputError
from exoapp.model.muscles import JOINT_INDEX, JOINTS, MuscleModel
from exoapp.optimize.inverse_multi import solve_multi
from exoapp.optimize.static_opt import StaticOptimizer, _newton, so_single_joint

OK = "ok"
UNATTAINABLE = "unattainable"


@dataclass(frozen=True)
class InverseResult:
    muscle: str
    desired_force_N: float
    achieved_force_N: float
    status: str                       # "ok" | "unattainable"
    actuated_joint: str
    actuator_torque_Nm: float         # at the actuated joint, docs/conventions.md sign
    muscle_torque_Nm: np.ndarray      # (3,) A(q) f
    passive_torque_Nm: np.ndarray     # (3,) gravity + velocity (+ pelvis) terms
    forces_N: np.ndarray              # (n_muscles,) predicted muscle forces
    constrained_joints: tuple[str, ...]
    method: str
    qp_solves: int = 0                # how many QPs the method needed (iterative only)


class InverseSolver:
    """Actuator torque for a desired target-muscle force.

    ``leg`` is an object with ``passive_torque(q, qd, pelvis_acc)`` and ``mass_matrix(q)``
    (:class:`exoapp.model.leg.LegModel`); ``None`` means a massless leg (muscle torque =
    minus actuator torque), useful for checking the muscle side alone.
    """

    def __init__(self, model: MuscleModel, leg=None, constrained_joints=("knee",),
                 actuated_joint: str = "knee", solver: str = "piqp"):
        self.model = model
        self.leg = leg
        self.so = StaticOptimizer(model, constrained_joints, solver)
        if actuated_joint not in JOINTS:
            raise InputError(f"actuated joint '{actuated_joint}': must be one of "
                             f"{', '.join(JOINTS)}")
        if actuated_joint not in self.so.joints:
            raise InputError(f"actuated joint '{actuated_joint}' must be one of the "
                             f"constrained joints {self.so.joints}: otherwise its torque "
                             "does not reach the muscles' optimization")
        self.actuated_joint = actuated_joint
        self.act = JOINT_INDEX[actuated_joint]
        self.k_act = self.so.joints.index(actuated_joint)
        self._single = len(self.so.joints) == 1
        # fast path tables for one constrained joint: (muscle index, arm function)
        self._row_entries = [(i, fn) for (j, i, fn) in model._entries if j == self.act]
        self._h = self.so.half_inv_w.tolist()
        self._fmax = self.so.f_max.tolist()

    # -- public --------------------------------------------------------------------------
    def passive(self, q, qd, qdd=None, pelvis_acc=(0.0, 0.0)) -> np.ndarray:
        """p + c qd + M qdd at the three joints (the non-muscle, non-actuator side of
        Eq. 13; ``c`` the leg's passive joint viscosity, ``joint_damping_Nms_rad``)."""
        if self.leg is None:
            return np.zeros(3)
        p = self.leg.passive_torque(q, qd, pelvis_acc)
        c = getattr(self.leg, "joint_damping_Nms_rad", 0.0)
        if c:
            p = p + c * np.asarray(qd, dtype=float)
        if qdd is not None:
            p = p + self.leg.mass_matrix(q) @ np.asarray(qdd, dtype=float)
        return p

    def solve(self, muscle: str, force_N: float, q, qd=(0.0, 0.0, 0.0), qdd=None,
              pelvis_acc=(0.0, 0.0), method: str = "exact") -> InverseResult:
        q, qd, f_d, j = self._validate(muscle, force_N, q, qd, qdd)
        p = self.passive(q, qd, qdd, pelvis_acc)
        arms = self.model.moment_arms(q)
        if method == "exact":
            f, status, nqp = self._exact(j, f_d, arms, p)
        elif method == "iterative":
            f, status, nqp = self._iterative(j, f_d, arms, p)
        else:
            raise InputError(f"inverse method '{method}': use 'exact' or 'iterative'")
        tau_m = arms @ f
        tau_act = -p[self.act] - tau_m[self.act]
        return InverseResult(muscle, f_d, float(f[j]), status, self.actuated_joint,
                             float(tau_act), tau_m, p, f, self.so.joints, method, nqp)

    def actuator_torque(self, j: int, f_d: float, q, passive_act: float) -> tuple[float, float]:
        """Per-tick fast path (one constrained joint, muscle index j, validated inputs).

        Returns (actuator torque at the actuated joint, achieved target force). The target
        force is clamped to [0, f_max]; callers compare to detect ``unattainable``.
        """
        if not self._single:     # the muscles' share; the actuator also takes passive_act
            res = self.solve(self.model.names[j], f_d, q)
            return -passive_act - float(res.muscle_torque_Nm[self.act]), res.achieved_force_N
        theta = q[self.act]
        h, fmax = self._h, self._fmax
        f_d = min(max(f_d, 0.0), fmax[j])
        a_j = 0.0
        arms = []
        for i, fn in self._row_entries:
            a = fn(theta)
            arms.append((i, a))
            if i == j:
                a_j = a
        if a_j == 0.0:
            return -passive_act, 0.0
        lam = f_d / (a_j * h[j])
        tau_m = 0.0
        for i, a in arms:
            u = a * h[i] * lam
            if u > 0.0:
                tau_m += a * (u if u < fmax[i] else fmax[i])
        return -passive_act - tau_m, f_d

    def tick_forces(self, j: int, f_d: float, q, passive_act: float):
        """Per-tick path that also returns every predicted muscle force.

        One constrained joint only (else falls back to :meth:`solve`). Returns
        (actuator torque, list of predicted forces in model order).
        """
        n = len(self._fmax)
        if not self._single:     # the muscles' share; the actuator also takes passive_act
            res = self.solve(self.model.names[j], f_d, q)
            return -passive_act - float(res.muscle_torque_Nm[self.act]), res.forces_N.tolist()
        theta = q[self.act]
        h, fmax = self._h, self._fmax
        # min(max(f_d, 0), fmax_j) as conditionals (max(a, b) is ``b if b > a else a``,
        # min(a, b) ``b if b < a else a``: the same result, NaN included); per tick
        f_d = 0.0 if 0.0 > f_d else f_d
        fm_j = fmax[j]
        f_d = fm_j if fm_j < f_d else f_d
        arms = [(i, fn(theta)) for i, fn in self._row_entries]
        a_j = 0.0
        for i, a in arms:           # the target's arm (the first entry of row j)
            if i == j:
                a_j = a
                break
        forces = [0.0] * n
        if a_j == 0.0:
            return -passive_act, forces
        lam = f_d / (a_j * h[j])
        tau_m = 0.0
        for i, a in arms:
            u = a * h[i] * lam
            if u > 0.0:
                u = u if u < fmax[i] else fmax[i]
                forces[i] = u
                tau_m += a * u
        return -passive_act - tau_m, forces

    def forces_for_torque(self, q, tau_muscle_act: float) -> list[float]:
        """Predicted muscle forces for a muscle torque at the actuated joint (one
        constrained joint): the forward static optimization, exact (dual) form, in plain
        Python (per tick in indirect mode); a torque beyond the muscles' capacity saturates
        every muscle that can produce its sign."""
        theta = q[self.act]
        arms = [0.0] * len(self._fmax)
        for i, fn in self._row_entries:
            arms[i] = fn(theta)
        return so_single_joint(arms, self._h, self._fmax, float(tau_muscle_act))

    # -- methods -------------------------------------------------------------------------
    def _exact(self, j, f_d, arms, p):
        so = self.so
        fmax_j = self._fmax[j]
        target = min(max(f_d, 0.0), fmax_j)
        ac = arms[so.rows]
        a_j = ac[:, j]
        if self._single:
            a_j = float(a_j[0])
            n = len(self._fmax)
            if a_j == 0.0:
                return np.zeros(n), (OK if f_d == 0 else UNATTAINABLE), 0
            h, fm = self._h, self._fmax
            lam = target / (a_j * h[j])           # = 2 w_j f_d / a_j
            row = arms[self.act].tolist()
            f = [0.0] * n
            for i in range(n):
                u = row[i] * h[i] * lam
                if u > 0.0:
                    f[i] = u if u < fm[i] else fm[i]
            f[j] = target                         # exact by construction
            return np.array(f), (OK if target == f_d else UNATTAINABLE), 0
        lam = solve_multi(so, self.k_act, ac, j, target, -p[so.rows])
        if lam is None:  # f_d not reachable with the other rows fixed: nearest attainable
            taus, fj, lams = self._optima_curve(ac, j, -p[so.rows])
            # nearest attainable force; ties (a flat stretch) go to the least torque
            i = _nearest(taus, fj - target)
            lam = lams[i]
            if abs(fj[i] - target) > 1e-6:
                # refine between the samples around it (the sample itself was 0.2 N short
                # of the nearest force in a test case), then exactly at that force
                from scipy.optimize import minimize_scalar

                tau_fixed = -p[so.rows]
                r = minimize_scalar(
                    lambda t: abs(self._optimum_at(ac, j, tau_fixed, t)[0] - target),
                    bounds=(taus[max(i - 1, 0)], taus[min(i + 1, len(taus) - 1)]),
                    method="bounded", options={"xatol": 1e-10})
                f_r, lam_r = self._optimum_at(ac, j, tau_fixed, float(r.x))
                # only a real gain (a flat stretch keeps its least torque)
                best = float(fj[i])
                if abs(f_r - target) < abs(best - target) - 1e-6:
                    best, lam = f_r, lam_r
                lam2 = solve_multi(so, self.k_act, ac, j, best, tau_fixed)
                lam = lam2 if lam2 is not None else lam
        f = so.forces(arms, lam)
        return f, (OK if abs(f[j] - f_d) <= 1e-6 else UNATTAINABLE), 0

    def _optima_curve(self, ac, j, tau_fixed, n: int = 401):
        """The static-optimization optima as the actuated torque sweeps its feasible range.

        Returns (torques, f_j, multipliers): the set of forces the target muscle can be
        given at all (the nervous system only ever picks optima), sampled densely.
        """
        lo, hi = self._actuated_range(ac, tau_fixed)
        taus = _grid(lo, hi, n)
        fj, lams = [], []
        for t in taus:
            f, lam = self._optimum_at(ac, j, tau_fixed, t)
            lams.append(lam)
            fj.append(f)
        return taus, np.array(fj), lams

    def _optimum_at(self, ac, j, tau_fixed, t: float) -> tuple[float, np.ndarray]:
        """(f_j, multipliers) of the optimum with the actuated row's torque at ``t``."""
        tc = tau_fixed.copy()
        tc[self.k_act] = t
        lam = _newton(ac, self.so.half_inv_w, self.so.f_max, tc)
        if lam is None:
            lam = np.zeros(ac.shape[0])
        return float(np.clip((ac[:, j] @ lam) * self.so.half_inv_w[j], 0,
                             self.so.f_max[j])), lam

    def _actuated_range(self, ac, tau_c):
        """Attainable muscle torque at the actuated row with the other rows fixed."""
        if self._single:
            af = ac[0] * self.so.f_max
            return float(np.minimum(af, 0).sum()), float(np.maximum(af, 0).sum())
        from scipy.optimize import linprog

        others = [r for r in range(ac.shape[0]) if r != self.k_act]
        bounds = list(zip(np.zeros(len(self.so.f_max)), self.so.f_max))
        out = []
        for sign in (1.0, -1.0):
            res = linprog(sign * ac[self.k_act], A_eq=ac[others], b_eq=tau_c[others],
                          bounds=bounds, method="highs")
            if not res.success:
                from exoapp.errors import InfeasibleTarget
                raise InfeasibleTarget(
                    f"the fixed muscle torques {dict(zip(self.so.joints, tau_c.round(2)))} "
                    "N m cannot be produced at this posture")
            out.append(float(ac[self.k_act] @ res.x))
        return out[0], out[1]

    def _iterative(self, j, f_d, arms, p):
        """Thesis method (reference): see :mod:`exoapp.optimize.iterative`."""
        from exoapp.optimize.iterative import iterative_solve

        return iterative_solve(self, j, f_d, arms, p)

    # -- validation ----------------------------------------------------------------------
    def _validate(self, muscle, force_N, q, qd, qdd):
        try:
            j = self.model.index(muscle)
        except Exception as e:
            raise InputError(str(e).split(": ", 1)[-1]) from None
        try:
            f_d = float(force_N)
        except (TypeError, ValueError):
            raise InputError(f"desired force {force_N!r} is not a number (N)") from None
        if not math.isfinite(f_d):
            raise InputError(f"desired force is {f_d}: must be a finite number (N)")
        q = _vec3(q, "joint angles (rad)")
        qd = _vec3(qd, "joint velocities (rad/s)")
        if qdd is not None:
            _vec3(qdd, "joint accelerations (rad/s^2)")
        self.model.check_posture(q)
        return q, qd, f_d, j


def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    """n points over [lo, hi], plus 0 when inside (the zero-effort torque)."""
    g = np.linspace(lo, hi, n)
    if lo < 0.0 < hi:
        g = np.sort(np.append(g, 0.0))
    return g


def _nearest(taus: np.ndarray, gap: np.ndarray, tol_N: float = 1e-3) -> int:
    """Index of the sample nearest the target force; ties go to the smallest |torque|."""
    err = np.abs(gap)
    ok = np.flatnonzero(err <= err.min() + tol_N)
    return int(ok[np.argmin(np.abs(taus[ok]))])


def _vec3(v, what: str) -> tuple[float, float, float]:
    try:
        a = (float(v[0]), float(v[1]), float(v[2]))
        if len(v) != 3:
            raise ValueError
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{what} must be 3 numbers [hip, knee, ankle], got {v!r}") from None
    for name, x in zip(JOINTS, a):
        if not math.isfinite(x):
            raise InputError(f"{name} {what.split(' (')[0][:-1]} is {x}: must be finite")
    return a
