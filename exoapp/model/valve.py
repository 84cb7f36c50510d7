"""Proportional valve model: Festo MPYE-5-...-010-B, one valve per chamber (thesis Ch. 4.3).

Command and spool
-----------------
* Command 0-10 V; 5 V is the closed centre. Above 5 V the valve connects supply -> chamber,
  below 5 V chamber -> exhaust (atmosphere). Each chamber has its own valve (the thesis'
  two-valve arrangement, Shen et al.), using one working port of the 5/3 MPYE.
* The spool position is expressed in *equivalent volts* (the command it settles at). It
  follows the command through a first-order lag (Eq. 10), advanced exactly by
  :func:`spool_step` (exponential discretization, unconditionally stable).
* Opening versus spool position is linear outside a symmetric dead band of half-width
  ``dead_band_V`` around 5 V (spool overlap), reaching the full area at 0 V / 10 V. An
  optional leakage ``leak_fraction`` of the full area stays open on *both* paths (centre
  leakage), so a closed valve slowly bleeds supply air through the chamber to exhaust.

Orifice size from the nominal flow
----------------------------------
Festo rates the valve by its standard nominal flow q_nN (l/min of air at standard density,
ISO 8778 / ANR: 20 C, 1 bar, rho_n = 1.185 kg/m^3) at 6 bar gauge upstream and a 1 bar
pressure drop. Inverting the orifice law (Eq. 8, unchoked at Pd/Pu = 6/7) gives the
*effective* area ``Cf A``: :func:`effective_area_from_nominal_flow`. For the
MPYE-5-M5-010-B (100 l/min) ``Cf A = 1.66e-6 m^2`` (a 1.45 mm ideal orifice; with the
default Cf = 0.8, A = 2.08e-6 m^2, a 1.63 mm bore). Only the product Cf A matters.

Time constant (a documented departure)
--------------------------------------
The thesis measured ~0.1 s for the chamber *pressure* to reach 63% of supply after a 10 V
step into a fixed volume (Eq. 11, Fig. 4). With the orifice above, the fill of the Bimba
cylinder's own volume already takes 0.09 s (half stroke) to 0.18 s (full stroke) at an
ideal, instantaneous spool: the measured 0.1 s is the orifice/volume fill time, not the
spool. The device files therefore give the spool a fast lag (``time_constant_s`` = 5 ms for
the M5 valve: Festo quotes millisecond-scale step responses for the MPYE, and 5 ms is a
conservative first-order stand-in), and
:func:`pressure_step_t63` reproduces the thesis' apparent ~0.1 s (and slower at lower
voltage, as Fig. 4). The apparent time constant is the chamber filling, i.e. the
force integrator itself: the root-locus design of Sec. 5.2.1 (plant k/(s (tau s + 1)))
takes the spool's lag as ``tau`` (:mod:`exoapp.control.plant`; the apparent one counted it
twice). Setting ``time_constant_s`` to 0.1 s reproduces the thesis' Eq. 10 literally
(slower than the measured rig).

Safe state
----------
The session's safe state is *both chambers vented = zero actuator force*
(F = Patm Aa - Patm Ab - Patm Arod = 0). :data:`VENT_VOLTAGE_V` = 0 V opens chamber ->
exhaust fully; :data:`SAFE_VOLTAGE_V` (alias :data:`SAFE_VOLTAGE`) is that value, to be
written to both valves. (5 V would instead *trap* the air: the force stays.)

Supply
------
:func:`supply_pressure_Pa` models supply droop through a linear line resistance. To avoid
an algebraic loop the simulator passes the previous step's total supply mass flow.

Units: V, s, m^2, Pa absolute, kg/s, K.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from exoapp.model.pneumatics import (
    P_ATM_Pa, R_AIR_J_kgK, T_REF_K, _check, _check_fail, chamber_mass_flow, psi,
)

__all__ = [
    "VOLTAGE_MIN_V", "VOLTAGE_MAX_V", "CENTRE_VOLTAGE_V", "VENT_VOLTAGE_V", "SAFE_VOLTAGE_V",
    "SAFE_VOLTAGE", "MPYE_M5_NOMINAL_FLOW_L_MIN", "THESIS_APPARENT_TIME_CONSTANT_S",
    "NOMINAL_RHO_kg_m3", "ValveParams", "effective_area_from_nominal_flow", "clamp_voltage",
    "spool_step", "opening_fraction", "voltage_for_opening", "valve_areas",
    "valve_mass_flow", "supply_pressure_Pa", "pressure_step_t63",
]

VOLTAGE_MIN_V = 0.0
VOLTAGE_MAX_V = 10.0
#: Closed centre: both paths shut (air trapped).
CENTRE_VOLTAGE_V = 5.0
#: Command that opens chamber -> exhaust fully.
VENT_VOLTAGE_V = 0.0
#: The safe command for *both* valves: vent both chambers (zero actuator force).
SAFE_VOLTAGE_V = VENT_VOLTAGE_V
SAFE_VOLTAGE = SAFE_VOLTAGE_V
#: Festo MPYE-5-M5-010-B standard nominal flow rate (l/min).
MPYE_M5_NOMINAL_FLOW_L_MIN = 100.0
#: The thesis' measured apparent (pressure-step) time constant (s), Eq. 11.
THESIS_APPARENT_TIME_CONSTANT_S = 0.1
#: Standard air density of the nominal-flow rating (ISO 8778 / ANR), kg/m^3.
NOMINAL_RHO_kg_m3 = 1.185
_NOMINAL_P_UP_Pa = 6.0e5 + P_ATM_Pa
_NOMINAL_P_DOWN_Pa = 5.0e5 + P_ATM_Pa
_NOMINAL_T_K = 293.15


def effective_area_from_nominal_flow(nominal_flow_l_min: float,
                                     p_up_Pa: float = _NOMINAL_P_UP_Pa,
                                     p_down_Pa: float = _NOMINAL_P_DOWN_Pa,
                                     temperature_K: float = _NOMINAL_T_K,
                                     rho_n_kg_m3: float = NOMINAL_RHO_kg_m3) -> float:
    """Effective orifice area Cf A (m^2) that passes the rated standard flow (l/min).

    Defaults: 6 bar gauge upstream, 5 bar gauge downstream, 20 C, ANR density.
    """
    mdot = nominal_flow_l_min * 1e-3 / 60.0 * rho_n_kg_m3
    return mdot / psi(p_up_Pa, p_down_Pa, temperature_K, 1.0)


@dataclass(frozen=True)
class ValveParams:
    """One proportional valve feeding one chamber.

    ``model`` free-text part number; ``nominal_flow_l_min`` standard nominal flow (l/min);
    ``discharge_coefficient`` Cf in (0, 1]; ``dead_band_V`` half-width of the closed band
    around 5 V (V, in [0, 5)); ``leak_fraction`` centre leakage as a fraction of the full
    area ([0, 0.1]); ``time_constant_s`` spool lag (s, >= 0; 0 = instantaneous).
    Derived: ``effective_area_m2`` (Cf A at full opening) and ``max_area_m2`` (A).
    """

    model: str = "Festo MPYE-5-M5-010-B"
    nominal_flow_l_min: float = MPYE_M5_NOMINAL_FLOW_L_MIN
    discharge_coefficient: float = 0.8
    dead_band_V: float = 0.1
    leak_fraction: float = 0.0
    time_constant_s: float = 0.005
    effective_area_m2: float = field(init=False, repr=False, compare=False)
    max_area_m2: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.model, str):
            _check_fail("model", self.model, "must be a string")
        q = _check("nominal_flow_l_min", self.nominal_flow_l_min)
        cf = _check("discharge_coefficient", self.discharge_coefficient)
        if cf > 1.0:
            _check_fail("discharge_coefficient", cf, "must be in (0, 1]")
        db = _check("dead_band_V", self.dead_band_V, allow_zero=True)
        if db >= CENTRE_VOLTAGE_V:
            _check_fail("dead_band_V", db, "must be < 5 V")
        leak = _check("leak_fraction", self.leak_fraction, allow_zero=True)
        if leak > 0.1:
            _check_fail("leak_fraction", leak, "must be in [0, 0.1]")
        tau = _check("time_constant_s", self.time_constant_s, allow_zero=True)
        for k, v in (("nominal_flow_l_min", q), ("discharge_coefficient", cf),
                     ("dead_band_V", db), ("leak_fraction", leak), ("time_constant_s", tau)):
            object.__setattr__(self, k, v)
        ae = effective_area_from_nominal_flow(q)
        object.__setattr__(self, "effective_area_m2", ae)
        object.__setattr__(self, "max_area_m2", ae / cf)


def clamp_voltage(command_V: float) -> float:
    """Clamp a command to the valve's 0-10 V input range (NaN -> the safe voltage)."""
    if command_V != command_V:  # NaN
        return SAFE_VOLTAGE_V
    if command_V < VOLTAGE_MIN_V:
        return VOLTAGE_MIN_V
    if command_V > VOLTAGE_MAX_V:
        return VOLTAGE_MAX_V
    return command_V


