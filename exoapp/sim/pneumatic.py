"""Chamber-pressure integration for the simulator: two valves, two chambers, one supply.

Physics from :mod:`exoapp.model.pneumatics` and :mod:`exoapp.model.valve` (orifice flow
Eq. 7-8 with errata 1-2, chamber Eq. 9, first-order spool Eq. 10). This module only chooses
how to *integrate* them at a fixed step without the stiffness biting:

Per substep of length h, with the rod moving from x0 to x1:

1. **Volume change, exactly** (operator splitting): a closed polytropic chamber keeps
   ``P V^n``, so ``P <- P (V0 / V1)^n``. With n = 1 this conserves the chamber's mass
   ``P V / (R T)`` to rounding, whatever the step.
2. **Flow at the new volume, exponentially.** The net flow is written with *secant
   conductances* to the two reservoirs, ``m_dot = g_s (Ps - P) - g_e (P - Patm)`` with
   ``g = A psi(hi, lo) / (hi - lo)`` evaluated at the substep's start; with g frozen the
   chamber equation ``dP/dt = (n R T / V) m_dot`` is linear and is advanced exactly:
   ``P1 = Pinf + (P0 - Pinf) exp(-b h)``, ``b = (n R T / V)(g_s + g_e)``,
   ``Pinf = (g_s Ps + g_e Patm) / (g_s + g_e)``. The update is unconditionally stable and
   never overshoots a reservoir pressure: near equilibrium the unchoked flow behaves like
   ``sqrt(Ps - P)`` (infinitely stiff), which breaks explicit schemes and tangent
   linearizations alike, but the secant conductance just grows and P settles on the
   reservoir. The masses exchanged over the substep follow from the same exact solution
   (``supply_kg``, ``exhaust_kg``; their difference equals the chamber's mass change).

Accuracy (documented check: :mod:`exoapp.sim.reference`): the frozen conductance is first
order in h; with the 1 ms tick it tracks a tight-tolerance ``solve_ivp`` run of the raw
Eq. 7-9 to a fraction of a percent of the supply pressure (``midpoint=True`` re-evaluates
the conductances at the predicted mid-step pressure for second order, ~2x the cost).

All scalar ``math``; no numpy.
"""

from __future__ import annotations

import math

from exoapp.model.pneumatics import CRITICAL_RATIO, GAMMA, R_AIR_J_kgK, CylinderParams
from exoapp.model.valve import CENTRE_VOLTAGE_V, ValveParams, clamp_voltage

__all__ = ["ChamberPair", "valve_path_areas"]

#: pressure differences below this (Pa) use this value in the secant conductance
_MIN_DP_Pa = 1e-3


def valve_path_areas(valve: ValveParams, spool_V: float) -> tuple[float, float]:
    """(supply -> chamber, chamber -> exhaust) geometric areas (m^2); the same as
    :func:`exoapp.model.valve.valve_areas`."""
    u = clamp_voltage(spool_V) - CENTRE_VOLTAGE_V
    db = valve.dead_band_V
    a_max = valve.max_area_m2
    leak = valve.leak_fraction * a_max
    if u > db:
        return leak + (u - db) / (CENTRE_VOLTAGE_V - db) * a_max, leak
    if u < -db:
        return leak, leak + (-u - db) / (CENTRE_VOLTAGE_V - db) * a_max
    return leak, leak


# psi (Eq. 8) for gamma = 1.4: r^(1/gamma) = s^5, r^((gamma-1)/gamma) = s^2 with s = r^(1/7)
_CHOKED_K = math.sqrt(GAMMA * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (GAMMA - 1.0)))
_UNCHOKED_K = math.sqrt(2.0 * GAMMA / (GAMMA - 1.0))
assert GAMMA == 1.4, "the inlined orifice law assumes gamma = 1.4"


def _conductance(area: float, p1: float, p2: float, scale: float) -> float:
    """Secant conductance ``A psi(hi, lo) / (hi - lo)`` (kg/(s Pa)) of an orifice between
    p1 and p2; ``scale = cf / sqrt(R T)``. Equals :func:`exoapp.model.pneumatics.psi`
    (tested) without its call overhead."""
    if p1 >= p2:
        hi, lo = p1, p2
    else:
        hi, lo = p2, p1
    d = hi - lo
    if d < _MIN_DP_Pa:
        d = _MIN_DP_Pa
        lo = hi - d
    if hi <= 0.0:
        return 0.0
    r = lo / hi
    if r <= CRITICAL_RATIO:
        return area * scale * _CHOKED_K * hi / d
    s = r ** 0.14285714285714285
    s2 = s * s
    return area * scale * _UNCHOKED_K * hi * s2 * s2 * s * math.sqrt(1.0 - s2) / d


