"""Linearized force plant of a device for controller design (Sec. 5.2.1).

At a fixed rod position the force loop sees roughly ``k / (s (tau s + 1))``: the valves turn
a voltage into a force *rate* (``k``, N/(V s)) behind a lag. :func:`plant_estimate` computes
``k`` from the cylinder and valve model at an operating point (both chambers at
``pressure_fraction`` of the way from atmosphere to supply, the two-valve split: +1 V charges
A and vents B), the valves' spool lag, and the apparent time constant of the thesis' Fig. 4
experiment (pressure step of one valve into the chamber volume at that rod position,
:func:`valve.pressure_step_t63`).

The lag ``tau`` of the loop model (:attr:`PlantEstimate.design_tau_s`) is the spool's: the
apparent time constant is the chamber *filling* - the integrator ``k / s`` itself, whose
slope saturates as the pressure nears the supply - and counted again as a lag behind it
(the thesis' Sec. 5.2.1 with its 0.1 s) it gave the shipped Table 4 gains 3.9 deg of phase
margin, a ~+23 dB closed-loop peak near 5 Hz, where the simulated rig (rod clamped) peaks at
+2.7 dB near 12 Hz; with the spool's lag the model says 46 deg at 73 rad/s, and its
predicted peaks match the simulator's for other gains too (+5.4 vs +6.0 dB at 31 deg, +9.6
vs +9.0 dB at 19 deg; tests/control/test_stability.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from exoapp.model.device import Device, load_device
from exoapp.model.pneumatics import R_AIR_J_kgK, chamber_volumes, psi
from exoapp.model.valve import CENTRE_VOLTAGE_V, pressure_step_t63

__all__ = ["PlantEstimate", "plant_estimate", "resolve_device", "supply_force_N",
           "MIN_LAG_S"]

#: the least lag a loop model assumes (s): one tick of a 1 kHz loop
MIN_LAG_S = 1e-3


@dataclass(frozen=True)
class PlantEstimate:
    gain_N_Vs: float        # k: force rate per volt of effort (N/(V s))
    tau_s: float            # apparent time constant (s), Fig. 4 experiment
    spool_tau_s: float      # the valves' own spool lag (s)
    rod_position_m: float

    @property
    def design_tau_s(self) -> float:
        """The lag behind the force integrator for the loop design and the stability check
        (module doc): the spool's, at least one tick of a 1 kHz loop (an ideal spool)."""
        return max(self.spool_tau_s, MIN_LAG_S)


def resolve_device(device: Device | str | None) -> Device:
    return device if isinstance(device, Device) else load_device(device)


def supply_force_N(device: Device) -> float:
    """Force of chamber A at supply, B vented (N): the 100% of "x% of supply"."""
    return device.max_push_force_N()


def plant_estimate(device: Device | str | None = None, rod_position_m: float | None = None,
                   pressure_fraction: float = 0.5) -> PlantEstimate:
    dev = resolve_device(device)
    cyl, va, vb = dev.cylinder, dev.valve_a, dev.valve_b
    x = 0.5 * cyl.stroke_m if rod_position_m is None else rod_position_m
    ps, patm = dev.supply.pressure_Pa, dev.supply.atmosphere_Pa
    p = patm + pressure_fraction * (ps - patm)
    vol_a, vol_b = chamber_volumes(cyl, x)
    rtn = cyl.polytropic_index * R_AIR_J_kgK * cyl.temperature_K
    t = cyl.temperature_K

    def per_volt(valve) -> float:
        return valve.max_area_m2 / (CENTRE_VOLTAGE_V - valve.dead_band_V)

    cf_a, cf_b = va.discharge_coefficient, vb.discharge_coefficient
    # +1 V: A charges (Ps -> p), B vents (p -> atm); -1 V: the reverse
    up = (cyl.area_a_m2 * rtn / vol_a * per_volt(va) * psi(ps, p, t, cf_a)
          + cyl.area_b_m2 * rtn / vol_b * per_volt(vb) * psi(p, patm, t, cf_b))
    down = (cyl.area_a_m2 * rtn / vol_a * per_volt(va) * psi(p, patm, t, cf_a)
            + cyl.area_b_m2 * rtn / vol_b * per_volt(vb) * psi(ps, p, t, cf_b))
    tau = pressure_step_t63(va, vol_a, ps, polytropic_index=cyl.polytropic_index,
                            temperature_K=t, dt_s=2e-4)
    return PlantEstimate(gain_N_Vs=0.5 * (up + down), tau_s=tau,
                         spool_tau_s=max(va.time_constant_s, vb.time_constant_s),
                         rod_position_m=x)
