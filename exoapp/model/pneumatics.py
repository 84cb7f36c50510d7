"""Pneumatic cylinder physics: orifice mass flow, chamber pressures, piston force.

Thesis chapter 4 with the errata of SEED-NOTES section 7 applied.

Conventions
-----------
* SI units; pressures absolute (Pa), temperatures K, masses kg, flows kg/s, volumes m^3.
* Chamber **A** is the cap (bore) side, area ``Aa = pi/4 bore^2``; chamber **B** is the rod
  side, annulus ``Ab = Aa - Arod``. Piston position ``x_m`` is the rod extension from fully
  retracted (0 <= x <= stroke), the same quantity as the linkage's X: chamber A grows with x.
* Piston force ``F = Pa Aa - Pb Ab - Patm Arod`` (Eq. 4), F > 0 extends (pushes). With both
  chambers at atmospheric pressure F = 0 (the vented safe state).
* Mass flows are signed: positive *into* the chamber.

Orifice flow (Eq. 7-8)
----------------------
``m_dot = A psi(Pu, Pd)`` with, for ``r = Pd/Pu``::

    choked   (r <= Cr): psi = Cf Pu sqrt(gamma/(R T) (2/(gamma+1))^((gamma+1)/(gamma-1)))
    unchoked (r >  Cr): psi = Cf Pu sqrt(2 gamma/(R T (gamma-1))) r^(1/gamma)
                              sqrt(1 - r^((gamma-1)/gamma))

Erratum 2: ``r^(1/gamma)`` stands outside the inner root. Erratum 1: charging is
``Pu = P_supply, Pd = P_chamber``; discharging ``Pu = P_chamber, Pd = P_atm``. The default
critical ratio is the exact ``(2/(gamma+1))^(gamma/(gamma-1)) = 0.52828`` at which the two
branches meet (the unchoked branch peaks there), so psi is continuous; the thesis' rounded
0.528 is available as :data:`CRITICAL_RATIO_THESIS` (it leaves a jump of ~1e-7 relative).
When the pressures are reversed the flow reverses (:func:`orifice_mass_flow`).

Chamber dynamics (Eq. 9, generalized)
-------------------------------------
Polytropic chamber with index n (1.0 isothermal, 1.4 adiabatic)::

    dP/dt = n / V (R T m_dot - P dV/dt)

which for the two chambers of a cylinder of length L reduces to the thesis' Eq. 9. The
temperature T is the (constant) supply/chamber temperature. Volumes include dead volumes
(ports, tubing): ``Va = V0a + Aa x``, ``Vb = V0b + Ab (stroke - x)``. Force rate (erratum 3):
``dF/dt = dPa/dt Aa - dPb/dt Ab``.

End stops
---------
Both ends of the stroke are stiff one-sided spring-dampers on the piston
(:func:`end_stop_force`). Stability with explicit integration of a moving mass m needs
``dt <= ~0.2 sqrt(m / k)`` and ``c dt / m << 1`` (see :func:`end_stop_max_time_step_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from exoapp.errors import ConfigError

__all__ = [
    "GAMMA", "R_AIR_J_kgK", "P_ATM_Pa", "T_REF_K", "CRITICAL_RATIO", "CRITICAL_RATIO_THESIS",
    "psi", "orifice_mass_flow", "charging_mass_flow", "discharging_mass_flow",
    "chamber_mass_flow", "gas_mass_kg", "CylinderParams", "chamber_volumes",
    "chamber_volume_rates", "chamber_pressure_derivative", "pressure_derivatives",
    "piston_force", "piston_force_rate", "end_stop_force", "end_stop_max_time_step_s",
]

#: Ratio of specific heats of air.
GAMMA = 1.4
#: Specific gas constant of air, J/(kg K).
R_AIR_J_kgK = 287.0
#: Standard atmosphere, Pa.
P_ATM_Pa = 101325.0
#: Reference (room) temperature, K.
T_REF_K = 293.15
#: Exact critical pressure ratio (2/(gamma+1))^(gamma/(gamma-1)) = 0.528282.
CRITICAL_RATIO = (2.0 / (GAMMA + 1.0)) ** (GAMMA / (GAMMA - 1.0))
#: The thesis' rounded critical ratio.
CRITICAL_RATIO_THESIS = 0.528

_CHOKED_K = math.sqrt(GAMMA * (2.0 / (GAMMA + 1.0)) ** ((GAMMA + 1.0) / (GAMMA - 1.0)))
_UNCHOKED_K = math.sqrt(2.0 * GAMMA / (GAMMA - 1.0))
_INV_GAMMA = 1.0 / GAMMA
_EXP_B = (GAMMA - 1.0) / GAMMA


def psi(pu_Pa: float, pd_Pa: float, temperature_K: float = T_REF_K, cf: float = 1.0,
        critical_ratio: float = CRITICAL_RATIO) -> float:
    """Mass flux through an orifice, kg/(s m^2) of orifice area (Eq. 8, erratum 2).

    ``pu_Pa`` upstream, ``pd_Pa`` downstream absolute pressure; ``cf`` discharge
    coefficient. Returns 0 when ``pd >= pu`` (no forward flow); never negative.
    """
    if pd_Pa >= pu_Pa or pu_Pa <= 0.0:
        return 0.0
    r = pd_Pa / pu_Pa
    scale = cf * pu_Pa / math.sqrt(R_AIR_J_kgK * temperature_K)
    if r <= critical_ratio:
        return scale * _CHOKED_K
    return scale * _UNCHOKED_K * r ** _INV_GAMMA * math.sqrt(1.0 - r ** _EXP_B)


def orifice_mass_flow(area_m2: float, p1_Pa: float, p2_Pa: float,
                      temperature_K: float = T_REF_K, cf: float = 1.0,
                      critical_ratio: float = CRITICAL_RATIO) -> float:
    """Signed mass flow (kg/s) through an orifice of area ``area_m2`` from side 1 to side 2.

    Positive when p1 > p2 (upstream = side 1), negative when the pressures are reversed.
    """
    if area_m2 <= 0.0:
        return 0.0
    if p1_Pa >= p2_Pa:
        return area_m2 * psi(p1_Pa, p2_Pa, temperature_K, cf, critical_ratio)
    return -area_m2 * psi(p2_Pa, p1_Pa, temperature_K, cf, critical_ratio)


def charging_mass_flow(area_m2: float, p_supply_Pa: float, p_chamber_Pa: float,
                       temperature_K: float = T_REF_K, cf: float = 1.0) -> float:
    """Flow into a chamber through the supply path (Pu = supply, Pd = chamber; erratum 1).

    Signed: negative (back-flow to the supply) if the chamber is above the supply pressure.
    """
    return orifice_mass_flow(area_m2, p_supply_Pa, p_chamber_Pa, temperature_K, cf)


def discharging_mass_flow(area_m2: float, p_chamber_Pa: float, p_exhaust_Pa: float = P_ATM_Pa,
                          temperature_K: float = T_REF_K, cf: float = 1.0) -> float:
    """Flow *out of* a chamber through the exhaust path (Pu = chamber, Pd = atmosphere).

    Signed: negative (air drawn in) if the chamber is below the exhaust pressure.
    """
    return orifice_mass_flow(area_m2, p_chamber_Pa, p_exhaust_Pa, temperature_K, cf)


def chamber_mass_flow(supply_area_m2: float, exhaust_area_m2: float, p_chamber_Pa: float,
                      p_supply_Pa: float, p_exhaust_Pa: float = P_ATM_Pa,
                      temperature_K: float = T_REF_K, cf: float = 1.0) -> float:
    """Net mass flow into a chamber (kg/s) fed by a supply and an exhaust orifice."""
    return (charging_mass_flow(supply_area_m2, p_supply_Pa, p_chamber_Pa, temperature_K, cf)
            - discharging_mass_flow(exhaust_area_m2, p_chamber_Pa, p_exhaust_Pa,
                                    temperature_K, cf))


def gas_mass_kg(pressure_Pa: float, volume_m3: float, temperature_K: float = T_REF_K) -> float:
    """Ideal-gas mass of air (kg) at ``pressure_Pa`` in ``volume_m3``: m = P V / (R T)."""
    return pressure_Pa * volume_m3 / (R_AIR_J_kgK * temperature_K)


# --------------------------------------------------------------------------- cylinder
def _check_fail(key: str, value: object, why: str) -> None:
    """Raise a ConfigError for field ``key``; ``detail`` keeps the message without key."""
    err = ConfigError(f"{why}, got {value!r}", key=key, value=value)
    err.detail = f"{why}, got {value!r}"  # type: ignore[attr-defined]
    raise err


def _check(key: str, value: object, *, positive: bool = True,
           allow_zero: bool = False) -> float:
    """Validate a numeric field (finite; > 0, or >= 0 with ``allow_zero``) -> float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        why = "must be a finite number"
    elif positive and not allow_zero and value <= 0:
        why = "must be > 0"
    elif positive and allow_zero and value < 0:
        why = "must be >= 0"
    else:
        return float(value)
    _check_fail(key, value, why)
    raise AssertionError  # unreachable