class ChamberPair:
    """State and integrator of chambers A (cap) and B (rod side) of one cylinder.

    Public state (floats, SI): ``pa``, ``pb`` (Pa abs), ``spool_a``, ``spool_b`` (V),
    cumulative masses ``supply_a_kg``, ``supply_b_kg`` (drawn from the supply into each
    chamber) and ``exhaust_a_kg``, ``exhaust_b_kg`` (vented); ``supply_flow_kg_s`` the
    last substep's total supply flow (for the supply line droop).
    """

    def __init__(self, cyl: CylinderParams, valve_a: ValveParams, valve_b: ValveParams,
                 supply_Pa: float, atmosphere_Pa: float, line_resistance: float = 0.0,
                 *, midpoint: bool = False):
        self.cyl, self.valve_a, self.valve_b = cyl, valve_a, valve_b
        self.ps_source = float(supply_Pa)
        self.patm = float(atmosphere_Pa)
        self.r_line = float(line_resistance)
        self.midpoint = midpoint
        self.T = cyl.temperature_K
        self.n = cyl.polytropic_index
        self.nrt = cyl.polytropic_index * R_AIR_J_kgK * cyl.temperature_K
        self.aa, self.ab, self.arod = cyl.area_a_m2, cyl.area_b_m2, cyl.area_rod_m2
        self.v0a, self.v0b, self.stroke = cyl.dead_volume_a_m3, cyl.dead_volume_b_m3, \
            cyl.stroke_m
        inv_sqrt_rt = 1.0 / math.sqrt(R_AIR_J_kgK * self.T)
        # per valve: dead band, area per volt beyond it, leak area, cf / sqrt(R T)
        self._vk = tuple((v.dead_band_V, v.max_area_m2 / (CENTRE_VOLTAGE_V - v.dead_band_V),
                          v.leak_fraction * v.max_area_m2,
                          v.discharge_coefficient * inv_sqrt_rt) for v in (valve_a, valve_b))
        self.va, self.vb = self.volumes(0.0)
        self.reset(self.patm, self.patm, 0.0, 0.0)

    def reset(self, pa: float, pb: float, spool_a: float, spool_b: float,
              x: float | None = None) -> None:
        """Set pressures (Pa), spool positions (V) and, if given, the rod position (m)."""
        if x is not None:
            self.va, self.vb = self.volumes(x)
        self.pa, self.pb = float(pa), float(pb)
        self.spool_a, self.spool_b = float(spool_a), float(spool_b)
        self.supply_a_kg = self.supply_b_kg = 0.0
        self.exhaust_a_kg = self.exhaust_b_kg = 0.0
        self.supply_flow_kg_s = 0.0
        self.ps = self.ps_source
        self._spool_h = -1.0
        self._spool_f = ((0.0, 0.0), (0.0, 0.0))

    # ------------------------------------------------------------------ helpers
    def volumes(self, x: float) -> tuple[float, float]:
        if x < 0.0:
            x = 0.0
        elif x > self.stroke:
            x = self.stroke
        return self.v0a + self.aa * x, self.v0b + self.ab * (self.stroke - x)

    def force(self) -> float:
        """Piston force (N, + = push): ``Pa Aa - Pb Ab - Patm Arod`` (Eq. 4)."""
        return self.pa * self.aa - self.pb * self.ab - self.patm * self.arod

    def stiffness(self) -> float:
        """Air-spring stiffness of the two closed chambers at the current rod position
        (N/m): n (Pa Aa^2/Va + Pb Ab^2/Vb); sets the mechanical substep."""
        return self.n * (self.pa * self.aa * self.aa / self.va
                         + self.pb * self.ab * self.ab / self.vb)

    def masses_kg(self, x: float) -> tuple[float, float]:
        """Air masses ``P V / (R T)`` in A and B (kg; exact mass for n = 1)."""
        va, vb = self.volumes(x)
        rt = R_AIR_J_kgK * self.T
        return self.pa * va / rt, self.pb * vb / rt

    # ------------------------------------------------------------------ integration
    def advance_spools(self, h: float, command_a: float, command_b: float) -> tuple[float, float]:
        """Advance both spools by ``h`` towards the (clamped) commands, exactly (first
        order, Eq. 10); returns the spool positions at mid-substep (for the flows)."""
        if h != self._spool_h:
            self._spool_h = h
            self._spool_f = tuple(
                (math.exp(-h / t), math.exp(-0.5 * h / t)) if t > 0.0 else (0.0, 0.0)
                for t in (self.valve_a.time_constant_s, self.valve_b.time_constant_s))
        (fa, ma), (fb, mb) = self._spool_f
        ua, ub = clamp_voltage(command_a), clamp_voltage(command_b)
        da, db = self.spool_a - ua, self.spool_b - ub
        self.spool_a, self.spool_b = ua + da * fa, ub + db * fb
        return ua + da * ma, ub + db * mb

    def advance(self, h: float, x0: float, x1: float, command_a: float,
                command_b: float) -> None:
        """Advance spools and chambers by ``h`` (s): rod ``x0 -> x1`` (m), valve commands
        (V) held. The flows use the spool positions at mid-substep (the spool moves
        exactly, first order)."""
        spool_a, spool_b = self.advance_spools(h, command_a, command_b)
        if x1 != x0:
            va0, vb0 = self.va, self.vb
            va, vb = self.volumes(x1)
            self.va, self.vb = va, vb
            if self.n == 1.0:
                self.pa *= va0 / va
                self.pb *= vb0 / vb
            else:
                self.pa *= (va0 / va) ** self.n
                self.pb *= (vb0 / vb) ** self.n
        ps = self.ps
        if self.r_line > 0.0:
            ps = self.ps_source - self.r_line * self.supply_flow_kg_s
            if ps < self.patm:
                ps = self.patm
            self.ps = ps
        # valve areas (as exoapp.model.valve.valve_areas), inlined
        db, amax, leak, scale = self._vk[0]
        u = spool_a - CENTRE_VOLTAGE_V
        ms = 0.0
        if u > db or u < -db or leak > 0.0:
            if u > db:
                a_s, a_e = leak + (u - db) * amax, leak
            elif u < -db:
                a_s, a_e = leak, leak - (u + db) * amax
            else:
                a_s = a_e = leak
            self.pa, m_s, m_e = _chamber_step(h, self.pa, self.nrt / self.va, a_s, a_e, ps,
                                              self.patm, scale, self.midpoint)
            self.supply_a_kg += m_s
            self.exhaust_a_kg += m_e
            ms = m_s
        db, amax, leak, scale = self._vk[1]
        u = spool_b - CENTRE_VOLTAGE_V
        if u > db or u < -db or leak > 0.0:
            if u > db:
                a_s, a_e = leak + (u - db) * amax, leak
            elif u < -db:
                a_s, a_e = leak, leak - (u + db) * amax
            else:
                a_s = a_e = leak
            self.pb, m_s, m_e = _chamber_step(h, self.pb, self.nrt / self.vb, a_s, a_e, ps,
                                              self.patm, scale, self.midpoint)
            self.supply_b_kg += m_s
            self.exhaust_b_kg += m_e
            ms += m_s
        self.supply_flow_kg_s = ms / h


