"""Reference integration with ``scipy.integrate.solve_ivp``: the accuracy check of the
plant's fixed-step scheme, and the leg's energy check.

:func:`accuracy_check` integrates the *raw* model equations -- :mod:`exoapp.model.valve`
(spool lag, areas, orifice flow), :mod:`exoapp.model.pneumatics` (chamber Eq. 9,
piston force), :mod:`exoapp.model.linkage` and :mod:`exoapp.model.leg` -- tick by tick with
the same zero-order-held valve commands, at tight tolerance (LSODA, rtol 1e-9), and runs
:class:`~exoapp.sim.plant.SimPlant` beside it (no subject, viscous seal friction only: the
Karnopp stick switch has no ODE form). It reports the largest differences.

Documented result (sim_rig, 1 ms tick, ``python -m exoapp.sim.reference``; asserted with
margin in ``tests/sim/test_reference.py``):

* clamped rod, 1 Hz full-amplitude open-loop sinusoid, 2 s: chamber pressures within
  2.2 kPa = 0.36% of the supply gauge pressure, piston force within 11 N (0.2% of the
  +/-3 kN range), chamber air mass 6e-12 relative;
* knee mode (the leg swung by the actuator through its range, touching the stops), 1.5 s:
  pressures within 0.2% of supply gauge, knee angle within 1.3 mrad.

The largest errors sit where a chamber arrives at a reservoir pressure: the unchoked flow
behaves like ``sqrt(Ps - P)`` and gets there in finite time, the exponential secant update
asymptotically; a 4x finer step makes them ~4x smaller (thesis rig, clamped: 1.7 kPa at
1 ms, 0.43 kPa at 0.25 ms).

:func:`leg_energy` integrates the passive leg (no muscles, no friction, actuator detached)
with DOP853 at rtol 1e-12: over 10 s of swing the mechanical energy stays constant to
better than 1e-6 relative (of the swing energy above the rest posture), which checks the
Lagrangian model (M, gravity, velocity terms); with joint damping it decays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from exoapp.io.channels import Command
from exoapp.model.device import Device, load_device
from exoapp.model.leg import LegModel
from exoapp.model.pneumatics import end_stop_force, piston_force, pressure_derivatives
from exoapp.model.subject import load_subject
from exoapp.model.valve import CENTRE_VOLTAGE_V, clamp_voltage, valve_mass_flow
from exoapp.sim.config import PlantConfig
from exoapp.sim.plant import SimPlant

__all__ = ["AccuracyReport", "accuracy_check", "EnergyReport", "leg_energy",
           "default_command"]


def default_command(t: float) -> Command:
    """Knee-mode input: a push step, then a pull sine (the knee swings through its range
    and touches the stops)."""
    e = 1.5 if t < 0.25 else -1.5 * math.sin(2 * math.pi * 1.0 * (t - 0.25))
    return Command.from_effort(e)


@dataclass(frozen=True)
class AccuracyReport:
    mechanics: str
    dt_s: float
    duration_s: float
    max_pressure_error_Pa: float
    max_pressure_error_rel: float      # of the supply gauge pressure
    max_force_error_N: float
    max_knee_error_rad: float          # knee mode (0 otherwise)
    max_rod_error_m: float
    final_mass_error_rel: float        # chamber air mass, plant vs reference


def _rhs_factory(dev: Device, cfg: PlantConfig, leg: LegModel | None):
    cyl, va, vb, link = dev.cylinder, dev.valve_a, dev.valve_b, dev.linkage
    ps, patm, T = dev.supply.pressure_Pa, dev.supply.atmosphere_Pa, cyl.temperature_K
    cv = dev.friction.viscous_N_s_m if cfg.friction == "viscous" else 0.0
    ta, tb = va.time_constant_s, vb.time_constant_s
    hip, _, ankle = cfg.posture_rad
    mode = cfg.mechanics

    def pneu(y, ua, ub, x, xdot):
        sa, sb, pa, pb = y[0], y[1], y[2], y[3]
        dsa = (ua - sa) / ta if ta > 0 else 0.0
        dsb = (ub - sb) / tb if tb > 0 else 0.0
        ma = valve_mass_flow(va, sa, pa, ps, patm, T)
        mb = valve_mass_flow(vb, sb, pb, ps, patm, T)
        dpa, dpb = pressure_derivatives(cyl, x, xdot, pa, pb, ma, mb)
        return [dsa, dsb, dpa, dpb], piston_force(cyl, pa, pb, patm)

    if mode == "clamped":
        x_c = cfg.clamp_rod_m

        def rhs(t, y, ua, ub):
            d, _f = pneu(y, ua, ub, x_c, 0.0)
            return d
        return rhs

    if mode == "free_rod":
        m = cyl.moving_mass_kg

        def rhs(t, y, ua, ub):
            x, v = y[4], y[5]
            d, f = pneu(y, ua, ub, x, v)
            return d + [v, (f - cv * v + cfg.free_rod_load_N) / m]
        return rhs

    m = cyl.moving_mass_kg
    damp = cfg.joint_damping_Nms_rad        # None: the subject's, as the plant resolves it
    if damp is None:
        damp = leg.joint_damping_Nms_rad if leg is not None else 0.0
    lo, hi = cfg.knee_rom_rad or (dev.limits.knee_min_rad, dev.limits.knee_max_rad)
    k_rom, c_rom = cfg.rom_stiffness_Nm_rad, cfg.rom_damping_Nms_rad

    def rhs(t, y, ua, ub):
        q, w = y[4], y[5]
        b = link.moment_arm(q)
        e = 1e-6
        bp = (link.moment_arm(q + e) - link.moment_arm(q - e)) / (2 * e)
        x = link.rod_length(q)
        d, f = pneu(y, ua, ub, x, b * w)
        f += end_stop_force(cyl, x, b * w)
        qq = [hip, q, ankle]
        g = float(leg.gravity(qq)[1])
        mkk = float(leg.mass_matrix(qq)[1, 1])
        rom = 0.0                                   # the plant's range-of-motion stops
        if q > hi:
            rom = min(0.0, -k_rom * (q - hi) - c_rom * w)
        elif q < lo:
            rom = max(0.0, k_rom * (lo - q) - c_rom * w)
        qdd = (-(g + damp * w) + rom + b * (f - cv * b * w) - m * b * bp * w * w) \
            / (mkk + m * b * b)
        return d + [w, qdd]
    return rhs


def accuracy_check(device: Device | None = None, mechanics: str = "clamped",
                   duration_s: float = 2.0, dt_s: float = 0.001, command=None,
                   rtol: float = 1e-9) -> AccuracyReport:
    """Plant (fixed step ``dt_s``) versus a tight ``solve_ivp`` of the raw model (module
    doc). ``command(t) -> Command`` is held over each tick (default :func:`default_command`
    in knee mode, a 1 Hz full-amplitude sinusoid when clamped)."""
    dev = device or load_device()
    if command is None:
        command = default_command if mechanics == "knee" else (
            lambda t: Command.from_effort(5.0 * math.sin(2 * math.pi * t)))
    x_mid = dev.cylinder.stroke_m / 2
    cfg = PlantConfig(mechanics=mechanics, friction="viscous", emg_muscles=(),
                      sensor_noise=False, initial_spool_V=CENTRE_VOLTAGE_V,
                      clamp_rod_m=x_mid if mechanics in ("clamped", "free_rod") else None,
                      joint_damping_Nms_rad=0.3)
    plant = SimPlant(dev, None, cfg)
    leg = plant.leg
    rhs = _rhs_factory(dev, cfg, leg)
    patm = dev.supply.atmosphere_Pa
    y = [CENTRE_VOLTAGE_V, CENTRE_VOLTAGE_V, patm, patm]
    if mechanics == "knee":
        y += [cfg.posture_rad[1], 0.0]
    elif mechanics == "free_rod":
        y += [x_mid, 0.0]
    y = np.array(y, dtype=float)
    n = int(round(duration_s / dt_s))
    errs_p, errs_f, errs_q, errs_x = [], [], [], []
    t = 0.0
    for _ in range(n):
        c = command(t)
        ua, ub = clamp_voltage(c.valve_a_V), clamp_voltage(c.valve_b_V)
        sol = solve_ivp(rhs, (t, t + dt_s), y, method="LSODA", args=(ua, ub), rtol=rtol,
                        atol=np.r_[1e-9, 1e-9, 1e-3, 1e-3, 1e-12, 1e-12][:len(y)])
        y = sol.y[:, -1]
        plant.step(c, dt_s)
        t += dt_s
        errs_p.append(max(abs(plant.pressure_a_Pa - y[2]), abs(plant.pressure_b_Pa - y[3])))
        errs_f.append(abs(plant.piston_force_N - piston_force(dev.cylinder, y[2], y[3], patm)))
        if mechanics == "knee":
            errs_q.append(abs(plant.knee_angle_rad - y[4]))
            errs_x.append(abs(plant.rod_position_m - dev.linkage.rod_length(y[4])))
        elif mechanics == "free_rod":
            errs_x.append(abs(plant.rod_position_m - y[4]))
    x_end = plant.rod_position_m
    va, vb = plant.chambers.volumes(x_end)
    m_plant = plant.pressure_a_Pa * va + plant.pressure_b_Pa * vb
    x_ref = dev.linkage.rod_length(y[4]) if mechanics == "knee" else (
        y[4] if mechanics == "free_rod" else x_end)
    var, vbr = plant.chambers.volumes(x_ref)
    m_ref = y[2] * var + y[3] * vbr
    gauge = dev.supply.pressure_Pa - patm
    return AccuracyReport(mechanics, dt_s, duration_s, max(errs_p), max(errs_p) / gauge,
                          max(errs_f), max(errs_q, default=0.0), max(errs_x, default=0.0),
                          abs(m_plant - m_ref) / m_ref)


@dataclass(frozen=True)
class EnergyReport:
    dof: int
    duration_s: float
    damping_Nms_rad: float
    t_s: np.ndarray
    energy_J: np.ndarray
    swing_energy_J: float            # E0 - V(rest): the scale of the relative error
    max_rel_drift: float             # max |E - E0| / swing energy


def leg_energy(dof: int = 1, duration_s: float = 10.0, q0=(math.pi / 2, -1.2, 0.0),
               qd0=(0.0, 0.0, 0.0), damping_Nms_rad: float = 0.0, rtol: float = 1e-12,
               leg: LegModel | None = None) -> EnergyReport:
    """Passive swing of the seated leg integrated with DOP853 (module doc). ``dof`` 1: hip
    and ankle held at ``q0``; 3: all joints free (pelvis fixed)."""
    leg = leg or LegModel(load_subject())
    q0 = np.array(q0, dtype=float)
    qd0 = np.array(qd0, dtype=float)
    if dof == 1:
        mkk = float(leg.mass_matrix(q0)[1, 1])

        def rhs(t, y):
            q = q0.copy()
            q[1] = y[0]
            return [y[1], (-float(leg.gravity(q)[1]) - damping_Nms_rad * y[1]) / mkk]
        y0 = [q0[1], qd0[1]]
    else:
        def rhs(t, y):
            qdd = leg.forward_dynamics(y[:3], y[3:], -(-damping_Nms_rad * y[3:]))
            return np.r_[y[3:], qdd]
        y0 = np.r_[q0, qd0]
    ts = np.linspace(0.0, duration_s, 2001)
    sol = solve_ivp(rhs, (0.0, duration_s), y0, method="DOP853", rtol=rtol, atol=1e-13,
                    t_eval=ts)
    if dof == 1:
        qs = np.tile(q0, (len(ts), 1))
        qs[:, 1] = sol.y[0]
        qds = np.zeros_like(qs)
        qds[:, 1] = sol.y[1]
        rest = q0.copy()
        rest[1] = _rest_knee(leg, q0)
    else:
        qs, qds = sol.y[:3].T, sol.y[3:].T
        rest = None
    e = np.array([leg.energy(q, qd) for q, qd in zip(qs, qds)])
    if rest is not None:
        v_rest = leg.energy(rest, np.zeros(3))
    else:
        v_rest = min(e.min(), leg.energy(np.array([0.0, 0.0, 0.0]), np.zeros(3)))
    swing = e[0] - v_rest
    return EnergyReport(dof, duration_s, damping_Nms_rad, ts, e, swing,
                        float(np.max(np.abs(e - e[0])) / swing))


def _rest_knee(leg: LegModel, q0) -> float:
    """Knee angle where gravity's knee torque vanishes (hip/ankle at q0), near hanging."""
    from scipy.optimize import brentq

    def g(k):
        q = np.array(q0, dtype=float)
        q[1] = k
        return float(leg.gravity(q)[1])
    base = -q0[0] - leg.pelvis_angle_rad     # shank vertical
    return brentq(g, base - 1.0, base + 1.0)


def main() -> None:  # pragma: no cover - documentation helper
    for mode in ("clamped", "knee"):
        r = accuracy_check(mechanics=mode)
        print(f"{mode:8s} max dP {r.max_pressure_error_Pa:8.1f} Pa "
              f"({100 * r.max_pressure_error_rel:.3f}% of supply gauge), max dF "
              f"{r.max_force_error_N:7.2f} N, max dq {r.max_knee_error_rad:.2e} rad, "
              f"mass {r.final_mass_error_rel:.2e}")
    for dof in (1, 3):
        e = leg_energy(dof)
        print(f"leg {dof}-DOF energy drift {e.max_rel_drift:.2e} of {e.swing_energy_J:.3f} J")


if __name__ == "__main__":  # pragma: no cover
    main()