#: plausible ranges of a cylinder's file values: (low, high, what a value outside suggests)
_PLAUSIBLE = {
    "bore_m": (0.002, 0.5, "a diameter in metres, not mm?"),
    "rod_m": (0.001, 0.3, "a diameter in metres, not mm?"),
    "stroke_m": (0.005, 2.0, "metres, not mm?"),
    "temperature_K": (200.0, 400.0, "kelvin, not deg C?"),
}


@dataclass(frozen=True)
class CylinderParams:
    """A double-acting cylinder (all SI).

    ``bore_m`` piston diameter, ``rod_m`` rod diameter, ``stroke_m`` stroke;
    ``dead_volume_a_m3`` / ``dead_volume_b_m3`` volume of chamber A (cap side) at x = 0 /
    of chamber B (rod side) at x = stroke, including ports and tubing (> 0);
    ``temperature_K`` air temperature; ``polytropic_index`` n in [1, 1.4] (1 isothermal,
    1.4 adiabatic); ``moving_mass_kg`` piston + rod + rod-end hardware;
    ``end_stop_stiffness_N_m`` / ``end_stop_damping_N_s_m`` of the end stops.
    Derived (not init) fields: ``area_a_m2``, ``area_b_m2``, ``area_rod_m2``.
    Construction raises :class:`ConfigError` (key = field name) on invalid values.
    """

    bore_m: float
    rod_m: float
    stroke_m: float
    dead_volume_a_m3: float
    dead_volume_b_m3: float
    temperature_K: float = T_REF_K
    polytropic_index: float = 1.0
    moving_mass_kg: float = 0.2
    end_stop_stiffness_N_m: float = 2.0e5
    end_stop_damping_N_s_m: float = 300.0
    area_a_m2: float = field(init=False, repr=False, compare=False)
    area_b_m2: float = field(init=False, repr=False, compare=False)
    area_rod_m2: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key in ("bore_m", "rod_m", "stroke_m", "dead_volume_a_m3", "dead_volume_b_m3",
                    "temperature_K", "moving_mass_kg", "end_stop_stiffness_N_m"):
            object.__setattr__(self, key, _check(key, getattr(self, key)))
        object.__setattr__(self, "end_stop_damping_N_s_m",
                           _check("end_stop_damping_N_s_m", self.end_stop_damping_N_s_m,
                                  allow_zero=True))
        n = _check("polytropic_index", self.polytropic_index)
        if not 1.0 <= n <= GAMMA:
            _check_fail("polytropic_index", n, f"must be in [1.0, {GAMMA}] (1 isothermal, "
                        f"{GAMMA} adiabatic)")
        object.__setattr__(self, "polytropic_index", n)
        if self.rod_m >= self.bore_m:
            _check_fail("rod_m", self.rod_m, f"must be smaller than the bore "
                        f"{self.bore_m!r} m")
        # unit slips (mm for m, deg C for K) would otherwise pass as a huge or frozen cylinder
        for key, (lo, hi, hint) in _PLAUSIBLE.items():
            v = getattr(self, key)
            if not lo <= v <= hi:
                _check_fail(key, v, f"must be in [{lo:g}, {hi:g}] ({hint})")
        aa = 0.25 * math.pi * self.bore_m ** 2
        ar = 0.25 * math.pi * self.rod_m ** 2
        object.__setattr__(self, "area_a_m2", aa)
        object.__setattr__(self, "area_rod_m2", ar)
        object.__setattr__(self, "area_b_m2", aa - ar)

    @property
    def swept_volume_a_m3(self) -> float:
        """Volume swept by the piston on the cap side over the full stroke (m^3)."""
        return self.area_a_m2 * self.stroke_m

    @property
    def swept_volume_b_m3(self) -> float:
        """Volume swept on the rod side over the full stroke (m^3)."""
        return self.area_b_m2 * self.stroke_m