def _chamber_step(h: float, p: float, k: float, a_s: float, a_e: float, ps: float,
                  patm: float, scale: float, midpoint: bool) -> tuple[float, float, float]:
    """Exponential secant update of one chamber at fixed volume (``k = n R T / V``).

    Returns (new pressure, mass from the supply, mass to the exhaust) over ``h``.
    """
    gs = _conductance(a_s, ps, p, scale) if a_s > 0.0 else 0.0
    ge = _conductance(a_e, p, patm, scale) if a_e > 0.0 else 0.0
    p1, ip = _exp_update(h, p, gs, ge, ps, patm, k)
    if midpoint:
        pm = 0.5 * (p + p1)
        gs = _conductance(a_s, ps, pm, scale) if a_s > 0.0 else 0.0
        ge = _conductance(a_e, pm, patm, scale) if a_e > 0.0 else 0.0
        p1, ip = _exp_update(h, p, gs, ge, ps, patm, k)
    return p1, gs * (ps * h - ip), ge * (ip - patm * h)


def _exp_update(h: float, p: float, gs: float, ge: float, ps: float, patm: float,
                k: float) -> tuple[float, float]:
    """Exact solution of dP/dt = k (gs (ps - P) - ge (P - patm)) over h.

    Returns (P(h), integral of P over [0, h]).
    """
    g = gs + ge
    b = k * g
    bh = b * h
    if bh < 1e-9:  # (nearly) closed: explicit Euler is exact to rounding here
        dp = h * k * (gs * (ps - p) - ge * (p - patm))
        return p + dp, h * (p + 0.5 * dp)
    p_inf = (gs * ps + ge * patm) / g
    e = math.exp(-bh)
    return p_inf + (p - p_inf) * e, p_inf * h + (p - p_inf) * (1.0 - e) / b
