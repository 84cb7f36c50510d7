"""The thesis' iterative inverse (Ch. 7), kept as the reference for the exact method.

Guess the actuator torque, solve the static-optimization QP (qpsolvers, piqp), compare the
target muscle's force with the desired one, adjust, repeat: Brent's method on the actuated
joint's muscle torque over its feasible range (one QP per evaluation). With one constrained
joint f_j(tau) is monotone; with several it need not be, so the range is scanned first and
every bracket refined; among several solutions the least actuated-joint torque wins (the
exact method's rule). ``self`` below is the :class:`~exoapp.optimize.inverse.InverseSolver`.
"""

from __future__ import annotations

import numpy as np

from exoapp.optimize.inverse import OK, UNATTAINABLE, _grid, _nearest


def iterative_solve(self, j, f_d, arms, p):
    """Thesis method: adjust the actuator torque, one QP per step (Brent's method)."""
    from scipy.optimize import brentq

    so = self.so
    rows = so.rows
    tau_c = -p[rows]
    count = [0]
    cap = self._actuated_range(arms[rows], tau_c)

    def qp_at(tau_m_act):
        t = tau_c.copy()
        t[self.k_act] = tau_m_act
        count[0] += 1
        return so._solve_qp(arms, t)[0]

    # bracket the actuated row's muscle torque by its capacity (shrunk a hair so the QP
    # stays feasible), evaluate both ends
    span = cap[1] - cap[0]
    lo, hi = cap[0] + 1e-9 * span, cap[1] - 1e-9 * span
    f_lo, f_hi = qp_at(lo), qp_at(hi)
    g_lo, g_hi = f_lo[j], f_hi[j]
    fmin, fmax_ = min(g_lo, g_hi), max(g_lo, g_hi)
    target = min(max(f_d, fmin), fmax_)
    status = OK if abs(target - f_d) <= 1e-3 else UNATTAINABLE
    if not self._single:
        return _scan(self, j, f_d, lo, hi, qp_at, count)
    if abs(g_hi - g_lo) < 1e-12:  # the target does not respond: least-effort torque
        return qp_at(min(max(0.0, lo), hi)), status, count[0]
    increasing = g_hi > g_lo
    # at a flat end (f = 0 or f_max over an interval), find the boundary by bisection
    if target <= fmin + 1e-9 or target >= fmax_ - 1e-9:
        a, b = lo, hi
        for _ in range(60):
            mid = 0.5 * (a + b)
            fm = qp_at(mid)[j]
            inside = (fm <= target + 1e-6) if target <= fmin + 1e-9 else \
                (fm >= target - 1e-6)
            # move toward the side where f leaves the flat region
            if inside == increasing ^ (target >= fmax_ - 1e-9):
                a = mid
            else:
                b = mid
            if b - a < 1e-7:
                break
        tm = a if (increasing ^ (target >= fmax_ - 1e-9)) else b
        return qp_at(tm), status, count[0]
    tau_m = brentq(lambda t: qp_at(t)[j] - target, lo, hi, xtol=1e-9, rtol=1e-12,
                   maxiter=200)
    return qp_at(tau_m), status, count[0]


def _scan(self, j, f_d, lo, hi, qp_at, count, n: int = 41):
    """Several constrained joints: f_j(tau) need not be monotone, so scan then refine."""
    from scipy.optimize import brentq

    taus = _grid(lo, hi, n)
    fs = [qp_at(t) for t in taus]
    g = np.array([f[j] for f in fs]) - f_d
    cands = [t for t, gi in zip(taus, g) if abs(gi) <= 1e-9]
    for i in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        cands.append(brentq(lambda t: qp_at(t)[j] - f_d, taus[i], taus[i + 1],
                            xtol=1e-10, rtol=1e-13, maxiter=200))
    if cands:
        best = min(cands, key=abs)
        return qp_at(best), OK, count[0]
    # unattainable: the nearest force, refined between the grid point's neighbours (the
    # grid point itself was 1.8 N short of the exact method's nearest force)
    from scipy.optimize import minimize_scalar

    i = _nearest(taus, g)
    r = minimize_scalar(lambda t: abs(qp_at(t)[j] - f_d),
                        bounds=(taus[max(i - 1, 0)], taus[min(i + 1, len(taus) - 1)]),
                        method="bounded", options={"xatol": 1e-9})
    f = qp_at(float(r.x))
    # only a real gain (a flat stretch keeps its least torque)
    return (f if abs(f[j] - f_d) < abs(g[i]) - 1e-6 else fs[i]), UNATTAINABLE, count[0]

