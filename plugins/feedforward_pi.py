"""``feedforward_pi``: model-based feedforward from the cylinder/valve model, plus PI.

The feedforward inverts the chamber pressure dynamics (Eq. 9 generalized,
:mod:`exoapp.model.pneumatics`): for the desired force rate ``dF*/dt`` (the reference's
rate) at the measured pressures, rod position ``x`` and rod velocity ``xdot`` it finds the
signed valve opening ``f`` of the two-valve split (f > 0: A charges from supply, B vents;
f < 0 the reverse) with::

    dF/dt = Aa dPa/dt - Ab dPb/dt = D + f G(f)
    D  = -n Pa Aa^2 xdot / Va - n Pb Ab^2 xdot / Vb            (volume change)
    G+ = n R T (Aa Aa_max psi(Ps, Pa) / Va + Ab Ab_max psi(Pb, Patm) / Vb)
    G- = n R T (Aa Aa_max psi(Pa, Patm) / Va + Ab Ab_max psi(Ps, Pb) / Vb)

``f = (dF*/dt - D) / G(sign)``, clipped to [-1, 1], turned into volts with the valve's dead
band (:func:`exoapp.model.valve.voltage_for_opening`). The rod velocity in ``D`` is the
loop's filtered estimate; ``velocity_lead_s`` adds that much of its filtered derivative
back, so ``D`` lags less when the rod accelerates (the start of each stroke; the loop's
velocity filter time constant would undo a first-order filter's lag in full, but with the
tracker's quantized steps a partial lead is best: 20 ms behind a 60 ms filter on Table 4).
A first-order lead ``spool_lead_s * d(effort_ff)/dt`` (default: the valves' spool time
constant) undoes the
spool lag. The PI of :mod:`plugins.pi` (same parameters, same conditional-integration
anti-windup and output limit, computed on the *total* effort) removes the model error.
Dither and viscous compensation act on the reference as in ``pi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exoapp.control.controller import ControllerInput
from exoapp.control.plant import resolve_device
from exoapp.errors import ConfigError
from exoapp.io.channels import Command
from exoapp.model.pneumatics import (_CHOKED_K, _EXP_B, _INV_GAMMA, _UNCHOKED_K, CRITICAL_RATIO,
                                     R_AIR_J_kgK)
from exoapp.model.valve import CENTRE_VOLTAGE_V, voltage_for_opening
from plugins.pi import PIController, PIParams, PIState

__all__ = ["FeedforwardPIParams", "FeedforwardPIController"]

#: low-pass time constant of the rod acceleration behind ``velocity_lead_s`` (s)
_ACCEL_FILTER_S = 0.01
#: the longest lead (velocity, spool) a protocol may set: about the loop's velocity filter
#: (60 ms in sessions) and far above a spool's time constant (ms)
MAX_LEAD_S = 0.1


@dataclass(frozen=True)
class FeedforwardPIParams(PIParams):
    """All :class:`plugins.pi.PIParams` fields, plus:

    feedforward_gain: scale of the model feedforward (1 = full inversion, 0 = plain PI).
    spool_lead_s: lead time constant undoing the spool lag (s, in [0, 0.1]; None = the
        device's spool time constant).
    rate_filter_s: low-pass time constant of the reference differentiation used when the
        reference's rate is unknown, and of the lead's derivative (s, > 0).
    velocity_lead_s: lead on the rod velocity of the volume-change term (s, in [0, 0.1];
        0 = off; about the loop's ``velocity_filter_s`` at most, which undoes that
        filter's lag).
    """

    feedforward_gain: float = 1.0
    spool_lead_s: float | None = None
    rate_filter_s: float = 0.005
    velocity_lead_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.feedforward_gain) and self.feedforward_gain >= 0):
            raise ConfigError(f"must be >= 0, got {self.feedforward_gain!r}",
                              key="feedforward_gain", value=self.feedforward_gain)
        if not self.rate_filter_s > 0:
            raise ConfigError(f"must be > 0 s, got {self.rate_filter_s!r}",
                              key="rate_filter_s", value=self.rate_filter_s)
        for key in ("velocity_lead_s", "spool_lead_s"):   # leads amplify noise: ms, not s
            v = getattr(self, key)
            if v is not None and not 0.0 <= v <= MAX_LEAD_S:
                raise ConfigError(f"must be in [0, {MAX_LEAD_S:g}] s, got {v!r}", key=key,
                                  value=v)


def _flux(pu: float, pd: float, srt: float, cf: float) -> float:
    """:func:`~exoapp.model.pneumatics.psi` with ``sqrt(R T)`` given (``srt``): the same
    arithmetic, for the per-tick feedforward."""
    if pd >= pu or pu <= 0.0:
        return 0.0
    r = pd / pu
    scale = cf * pu / srt
    if r <= CRITICAL_RATIO:
        return scale * _CHOKED_K
    return scale * _UNCHOKED_K * r ** _INV_GAMMA * math.sqrt(1.0 - r ** _EXP_B)


class FeedforwardPIController(PIController):
    """Model-inverting feedforward + PI; see the module doc."""

    name = "feedforward_pi"
    Params = FeedforwardPIParams

    def __init__(self, params=None, **overrides) -> None:
        super().__init__(params, **overrides)
        dev = resolve_device(self.params.device)
        self.device = dev
        cyl = dev.cylinder
        self._aa, self._ab = cyl.area_a_m2, cyl.area_b_m2
        self._nrt = cyl.polytropic_index * R_AIR_J_kgK * cyl.temperature_K
        self._n = cyl.polytropic_index
        self._temp = cyl.temperature_K
        self._ps, self._patm = dev.supply.pressure_Pa, dev.supply.atmosphere_Pa
        self._va, self._vb = dev.valve_a, dev.valve_b
        # per tick (opening_for_rate): the constant factors and psi's sqrt(R T), once
        va, vb = self._va, self._vb
        self._ka0 = self._nrt * self._aa * va.max_area_m2
        self._kb0 = self._nrt * self._ab * vb.max_area_m2
        self._cda, self._cdb = va.discharge_coefficient, vb.discharge_coefficient
        self._srt = math.sqrt(R_AIR_J_kgK * self._temp)
        self._vol = (cyl.stroke_m, cyl.dead_volume_a_m3, cyl.dead_volume_b_m3)
        lead = self.params.spool_lead_s
        self._lead = max(dev.valve_a.time_constant_s, dev.valve_b.time_constant_s) \
            if lead is None else lead

    def _reset(self) -> None:
        self.state = PIState()
        self._prev_ref = math.nan
        self._ref_rate = 0.0
        self._prev_ff = math.nan
        self._ff_rate = 0.0
        self._prev_v = math.nan
        self._accel = 0.0

    def opening_for_rate(self, force_rate_N_s: float, pa: float, pb: float, x: float,
                         xdot: float) -> float:
        """Signed valve opening in [-1, 1] giving ``force_rate_N_s`` (module doc)."""
        # per tick: chamber_volumes and psi inlined (_flux), constants from __init__
        stroke, dva, dvb = self._vol
        xc = 0.0 if x < 0.0 else stroke if x > stroke else x
        aa, ab, n = self._aa, self._ab, self._n
        vol_a, vol_b = dva + aa * xc, dvb + ab * (stroke - xc)
        d = -n * pa * aa * aa * xdot / vol_a - n * pb * ab * ab * xdot / vol_b
        need = force_rate_N_s - d
        ka = self._ka0 / vol_a
        kb = self._kb0 / vol_b
        flux, srt, ps, patm = _flux, self._srt, self._ps, self._patm
        if need >= 0.0:
            g = ka * flux(ps, pa, srt, self._cda) + kb * flux(pb, patm, srt, self._cdb)
        else:
            g = ka * flux(pa, patm, srt, self._cda) + kb * flux(ps, pb, srt, self._cdb)
        if g <= 0.0:
            return math.copysign(1.0, need) if need else 0.0
        r = need / g                     # max(-1, min(1, r)), per tick as conditionals
        r = r if r < 1.0 else 1.0
        return r if r > -1.0 else -1.0

    def _step(self, inp: ControllerInput) -> Command:
        p = self.params
        dt = inp.dt_s
        ref = self.effective_reference(inp)
        rate = inp.force_ref_rate_N_s
        if not math.isfinite(rate):  # differentiate the reference ourselves
            if math.isfinite(self._prev_ref):
                a = dt / (dt + p.rate_filter_s)
                self._ref_rate += a * ((ref - self._prev_ref) / dt - self._ref_rate)
            rate = self._ref_rate
        self._prev_ref = ref
        ff = 0.0
        xdot = inp.rod_velocity_m_s
        if p.velocity_lead_s > 0.0 and math.isfinite(xdot):
            if math.isfinite(self._prev_v):
                a = dt / (dt + _ACCEL_FILTER_S)
                self._accel += a * ((xdot - self._prev_v) / dt - self._accel)
            self._prev_v = xdot
            xdot += p.velocity_lead_s * self._accel
        if p.feedforward_gain > 0.0:
            f = self.opening_for_rate(p.feedforward_gain * rate, inp.pressure_a_Pa,
                                      inp.pressure_b_Pa, inp.rod_position_m, xdot)
            ff = voltage_for_opening(self._va, f) - CENTRE_VOLTAGE_V
            if self._lead > 0.0:
                if math.isfinite(self._prev_ff):
                    a = dt / (dt + p.rate_filter_s)
                    self._ff_rate += a * ((ff - self._prev_ff) / dt - self._ff_rate)
                self._prev_ff = ff
                ff += self._lead * self._ff_rate
        err = ref - inp.force_N
        u = self.state.update(err, dt, p.kp_V_N, p.ki_V_Ns, p.effort_limit_V, extra_V=ff)
        return Command.from_effort(u, source=self.name)