def chamber_volumes(cyl: CylinderParams, x_m: float) -> tuple[float, float]:
    """(Va, Vb) chamber volumes (m^3) at piston position ``x_m`` (0 = fully retracted).

    ``x_m`` is clamped to the stroke (the end stops let it overshoot slightly).
    """
    if x_m < 0.0:
        x_m = 0.0
    elif x_m > cyl.stroke_m:
        x_m = cyl.stroke_m
    return (cyl.dead_volume_a_m3 + cyl.area_a_m2 * x_m,
            cyl.dead_volume_b_m3 + cyl.area_b_m2 * (cyl.stroke_m - x_m))


def chamber_volume_rates(cyl: CylinderParams, xdot_m_s: float) -> tuple[float, float]:
    """(dVa/dt, dVb/dt) in m^3/s for piston velocity ``xdot_m_s`` (+ = extending)."""
    return cyl.area_a_m2 * xdot_m_s, -cyl.area_b_m2 * xdot_m_s


def chamber_pressure_derivative(pressure_Pa: float, volume_m3: float,
                                volume_rate_m3_s: float, mass_flow_kg_s: float,
                                temperature_K: float = T_REF_K,
                                polytropic_index: float = 1.0) -> float:
    """dP/dt (Pa/s) of a chamber: ``n / V (R T m_dot - P dV/dt)`` (Eq. 9 generalized).

    ``mass_flow_kg_s`` is the net flow into the chamber.
    """
    return polytropic_index / volume_m3 * (R_AIR_J_kgK * temperature_K * mass_flow_kg_s
                                           - pressure_Pa * volume_rate_m3_s)


