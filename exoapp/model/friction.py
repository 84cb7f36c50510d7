"""Cylinder seal friction (thesis Sec. 4.4 and 5.4, Eq. 12) behind one small interface.

``friction_force(model, velocity_m_s, applied_force_N, state, dt_s) -> (force_N, state)``

* ``velocity_m_s`` rod velocity (+ = extending); ``applied_force_N`` the sum of all
  *non-friction* forces on the rod's degree of freedom, expressed along the rod (+ = extend):
  pneumatic piston force, end stops, and the leg's load reflected through the linkage
  (knee generalized force / B). ``force_N`` is the friction force *on the rod* (+ = extend,
  so it opposes motion): ``F_actual = F + F_friction`` (Eq. 5).
* ``state`` is a :class:`FrictionState` (start from :data:`REST`); the function is pure and
  returns the new state.

Models
------
:class:`KarnoppFriction` -- the thesis' Eq. 12 made simulator-friendly (Karnopp 1985):
inside a small velocity band ``|v| < velocity_threshold_m_s`` the rod is *stuck* and
friction cancels the applied force up to the breakaway force ``stiction_N``; beyond it the
rod breaks away (friction saturates at ``stiction_N``); outside the band friction is
viscous ``-Cv v`` (plus an optional Coulomb level ``coulomb_N``, 0 in the thesis).

:class:`LuGreFriction` -- the smooth option (Canudas de Wit et al., 1995). Chosen over a
memoryless Stribeck+viscous curve because a smooth memoryless curve cannot hold a rod still
under a load below breakaway (it creeps at ``v ~ eps atanh(F/Fs)``), whereas LuGre's bristle
state gives true sticking (a sub-millimetre elastic pre-sliding displacement), Stribeck
drop, viscous slope, hysteresis, and reproduces dither-induced breakaway. It needs no
switching logic, so gradient-based observers/controllers can use it. The bristle state is
advanced exactly (exponential update at constant velocity), stable at any ``dt``.

How a simulator must use it (see :func:`friction_step`, which does exactly this)
------------------------------------------------------------------------------
Per substep of length dt, with effective moving mass m::

    f, state = friction_force(model, v, applied, state, dt)
    if state.stuck:            # Karnopp only: hold the rod
        v = 0.0                # (f == -applied, so the net force is zero)
    else:
        v_new = v + (applied + f) / m * dt       # semi-implicit Euler
        if v_new * v < 0 and |applied| <= Fs:    # Karnopp: velocity crossed zero
            v_new, f, state = 0.0, -applied, stuck
        v = v_new
    x += v * dt

The zero-crossing check matters when ``|applied| / m * dt`` exceeds the velocity band
(light rod, no leg attached); with the leg attached the reflected inertia is large and the
band alone catches the stop. With that, the rod stays still until ``|applied| > Fs``.
Dither (a small sinusoid added to the force reference, Sec. 5.4) breaks stiction because
the *peak* applied force, not its mean, is compared with Fs: the rod breaks away once
``|mean| + amplitude > Fs``, and, once moving, the viscous law takes over, so the user can
start the motion at a lower mean force.

For LuGre: keep ``sqrt(sigma0 / m) dt <~ 0.2`` and choose ``sigma1 ~ 2 sqrt(sigma0 m)``
with m the *effective* mass (rod + leg inertia reflected through the linkage, I / B^2),
else the pre-sliding spring rings. A load applied as a sudden *step* between Fc and Fs can
break a light rod free (the transient overshoots the Stribeck velocity); a ramped load
below Fs is held with a sub-millimetre pre-sliding displacement.

Units: N, m, m/s, N s/m, N/m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

from exoapp.model.pneumatics import _check, _check_fail

__all__ = ["FrictionState", "REST", "KarnoppFriction", "LuGreFriction", "FrictionModel",
           "FRICTION_MODELS", "friction_force", "friction_step"]


@dataclass(frozen=True, slots=True)
class FrictionState:
    """Friction memory. ``stuck``: the rod must be held still this step (Karnopp; LuGre
    never sets it). ``z_m``: LuGre bristle deflection (m; 0 for Karnopp)."""

    stuck: bool = True
    z_m: float = 0.0


#: Initial state: at rest, no bristle deflection.
REST = FrictionState()
_STUCK = FrictionState(True, 0.0)
_SLIP = FrictionState(False, 0.0)


@dataclass(frozen=True)
class KarnoppFriction:
    """Thesis Eq. 12: stiction at rest, viscous when moving (Karnopp band implementation).

    ``stiction_N`` breakaway force Fs (> 0); ``viscous_N_s_m`` Cv (>= 0);
    ``coulomb_N`` kinetic Coulomb level Fc (0 <= Fc <= Fs; the thesis uses 0);
    ``velocity_threshold_m_s`` half-width of the stick band (> 0).
    """

    stiction_N: float
    viscous_N_s_m: float
    coulomb_N: float = 0.0
    velocity_threshold_m_s: float = 1e-3
    kind = "karnopp"

    def __post_init__(self) -> None:
        fs = _check("stiction_N", self.stiction_N)
        cv = _check("viscous_N_s_m", self.viscous_N_s_m, allow_zero=True)
        fc = _check("coulomb_N", self.coulomb_N, allow_zero=True)
        if fc > fs:
            _check_fail("coulomb_N", fc, f"must not exceed stiction_N = {fs!r}")
        vt = _check("velocity_threshold_m_s", self.velocity_threshold_m_s)
        for k, v in (("stiction_N", fs), ("viscous_N_s_m", cv), ("coulomb_N", fc),
                     ("velocity_threshold_m_s", vt)):
            object.__setattr__(self, k, v)


@dataclass(frozen=True)
class LuGreFriction:
    """LuGre bristle model (smooth stiction + Stribeck + viscous).

    ``stiction_N`` Fs, ``coulomb_N`` Fc (0 <= Fc <= Fs), ``viscous_N_s_m`` sigma2,
    ``stribeck_velocity_m_s`` vs (> 0), ``bristle_stiffness_N_m`` sigma0 (> 0),
    ``bristle_damping_N_s_m`` sigma1 (>= 0; ~2 sqrt(sigma0 m) for a well-damped stick).
    Steady sliding: ``F = -(g(v) sign(v) + sigma2 v)``, ``g = Fc + (Fs - Fc) exp(-(v/vs)^2)``.
    """

    stiction_N: float
    coulomb_N: float
    viscous_N_s_m: float
    stribeck_velocity_m_s: float = 0.01
    bristle_stiffness_N_m: float = 1.0e5
    bristle_damping_N_s_m: float = 300.0
    kind = "lugre"

    def __post_init__(self) -> None:
        fs = _check("stiction_N", self.stiction_N)
        fc = _check("coulomb_N", self.coulomb_N, allow_zero=True)
        if fc > fs:
            _check_fail("coulomb_N", fc, f"must not exceed stiction_N = {fs!r}")
        vals = {"stiction_N": fs, "coulomb_N": fc,
                "viscous_N_s_m": _check("viscous_N_s_m", self.viscous_N_s_m, allow_zero=True),
                "stribeck_velocity_m_s": _check("stribeck_velocity_m_s",
                                                self.stribeck_velocity_m_s),
                "bristle_stiffness_N_m": _check("bristle_stiffness_N_m",
                                                self.bristle_stiffness_N_m),
                "bristle_damping_N_s_m": _check("bristle_damping_N_s_m",
                                                self.bristle_damping_N_s_m, allow_zero=True)}
        for k, v in vals.items():
            object.__setattr__(self, k, v)


FrictionModel = Union[KarnoppFriction, LuGreFriction]
#: TOML ``friction.model`` value -> class.
FRICTION_MODELS = {"karnopp": KarnoppFriction, "lugre": LuGreFriction}


def friction_force(model: FrictionModel, velocity_m_s: float, applied_force_N: float,
                   state: FrictionState = REST,
                   dt_s: float = 0.0) -> tuple[float, FrictionState]:
    """Friction force on the rod (N, + = extend) and the new state; see the module doc.

    ``dt_s`` advances LuGre's bristle state (0 = evaluate without advancing); Karnopp
    ignores it and ``state``. LuGre ignores ``applied_force_N``.
    """
    v = velocity_m_s
    if type(model) is KarnoppFriction:
        if -model.velocity_threshold_m_s < v < model.velocity_threshold_m_s:
            fs = model.stiction_N
            if -fs <= applied_force_N <= fs:
                return -applied_force_N, _STUCK
            return (-fs if applied_force_N > 0.0 else fs), _SLIP
        f = model.viscous_N_s_m * v + (model.coulomb_N if v > 0.0 else -model.coulomb_N)
        return -f, _SLIP
    if type(model) is LuGreFriction:
        s0 = model.bristle_stiffness_N_m
        z = state.z_m
        if v == 0.0:
            z_new, zdot = z, 0.0
        else:
            r = v / model.stribeck_velocity_m_s
            g = model.coulomb_N + (model.stiction_N - model.coulomb_N) * math.exp(-r * r)
            a = s0 * abs(v) / g              # bristle relaxation rate, 1/s
            if dt_s > 0.0:
                z_ss = v / a                 # = g sign(v) / sigma0
                z_new = z_ss + (z - z_ss) * math.exp(-a * dt_s)
                zdot = (z_new - z) / dt_s
            else:
                z_new, zdot = z, v - a * z
        f = s0 * z_new + model.bristle_damping_N_s_m * zdot + model.viscous_N_s_m * v
        return -f, FrictionState(False, z_new)
    raise TypeError(f"not a friction model: {model!r}")


def friction_step(model: FrictionModel, x_m: float, v_m_s: float, applied_force_N: float,
                  mass_kg: float, dt_s: float,
                  state: FrictionState = REST) -> tuple[float, float, float, FrictionState]:
    """One semi-implicit Euler step of a mass on the friction model (reference usage).

    Returns ``(x, v, friction_force_N, state)`` after ``dt_s``. Implements the stick rules
    of the module doc (hold when stuck; stick at a zero crossing of the velocity when the
    applied force is below breakaway).
    """
    f, st = friction_force(model, v_m_s, applied_force_N, state, dt_s)
    if st.stuck:
        return x_m, 0.0, f, st
    v_new = v_m_s + (applied_force_N + f) / mass_kg * dt_s
    if (type(model) is KarnoppFriction and v_new * v_m_s < 0.0
            and abs(applied_force_N) <= model.stiction_N):
        return x_m, 0.0, -applied_force_N, _STUCK
    return x_m + v_new * dt_s, v_new, f, st
