"""Static optimization (thesis Ch. 6, Eq. 15-16): how the nervous system shares torques.

    minimize   sum_i (c_i f_i)^2,   c_i = 1 / PCSA_i = sigma / f_max_i
    subject to A_c(q) f = tau_c      (the rows of the constrained joints)
               0 <= f_i <= f_max_i

Two solvers give the same optimum:

* ``method="qp"``: the QP through :mod:`qpsolvers` (``piqp`` by default, any installed
  qpsolvers backend by name). Variables are scaled to ``x_i = f_i / f_max_i`` so the
  Hessian is the identity and the solver's tolerances mean the same for every muscle.
* ``method="dual"``: the structure of the problem. Stationarity gives
  ``f_i(lam) = clip((A_c^T lam)_i / (2 w_i), 0, f_max_i)`` with ``w_i = c_i^2``: the optimum
  is a clipped linear function of the joint multipliers ``lam`` (one per constrained joint).
  ``A_c f(lam) = tau_c`` is then a monotone piecewise-linear system: exact breakpoint search
  for one joint, a semismooth Newton iteration on a k x k linear system for several. This is
  what makes per-tick solves cheap (see :mod:`exoapp.optimize.inverse`).

A torque outside what the muscles can produce raises :class:`InfeasibleTarget` stating the
attainable range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exoapp.errors import InfeasibleTarget, InputError, SolverError
from exoapp.model.muscles import JOINT_INDEX, JOINTS, MuscleModel

DEFAULT_SOLVER = "piqp"


def parse_joints(joints) -> tuple[str, ...]:
    """Validate a set of constrained joints, returned in hip-knee-ankle order."""
    if isinstance(joints, str):
        joints = [j.strip() for j in joints.split(",") if j.strip()]
    joints = list(joints)
    js = set(joints)
    if len(js) != len(joints):
        raise InputError(f"constrained joints {joints!r}: a joint is named twice")
    bad = js - set(JOINTS)
    if bad or not js:
        raise InputError(f"constrained joints {sorted(joints)!r}: each must be one of "
                         f"{', '.join(JOINTS)} (at least one)")
    return tuple(j for j in JOINTS if j in js)


@dataclass(frozen=True)
class StaticSolution:
    forces_N: np.ndarray          # (n_muscles,)
    multipliers: np.ndarray       # (k,) joint multipliers lam of the dual form
    torque_Nm: np.ndarray         # (3,) A(q) f at all three joints
    method: str


class StaticOptimizer:
    """Static optimization for one model and one set of constrained joints."""

    def __init__(self, model: MuscleModel, constrained_joints=("knee",),
                 solver: str = DEFAULT_SOLVER):
        self.model = model
        self.joints = parse_joints(constrained_joints)
        self.rows = np.array([JOINT_INDEX[j] for j in self.joints])
        self.f_max = model.f_max
        self.c = model.specific_tension_N_per_cm2 / self.f_max
        self.w = self.c ** 2
        self.half_inv_w = 0.5 / self.w
        self.solver = solver

    # -- capacity ------------------------------------------------------------------------
    def capacity(self, q, arms: np.ndarray | None = None) -> np.ndarray:
        """Per-joint (min, max) muscle torque at posture q, shape (3, 2), N m.

        Each joint on its own (the other joints free); with several constrained joints the
        attainable set is the polytope ``A_c [0, f_max]``, inside this box.
        """
        a = self.model.moment_arms(q) if arms is None else arms
        af = a * self.f_max
        return np.stack([np.minimum(af, 0).sum(1), np.maximum(af, 0).sum(1)], axis=1)

    def _check_capacity(self, arms: np.ndarray, tau_c: np.ndarray) -> None:
        cap = self.capacity(None, arms)
        for r, j, t in zip(self.rows, self.joints, tau_c):
            lo, hi = cap[r]
            if not lo - 1e-9 <= t <= hi + 1e-9:
                raise InfeasibleTarget(
                    f"{j} muscle torque {t:.2f} N m is outside the muscles' capacity "
                    f"[{lo:.2f}, {hi:.2f}] N m at this posture", attainable=(lo, hi))

    # -- solve ---------------------------------------------------------------------------
    def solve(self, q, tau_muscle, method: str = "dual") -> StaticSolution:
        """Muscle forces for a muscle torque (3-vector, only constrained rows are used)."""
        tau = np.asarray(tau_muscle, dtype=float).reshape(3)
        if not np.all(np.isfinite(tau)):
            raise InputError(f"muscle torque {tau.tolist()} must be finite (N m)")
        arms = self.model.moment_arms(q)
        tau_c = tau[self.rows]
        self._check_capacity(arms, tau_c)
        if method == "qp":
            f, lam = self._solve_qp(arms, tau_c)
        elif method == "dual":
            f, lam = self.solve_dual(arms, tau_c)
        else:
            raise InputError(f"static optimization method '{method}': use 'qp' or 'dual'")
        return StaticSolution(f, lam, arms @ f, method)

    def forces(self, arms: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """f(lam) = clip(A_c^T lam / (2 w), 0, f_max): the optimum for multipliers lam."""
        return np.clip((arms[self.rows].T @ lam) * self.half_inv_w, 0.0, self.f_max)

    def solve_dual(self, arms: np.ndarray, tau_c: np.ndarray):
        ac = arms[self.rows]
        if len(self.rows) == 1:
            lam = np.array([_solve_1d(ac[0], self.half_inv_w, self.f_max, float(tau_c[0]))])
            return self.forces(arms, lam), lam
        lam = _newton(ac, self.half_inv_w, self.f_max, tau_c)
        if lam is None:  # degenerate geometry: fall back to the QP, never a wrong number
            return self._solve_qp(arms, tau_c)
        return self.forces(arms, lam), lam

    def _solve_qp(self, arms: np.ndarray, tau_c: np.ndarray):
        import qpsolvers

        n = len(self.f_max)
        sig = self.model.specific_tension_N_per_cm2
        ac = arms[self.rows] * self.f_max            # constraint on x = f / f_max
        # keep only muscles that span a constrained joint; the others are 0 at the optimum
        used = np.any(ac != 0.0, axis=0)
        x = np.zeros(n)
        if used.any():
            m = int(used.sum())
            try:
                sol = qpsolvers.solve_qp(
                    P=np.eye(m) * 2.0 * sig * sig, q=np.zeros(m), A=ac[:, used], b=tau_c,
                    lb=np.zeros(m), ub=np.ones(m), solver=self.solver,
                    **_tolerances(self.solver))
            except Exception as e:  # vendor errors -> typed
                raise SolverError(f"QP solver '{self.solver}' failed: {e}") from e
            if sol is None:
                raise InfeasibleTarget(
                    f"no muscle forces produce {dict(zip(self.joints, tau_c.round(3)))} N m "
                    "at this posture (joint torques jointly infeasible)")
            x[used] = np.clip(sol, 0.0, 1.0)
        f = x * self.f_max
        # recover the joint multipliers from the interior muscles (least squares)
        inner = (f > 1e-6 * self.f_max) & (f < (1 - 1e-6) * self.f_max)
        if inner.any():
            lam = np.linalg.lstsq(arms[self.rows][:, inner].T,
                                  2 * self.w[inner] * f[inner], rcond=None)[0]
        else:
            lam = np.zeros(len(self.rows))
        return f, lam


def _tolerances(solver: str) -> dict:
    if solver == "piqp":
        return {"eps_abs": 1e-10, "eps_rel": 1e-10}
    return {}


def _solve_1d(a: np.ndarray, h: np.ndarray, fmax: np.ndarray, tau: float) -> float:
    """Exact root of g(lam) = sum_i a_i clip(a_i h_i lam, 0, fmax_i) = tau (monotone)."""
    if tau == 0.0:
        return 0.0
    s = 1.0 if tau > 0 else -1.0
    # only muscles whose arm has the sign of tau engage for lam of that sign
    mask = a * s > 0
    if not mask.any():
        raise InfeasibleTarget(f"no muscle produces a torque of sign {s:+.0f}",
                               attainable=(0.0, 0.0))
    a, h, fmax = a[mask], h[mask], fmax[mask]
    slope = a * a * h                # d torque / d lam while unsaturated (> 0)
    sat = fmax / (np.abs(a) * h)     # |lam| at which each muscle saturates
    order = np.argsort(sat)
    t_acc, k_acc = 0.0, float(slope.sum())
    prev = 0.0
    target = abs(tau)
    for i in order:
        seg_end = sat[i]
        t_end = t_acc + k_acc * (seg_end - prev)
        if t_end >= target - 1e-12:
            return s * (prev + (target - t_acc) / k_acc)
        t_acc, prev = t_end, seg_end
        k_acc -= slope[i]
        if k_acc <= 1e-300:
            break
    return s * prev  # saturated (capacity checked by the caller)


def so_single_joint(arms: list[float], h: list[float], fmax: list[float],
                    tau: float) -> list[float]:
    """Exact static optimum for one constrained joint (plain Python).

    minimize sum (f_i / (2 h_i))... i.e. sum w_i f_i^2 with ``h_i = 1 / (2 w_i)``, subject
    to ``sum arms_i f_i = tau`` and ``0 <= f_i <= fmax_i``: ``f_i = clip(arms_i h_i lam, 0,
    fmax_i)`` with the multiplier found by a breakpoint search. ``tau`` beyond capacity
    saturates every engaged muscle.
    """
    lam = single_joint_multiplier(arms, h, fmax, tau)
    f = [0.0] * len(arms)
    if lam == 0.0:
        return f
    for i, a in enumerate(arms):
        if a * lam > 0.0:
            u = a * h[i] * lam
            f[i] = u if u < fmax[i] else fmax[i]
    return f


def single_joint_multiplier(arms, h, fmax, tau: float) -> float:
    """The multiplier ``lam`` of :func:`so_single_joint` (``f_i = clip(arms_i h_i lam, 0,
    fmax_i)``): a breakpoint search over the muscles' saturation points, in plain Python
    for a per-tick caller (the virtual subject's nervous system). 0 for no torque or no
    muscle that can give it."""
    if tau == 0.0:
        return 0.0
    s = 1.0 if tau > 0.0 else -1.0
    items = []
    slope = 0.0
    for a, hi, fm in zip(arms, h, fmax):
        if a * s > 0.0:
            k = a * a * hi
            slope += k
            items.append((fm / (a * s * hi), k))
    if not items:
        return 0.0
    if len(items) > 1:
        items.sort()
    target = tau * s
    t_acc = prev = 0.0
    for sat, k in items:
        t_end = t_acc + slope * (sat - prev)
        if t_end >= target:
            return s * (prev + (target - t_acc) / slope)
        t_acc, prev = t_end, sat
        slope -= k
        if slope <= 1e-300:
            break
    return s * prev         # beyond capacity: every engaged muscle saturates


def _newton(ac: np.ndarray, h: np.ndarray, fmax: np.ndarray, tau_c: np.ndarray,
            lam0: np.ndarray | None = None, maxiter: int = 60) -> np.ndarray | None:
    """Semismooth Newton on A_c f(lam) = tau_c with a merit-function line search."""
    k = ac.shape[0]
    lam = np.zeros(k) if lam0 is None else lam0.copy()
    scale = max(1.0, float(np.abs(tau_c).max()))

    def resid(multipliers):
        f = np.clip((ac.T @ multipliers) * h, 0.0, fmax)
        return ac @ f - tau_c

    r = resid(lam)
    for _ in range(maxiter):
        nr = float(np.abs(r).max())
        if nr <= 1e-10 * scale:
            return lam
        u = (ac.T @ lam) * h
        active = (u > 0) & (u < fmax)
        if not active.any():
            active = np.ones_like(active)  # restart direction from all muscles
        j = (ac[:, active] * h[active]) @ ac[:, active].T
        try:
            step = np.linalg.solve(j + 1e-12 * np.eye(k) * np.trace(j), r)
        except np.linalg.LinAlgError:
            return None
        t = 1.0
        for _ in range(30):
            cand = lam - t * step
            rc = resid(cand)
            if float(np.abs(rc).max()) < nr * (1 - 1e-4 * t) or t < 1e-6:
                break
            t *= 0.5
        lam, r = cand, rc
    return lam if float(np.abs(r).max()) <= 1e-7 * scale else None


def isclose_forces(a: np.ndarray, b: np.ndarray, tol_N: float = 0.1) -> bool:
    return bool(np.all(np.abs(a - b) <= tol_N)) and math.isfinite(float(np.sum(a)))
