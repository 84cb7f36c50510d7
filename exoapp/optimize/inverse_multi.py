"""The exact inverse with several constrained joints (used by :mod:`exoapp.optimize.inverse`).

With k constrained joints the target force fixes one linear equation on the multipliers,
``a_j . lam = 2 w_j f_d``; the other non-actuated rows ``A_r f(lam) = tau_r`` are then a
piecewise-linear system in the remaining k - 1 directions: solved exactly by a breakpoint
search when k = 2 (among several roots the least actuated-joint effort wins) and by
semismooth Newton with a backtracking line search otherwise. No QP.
"""

from __future__ import annotations

import numpy as np

from exoapp.optimize.static_opt import StaticOptimizer

__all__ = ["solve_multi"]


def solve_multi(so: StaticOptimizer, k_act: int, ac, j, target, tau_fixed):
    """Solve [A_r f(lam) = tau_r (r != act); a_j.lam = 2 w_j target] for lam.

    ``so`` the static optimizer (weights, f_max), ``k_act`` the actuated row of ``ac`` (the
    constrained rows of the moment arms), ``j`` the target muscle, ``tau_fixed`` the muscle
    torques of the constrained rows (only the non-actuated ones are used). None if no
    multiplier puts ``target`` into the muscle with the other rows fixed.
    """
    k = ac.shape[0]
    others = [r for r in range(k) if r != k_act]
    a_j = ac[:, j]
    if not np.any(a_j):
        return None
    c = 2.0 * so.w[j] * target
    h, fmax = so.half_inv_w, so.f_max
    # eliminate the linear equation: lam = lam0 + N mu, a_j . N = 0
    lam0 = a_j * c / float(a_j @ a_j)
    _, _, vt = np.linalg.svd(a_j.reshape(1, -1))
    n = vt[1:].T                                     # (k, k-1)
    # in mu, the rows `others` form a system of the same shape as static opt
    acn = ac[others]
    t_r = tau_fixed[others]

    def resid(mu):
        f = np.clip((ac.T @ (lam0 + n @ mu)) * h, 0.0, fmax)
        return acn @ f - t_r

    if k == 2:
        roots = _pl_root_1d(ac, n[:, 0], lam0, h, fmax, acn[0], float(t_r[0]))
        if not roots:
            return None
        # several optima can put f_d in the muscle: take the least actuated-joint effort
        lams = [lam0 + n[:, 0] * mu for mu in roots]
        row = ac[k_act]
        return min(lams, key=lambda lam: abs(float(row @ np.clip((ac.T @ lam) * h, 0, fmax))))
    mu = np.zeros(k - 1)
    r = resid(mu)
    scale = max(1.0, float(np.abs(t_r).max()))
    for _ in range(80):
        nr = float(np.abs(r).max())
        if nr <= 1e-9 * scale:
            return lam0 + n @ mu
        u = (ac.T @ (lam0 + n @ mu)) * h
        act = (u > 0) & (u < fmax)
        jac = (acn[:, act] * h[act]) @ (ac[:, act].T @ n)
        try:
            step = np.linalg.lstsq(jac, r, rcond=None)[0]
        except np.linalg.LinAlgError:
            return None
        if not np.any(step):
            return None
        t = 1.0
        for _ in range(40):
            cand = mu - t * step
            rc = resid(cand)
            if float(np.abs(rc).max()) < nr * (1 - 1e-4 * t):
                break
            t *= 0.5
        else:
            return None
        mu, r = cand, rc
    return None


def _pl_root_1d(ac, n, lam0, h, fmax, row, target) -> list[float]:
    """Exact root in mu of  row . clip(h * (ac^T (lam0 + n mu)), 0, fmax) = target.

    The left side is piecewise linear in mu with breakpoints where a muscle starts or stops
    saturating; evaluate it at every breakpoint, find every bracket with a sign change and
    interpolate linearly inside it (plus the breakpoints that hit the target): exact, no
    iteration. Returns all roots.
    """
    base = (ac.T @ lam0) * h
    slope = (ac.T @ n) * h
    moving = np.abs(slope) > 1e-12 * max(float(np.abs(slope).max()), 1e-300)
    slope = np.where(moving, slope, 0.0)
    bps = np.concatenate([-base[moving] / slope[moving],
                          (fmax[moving] - base[moving]) / slope[moving]])
    if bps.size == 0:
        return []
    bps = np.unique(bps)
    pad = 1.0 + float(np.abs(bps).max())
    mus = np.concatenate([[bps[0] - pad], bps, [bps[-1] + pad]])
    f = np.clip(base[None, :] + mus[:, None] * slope[None, :], 0.0, fmax)
    g = f @ row - target
    tol = 1e-9 * max(1.0, abs(target))
    roots = [float(m) for m in mus[np.abs(g) <= tol]]
    for i in np.flatnonzero((np.sign(g[:-1]) * np.sign(g[1:])) < 0):
        roots.append(float(mus[i] - g[i] * (mus[i + 1] - mus[i]) / (g[i + 1] - g[i])))
    return roots