def pressure_derivatives(cyl: CylinderParams, x_m: float, xdot_m_s: float, pa_Pa: float,
                         pb_Pa: float, mdot_a_kg_s: float,
                         mdot_b_kg_s: float) -> tuple[float, float]:
    """(dPa/dt, dPb/dt) in Pa/s for both chambers of ``cyl`` (flows positive into them).

    At the stroke ends the volume rate is taken as zero when the piston presses further
    into the stop (the volumes are clamped there).
    """
    va, vb = chamber_volumes(cyl, x_m)
    if (x_m <= 0.0 and xdot_m_s < 0.0) or (x_m >= cyl.stroke_m and xdot_m_s > 0.0):
        xdot_m_s = 0.0
    rt = R_AIR_J_kgK * cyl.temperature_K
    n = cyl.polytropic_index
    dva = cyl.area_a_m2 * xdot_m_s
    dvb = -cyl.area_b_m2 * xdot_m_s
    return (n / va * (rt * mdot_a_kg_s - pa_Pa * dva),
            n / vb * (rt * mdot_b_kg_s - pb_Pa * dvb))


def piston_force(cyl: CylinderParams, pa_Pa: float, pb_Pa: float,
                 p_atm_Pa: float = P_ATM_Pa) -> float:
    """Pneumatic piston force (N, + = extend): ``Pa Aa - Pb Ab - Patm Arod`` (Eq. 4)."""
    return pa_Pa * cyl.area_a_m2 - pb_Pa * cyl.area_b_m2 - p_atm_Pa * cyl.area_rod_m2


def piston_force_rate(cyl: CylinderParams, dpa_Pa_s: float, dpb_Pa_s: float) -> float:
    """dF/dt (N/s) = ``dPa/dt Aa - dPb/dt Ab`` (Eq. 6 with erratum 3)."""
    return dpa_Pa_s * cyl.area_a_m2 - dpb_Pa_s * cyl.area_b_m2


def end_stop_force(cyl: CylinderParams, x_m: float, xdot_m_s: float) -> float:
    """Contact force of the end stops on the piston (N, + = extend).

    Zero inside the stroke. Past an end, a spring-damper ``k * penetration - c * velocity``
    that can only push the piston back (never pulls it into the stop, so it does not stick
    on release). Stable for explicit integration when ``dt`` respects
    :func:`end_stop_max_time_step_s`.
    """
    if x_m < 0.0:
        f = -cyl.end_stop_stiffness_N_m * x_m - cyl.end_stop_damping_N_s_m * xdot_m_s
        return f if f > 0.0 else 0.0
    if x_m > cyl.stroke_m:
        f = (-cyl.end_stop_stiffness_N_m * (x_m - cyl.stroke_m)
             - cyl.end_stop_damping_N_s_m * xdot_m_s)
        return f if f < 0.0 else 0.0
    return 0.0


def end_stop_max_time_step_s(cyl: CylinderParams, mass_kg: float | None = None) -> float:
    """Largest recommended explicit (semi-implicit Euler) step (s) for the end stops.

    ``mass_kg`` is the effective mass moving with the piston (default: the cylinder's
    ``moving_mass_kg``; with the leg attached the reflected leg inertia adds to it, which
    only makes the stops more benign). Rule: ``dt <= min(0.2 / omega, 0.2 m / c)`` with
    ``omega = sqrt(k / m)``.
    """
    m = cyl.moving_mass_kg if mass_kg is None else mass_kg
    dt = 0.2 / math.sqrt(cyl.end_stop_stiffness_N_m / m)
    if cyl.end_stop_damping_N_s_m > 0.0:
        dt = min(dt, 0.2 * m / cyl.end_stop_damping_N_s_m)
    return dt