def spool_step(position_V: float, command_V: float, dt_s: float, tau_s: float) -> float:
    """Advance the spool (equivalent volts) by ``dt_s`` towards ``command_V`` (clamped).

    Exact solution of ``tau dp/dt = u - p`` for a command held over the step:
    ``p + (u - p)(1 - exp(-dt/tau))``; ``tau_s <= 0`` returns the command.
    """
    u = clamp_voltage(command_V)
    if tau_s <= 0.0:
        return u
    return u + (position_V - u) * math.exp(-dt_s / tau_s)


def opening_fraction(valve: ValveParams, spool_V: float) -> float:
    """Signed opening in [-1, 1]: + supply -> chamber, - chamber -> exhaust, 0 in the band."""
    u = clamp_voltage(spool_V) - CENTRE_VOLTAGE_V
    db = valve.dead_band_V
    span = CENTRE_VOLTAGE_V - db
    if u > db:
        return (u - db) / span
    if u < -db:
        return (u + db) / span
    return 0.0


def voltage_for_opening(valve: ValveParams, fraction: float) -> float:
    """Command (V) giving signed opening ``fraction`` in [-1, 1] (inverse of
    :func:`opening_fraction`; 0 -> 5 V)."""
    f = fraction if fraction < 1.0 else 1.0      # max(-1, min(1, f)): per tick, inline
    f = f if f > -1.0 else -1.0
    if f == 0.0:
        return CENTRE_VOLTAGE_V
    db = valve.dead_band_V
    return CENTRE_VOLTAGE_V + math.copysign(db + abs(f) * (CENTRE_VOLTAGE_V - db), f)


