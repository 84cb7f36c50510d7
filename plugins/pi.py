"""``pi``: the thesis' PI force controller (Fig. 6) with the two-valve split.

Effort ``u = Kp e + Ki integral(e)`` (V) on the force error ``e = F_ref' - F`` (N), where the
effective reference ``F_ref'`` is the requested force plus two options of Sec. 5.4:

* dither: ``+ A sin(2 pi f t)`` (amplitude ``dither_amplitude_N``, frequency
  ``dither_frequency_Hz``) keeps the rod from sticking; with ``dither_fade_speed_m_s`` > 0
  the amplitude fades linearly to zero as the rod speed reaches that value (a moving rod
  does not stick, and a person attached feels every newton of dither);
* viscous-friction compensation: ``+ C_v * rod velocity`` (``viscous_coefficient_N_s_m``);
  the load sees the piston force minus ``C_v xdot``, so the piston must add it.

Two-valve split around the 5 V closed centre: ``valve_a = 5 + u``, ``valve_b = 5 - u``
(positive effort charges A and vents B: the force rises; negative the reverse), each
clipped to 0-10 V. Output limit: ``|u| <= effort_limit_V``. Anti-windup by conditional
integration: the integrator does not integrate while the output is saturated in the
direction the error pushes, and its own contribution is clamped to the output limit.

The gains must satisfy the root-locus condition of Sec. 5.2.1, ``0 < Ki/Kp < 1/tau`` for the
lag ``plant_tau_s`` behind the force integrator - the valves' spool lag (not the thesis'
apparent 0.1 s, which is the chamber filling, i.e. the integrator itself:
:mod:`exoapp.control.plant`) - checked at construction
(:func:`exoapp.control.stability.check_gains`; ConfigError otherwise), as
``exoapp control stability --device`` checks them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exoapp.control.controller import Controller, ControllerInput
from exoapp.control.plant import plant_estimate, resolve_device
from exoapp.control.stability import check_gains
from exoapp.errors import ConfigError
from exoapp.io.channels import Command

__all__ = ["PIParams", "PIController", "PIState"]


#: the largest dither amplitude, as a fraction of the device's force limit: a session's
#: own dither, a quarter of the stiction it calibrated (at most the force limit), passes
DITHER_MAX_FRACTION = 0.25


@dataclass(frozen=True)
class PIParams:
    """Parameters of :class:`PIController` (units in the names).

    kp_V_N: proportional gain, V of effort per N of error (None: ``crossover_rad_s / k``
        with ``k`` the device's force-rate gain, :func:`exoapp.control.plant.plant_estimate`).
    ki_V_Ns: integral gain, V per (N s) (None: ``ki_kp_ratio * Kp``).
    ki_kp_ratio: Ki/Kp used when ``ki_V_Ns`` is None (1/s; thesis 7.5).
    crossover_rad_s: loop crossover used when ``kp_V_N`` is None (rad/s).
    device: device file or shipped name the automatic gains are computed for (None =
        the default device).
    effort_limit_V: output limit on |effort| around the 5 V centre (V, (0, 5]).
    dither_amplitude_N: dither added to the reference (N, >= 0; 0 = off; at most 0.25 x the
        device's force limit).
    dither_frequency_Hz: dither frequency (Hz, > 0).
    dither_fade_speed_m_s: rod speed at which the dither has faded to zero (m/s, >= 0; 0 =
        constant amplitude).
    viscous_coefficient_N_s_m: C_v of the viscous compensation (N s/m, >= 0; 0 = off).
    plant_tau_s: the lag behind the force integrator for the stability check (s, > 0;
        None: the device's spool lag, :attr:`PlantEstimate.design_tau_s`).
    """

    kp_V_N: float | None = None
    ki_V_Ns: float | None = None
    ki_kp_ratio: float = 7.5
    crossover_rad_s: float = 30.0
    device: str | None = None
    effort_limit_V: float = 5.0
    dither_amplitude_N: float = 0.0
    dither_frequency_Hz: float = 20.0
    dither_fade_speed_m_s: float = 0.0
    viscous_coefficient_N_s_m: float = 0.0
    plant_tau_s: float | None = None

    def __post_init__(self) -> None:
        for key in ("ki_kp_ratio", "crossover_rad_s"):     # used before the checks below
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise ConfigError(f"must be a number > 0, got {v!r}", key=key, value=v)
        for key in ("kp_V_N", "ki_V_Ns", "plant_tau_s"):  # None = automatic
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"must be a number (or left out), got {v!r}", key=key,
                                  value=v)
        if self.kp_V_N is None or self.ki_V_Ns is None or self.plant_tau_s is None:
            est = plant_estimate(self.device)
            if self.kp_V_N is None:
                object.__setattr__(self, "kp_V_N", self.crossover_rad_s / est.gain_N_Vs)
            if self.ki_V_Ns is None:
                object.__setattr__(self, "ki_V_Ns", self.ki_kp_ratio * self.kp_V_N)
            if self.plant_tau_s is None:
                object.__setattr__(self, "plant_tau_s", est.design_tau_s)
        for key in ("kp_V_N", "ki_V_Ns", "effort_limit_V", "dither_amplitude_N",
                    "dither_frequency_Hz", "dither_fade_speed_m_s", "viscous_coefficient_N_s_m",
                    "plant_tau_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"must be a finite number, got {v!r}", key=key, value=v)
            object.__setattr__(self, key, float(v))
        if not 0.0 < self.effort_limit_V <= 5.0:
            raise ConfigError(f"must be in (0, 5] V, got {self.effort_limit_V!r}",
                              key="effort_limit_V", value=self.effort_limit_V)
        for key in ("dither_amplitude_N", "dither_fade_speed_m_s", "viscous_coefficient_N_s_m"):
            if getattr(self, key) < 0.0:
                raise ConfigError(f"must be >= 0, got {getattr(self, key)!r}", key=key,
                                  value=getattr(self, key))
        if self.dither_frequency_Hz <= 0.0:
            raise ConfigError(f"must be > 0 Hz, got {self.dither_frequency_Hz!r}",
                              key="dither_frequency_Hz", value=self.dither_frequency_Hz)
        max_dither = DITHER_MAX_FRACTION * resolve_device(self.device).limits.max_force_N
        if self.dither_amplitude_N > max_dither:
            raise ConfigError(f"must be at most {max_dither:g} N ({DITHER_MAX_FRACTION:g} x "
                              f"the device's force limit; a dither is of the order of the "
                              f"seals' stiction), got {self.dither_amplitude_N!r}",
                              key="dither_amplitude_N", value=self.dither_amplitude_N)
        check_gains(self.kp_V_N, self.ki_V_Ns, self.plant_tau_s)


@dataclass
class PIState:
    """Mutable PI integrator (shared by the PI-based plugins)."""

    integral_V: float = 0.0

    def update(self, error_N: float, dt_s: float, kp: float, ki: float, limit_V: float,
               extra_V: float = 0.0) -> float:
        """Effort (V) = ``extra + Kp e + integral``, clipped to ``+-limit``; the integral
        advances by ``Ki e dt`` unless that would push a saturated output further."""
        p = kp * error_N
        candidate = self.integral_V + ki * error_N * dt_s
        # per tick: max(-lim, min(lim, c)) as conditionals (the same result, NaN included:
        # min(hi, c) is ``c if c < hi else hi``, max(lo, c) ``c if c > lo else lo``)
        lo = -limit_V
        candidate = candidate if candidate < limit_V else limit_V
        candidate = candidate if candidate > lo else lo
        u = extra_V + p + candidate
        if (u > limit_V and error_N > 0.0) or (u < lo and error_N < 0.0):
            candidate = self.integral_V          # conditional integration: hold
            u = extra_V + p + candidate
        self.integral_V = candidate
        u = u if u < limit_V else limit_V
        return u if u > lo else lo


class PIController(Controller):
    """The thesis PI force controller; see the module doc."""

    name = "pi"
    Params = PIParams

    def _reset(self) -> None:
        self.state = PIState()

    def effective_reference(self, inp: ControllerInput) -> float:
        p = self.params
        ref = inp.force_ref_N
        amp = p.dither_amplitude_N
        if amp > 0.0 and p.dither_fade_speed_m_s > 0.0:
            v = inp.rod_velocity_m_s
            if math.isfinite(v):         # amp *= max(0, 1 - |v| / fade), per tick inline
                m = 1.0 - abs(v) / p.dither_fade_speed_m_s
                amp *= m if m > 0.0 else 0.0
        if amp > 0.0:
            ref += amp * math.sin(2.0 * math.pi * p.dither_frequency_Hz * inp.t_s)
        if p.viscous_coefficient_N_s_m > 0.0 and math.isfinite(inp.rod_velocity_m_s):
            ref += p.viscous_coefficient_N_s_m * inp.rod_velocity_m_s
        return ref

    def _step(self, inp: ControllerInput) -> Command:
        p = self.params
        err = self.effective_reference(inp) - inp.force_N
        u = self.state.update(err, inp.dt_s, p.kp_V_N, p.ki_V_Ns, p.effort_limit_V)
        return Command.from_effort(u, source=self.name)
