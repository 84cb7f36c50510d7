"""Plain-Python helpers of the nervous system's knee-only path (:mod:`exoapp.sim.nervous`).

:func:`so_single_joint` (owned by :mod:`exoapp.optimize.static_opt`) is the exact static
optimum for one constrained joint by a breakpoint search: the reference of the copy inlined
in ``NervousSystem._update_knee`` (tested against the static optimizer's QP), also used by
the ground-truth read-outs of :mod:`exoapp.sim.truth`. :func:`compile_arm` turns a moment arm of
:mod:`exoapp.model.muscles` into a plain closure with its form resolved once. Both are
re-exported by :mod:`exoapp.sim.nervous`.
"""

from __future__ import annotations

import math

from exoapp.model.muscles import MomentArm
from exoapp.optimize.static_opt import so_single_joint

__all__ = ["so_single_joint", "compile_arm"]


def compile_arm(arm: MomentArm):
    """A plain closure equal to ``arm(theta)`` (the forms of :mod:`exoapp.model.muscles`)."""
    p = arm.params
    if arm.form == "poly":
        if len(p) == 3:
            c0, c1, c2 = p
            return lambda t: c0 + t * (c1 + t * c2)
        rev = tuple(reversed(p))

        def poly(t, rev=rev):
            acc = 0.0
            for c in rev:
                acc = acc * t + c
            return acc
        return poly
    if arm.form == "const":
        v = p[0]
        return lambda t: v
    if arm.form == "expsin":
        a, b, c = p
        return lambda t, e=math.exp, s=math.sin: a * e(b * t * t) * s(-t) + c
    a, sh, c = p
    return lambda t: a * (t + sh) + c