def valve_areas(valve: ValveParams, spool_V: float) -> tuple[float, float]:
    """(supply -> chamber area, chamber -> exhaust area) in m^2 at spool position ``spool_V``.

    Geometric areas A (the flow functions apply Cf); leakage is added to both paths.
    """
    f = opening_fraction(valve, spool_V)
    a_max = valve.max_area_m2
    leak = valve.leak_fraction * a_max
    if f > 0.0:
        return leak + f * a_max, leak
    if f < 0.0:
        return leak, leak - f * a_max
    return leak, leak


def valve_mass_flow(valve: ValveParams, spool_V: float, p_chamber_Pa: float,
                    p_supply_Pa: float, p_exhaust_Pa: float = P_ATM_Pa,
                    temperature_K: float = T_REF_K) -> float:
    """Net mass flow (kg/s, + into the chamber) through the valve at ``spool_V``."""
    a_s, a_e = valve_areas(valve, spool_V)
    return chamber_mass_flow(a_s, a_e, p_chamber_Pa, p_supply_Pa, p_exhaust_Pa,
                             temperature_K, valve.discharge_coefficient)


def supply_pressure_Pa(source_Pa: float, mass_flow_kg_s: float,
                       line_resistance_Pa_s_kg: float = 0.0,
                       p_atm_Pa: float = P_ATM_Pa) -> float:
    """Supply pressure at the valves (Pa): ``source - R_line * m_dot``, never below
    atmosphere. ``mass_flow_kg_s`` is the total drawn from the supply (use the previous
    step's value in a simulator)."""
    p = source_Pa - line_resistance_Pa_s_kg * mass_flow_kg_s
    return p if p > p_atm_Pa else p_atm_Pa


def pressure_step_t63(valve: ValveParams, volume_m3: float, p_supply_Pa: float,
                      command_V: float = VOLTAGE_MAX_V, p_initial_Pa: float = P_ATM_Pa,
                      p_exhaust_Pa: float = P_ATM_Pa, temperature_K: float = T_REF_K,
                      polytropic_index: float = 1.0, dt_s: float = 1e-4,
                      t_max_s: float = 10.0) -> float:
    """Apparent time constant (s) of the thesis' Fig. 4 experiment.

    The spool starts at the closed centre (5 V) and steps to ``command_V``; the chamber of
    fixed ``volume_m3`` starts at ``p_initial_Pa``. Returns the time at which the pressure
    has covered 63.2% of the way to its final value (supply when charging, exhaust when
    venting), or ``math.inf`` if it does not within ``t_max_s`` (e.g. inside the dead band).
    """
    charging = command_V > CENTRE_VOLTAGE_V
    p_final = p_supply_Pa if charging else p_exhaust_Pa
    target = p_initial_Pa + (1.0 - math.exp(-1.0)) * (p_final - p_initial_Pa)
    k = polytropic_index * R_AIR_J_kgK * temperature_K / volume_m3
    p, spool, t = p_initial_Pa, CENTRE_VOLTAGE_V, 0.0
    while t < t_max_s:
        spool_next = spool_step(spool, command_V, dt_s, valve.time_constant_s)
        mid = 0.5 * (spool + spool_next)
        # midpoint (RK2) step of dP/dt = n R T mdot / V at the mid-step spool position
        k1 = k * valve_mass_flow(valve, mid, p, p_supply_Pa, p_exhaust_Pa, temperature_K)
        p_half = p + 0.5 * dt_s * k1
        k2 = k * valve_mass_flow(valve, mid, p_half, p_supply_Pa, p_exhaust_Pa,
                                 temperature_K)
        p_next = p + dt_s * k2
        if (p_next - target) * (p - target) <= 0.0 and p_next != p:
            return t + dt_s * (target - p) / (p_next - p)
        p, spool, t = p_next, spool_next, t + dt_s
    return math.inf
