"""Canned plant experiments behind ``exoapp sim ...`` and the plant-level tests.

* :func:`step_response` -- thesis Fig. 4: a valve step into a fixed volume (rod clamped);
  time to 63% of the way to supply, versus voltage.
* :func:`sweep` -- thesis Fig. 5: open-loop sinusoidal valve command (two-valve split
  around 5 V) at a fixed rod position; the force range and lag the hardware can realize.
* :func:`subject_run` -- a virtual subject doing repetitions against a constant resistive
  actuator force or torque, held by :class:`ForcePI`.

:class:`ForcePI` is a deliberately minimal PI force loop on the load-cell reading (the
thesis' Fig. 6 structure, Ki/Kp = 7.5) so the simulator can be exercised on its own; the
real controllers are the plugins of ``plugins/``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from exoapp.errors import InputError
from exoapp.io.channels import Command
from exoapp.model.device import Device
from exoapp.model.pneumatics import R_AIR_J_kgK
from exoapp.model.valve import CENTRE_VOLTAGE_V, pressure_step_t63
from exoapp.sim.config import PlantConfig
from exoapp.sim.emg import EnvelopeProcessor, mvc_reference_V
from exoapp.sim.plant import SimPlant
from exoapp.sim.subject import VirtualSubject

__all__ = ["ForcePI", "StepResult", "step_response", "SweepResult", "sweep",
           "SubjectResult", "subject_run"]


class ForcePI:
    """PI force control: effort (V) = kp e + ki int(e), e = F_ref - F_measured,
    split onto the valves with :meth:`Command.from_effort`. Anti-windup: the integral
    stops while the effort saturates at +/-5 V."""

    def __init__(self, kp_V_N: float, ki_V_Ns: float):
        self.kp, self.ki = kp_V_N, ki_V_Ns
        self.integral = 0.0

    @staticmethod
    def for_device(device: Device, bandwidth_rad_s: float = 25.0,
                   ki_over_kp: float = 7.5) -> ForcePI:
        """Gains from the device: at mid-stroke the force slews at about
        ``Ab n R T m_dot_max / V_b`` per 5 V of effort (choked supply flow); kp puts the
        loop's crossover at ``bandwidth_rad_s``."""
        c, v, s = device.cylinder, device.valve_b, device.supply
        mdot = v.effective_area_m2 * s.pressure_Pa * 0.6847 / math.sqrt(R_AIR_J_kgK
                                                                        * c.temperature_K)
        vb = c.dead_volume_b_m3 + c.area_b_m2 * c.stroke_m / 2
        slew_per_V = c.area_b_m2 * c.polytropic_index * R_AIR_J_kgK * c.temperature_K \
            * mdot / vb / CENTRE_VOLTAGE_V
        kp = bandwidth_rad_s / slew_per_V
        return ForcePI(kp, kp * ki_over_kp)

    def command(self, f_ref: float, f_meas: float, dt: float) -> Command:
        e = f_ref - f_meas if math.isfinite(f_meas) else 0.0
        u = self.kp * e + self.integral
        if -CENTRE_VOLTAGE_V < u < CENTRE_VOLTAGE_V:
            self.integral += self.ki * e * dt
        return Command.from_effort(u)


def _clamped_config(device: Device, rod_m: float | None, **kw) -> PlantConfig:
    x = device.cylinder.stroke_m / 2 if rod_m is None else rod_m
    return PlantConfig(mechanics="clamped", clamp_rod_m=x, emg_muscles=(), **kw)


# ---------------------------------------------------------------------------- Fig. 4
@dataclass(frozen=True)
class StepResult:
    voltage_V: float
    chamber: str
    volume_m3: float
    t_s: np.ndarray
    pressure_Pa: np.ndarray           # true chamber pressure
    measured_Pa: np.ndarray           # transmitter reading
    t63_s: float                      # from the true pressure
    t63_measured_s: float             # from the (noisy, quantized) reading
    t63_model_s: float                # exoapp.model.valve.pressure_step_t63, same volume
    final_Pa: float


def _t63(t: np.ndarray, p: np.ndarray, p0: float, p1: float) -> float:
    target = p0 + (1 - math.exp(-1)) * (p1 - p0)
    above = np.nonzero(p >= target)[0] if p1 > p0 else np.nonzero(p <= target)[0]
    if above.size == 0:
        return math.inf
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (t[i] - t[i - 1]) * (target - p[i - 1]) / (p[i] - p[i - 1]))


def step_response(device: Device, voltage_V: float = 10.0, chamber: str = "a",
                  rod_m: float | None = None, duration_s: float = 1.0, dt_s: float = 0.001,
                  seed: int = 0) -> StepResult:
    """Valve ``chamber`` steps from the closed centre to ``voltage_V`` at t = 0 into its
    chamber of fixed volume (rod clamped at ``rod_m``, default mid-stroke, the chamber at
    atmosphere); the other valve stays closed (5 V)."""
    plant = SimPlant(device, None, _clamped_config(device, rod_m, seed=seed,
                                                   initial_spool_V=CENTRE_VOLTAGE_V))
    cmd = Command(voltage_V, CENTRE_VOLTAGE_V) if chamber == "a" else \
        Command(CENTRE_VOLTAGE_V, voltage_V)
    n = int(round(duration_s / dt_s))
    t, p, m = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
    get = (lambda: plant.pressure_a_Pa) if chamber == "a" else (lambda: plant.pressure_b_Pa)
    mget = (lambda s: s.pressure_a_Pa) if chamber == "a" else (lambda s: s.pressure_b_Pa)
    p[0] = m[0] = get()
    for k in range(1, n + 1):
        plant.step(cmd, dt_s)
        t[k], p[k], m[k] = plant.t, get(), mget(plant.sample())
    ps, patm = device.supply.pressure_Pa, device.supply.atmosphere_Pa
    va, vb = plant.chambers.volumes(plant.rod_position_m)
    vol = va if chamber == "a" else vb
    valve = device.valve_a if chamber == "a" else device.valve_b
    p_final = ps if voltage_V > CENTRE_VOLTAGE_V else patm
    model = pressure_step_t63(valve, vol, ps, voltage_V, patm, patm, device.cylinder.temperature_K,
                              device.cylinder.polytropic_index)
    return StepResult(voltage_V, chamber, vol, t, p, m, _t63(t, p, patm, p_final),
                      _t63(t, m, patm, p_final), model, float(p[-1]))


# ---------------------------------------------------------------------------- Fig. 5
@dataclass(frozen=True)
class SweepResult:
    freq_Hz: float
    amplitude_V: float
    t_s: np.ndarray
    effort_V: np.ndarray
    force_N: np.ndarray               # load-cell reading
    force_min_N: float                # over the last cycles
    force_max_N: float
    force_amplitude_N: float          # first-harmonic amplitude
    phase_lag_deg: float              # force behind the effort command


def sweep(device: Device, freq_Hz: float = 1.0, amplitude_V: float = 5.0, cycles: int = 4,
          rod_m: float | None = None, dt_s: float = 0.001, seed: int = 0) -> SweepResult:
    """Open-loop effort ``amplitude_V sin(2 pi f t)`` split onto the two valves
    (:meth:`Command.from_effort`) with the rod clamped; the first cycle is discarded."""
    if not 0.0 < freq_Hz <= 0.1 / dt_s:     # at least 10 samples a cycle
        raise InputError(f"sweep frequency {freq_Hz!r} Hz: must be in (0, {0.1 / dt_s:g}] Hz "
                         f"(at least 10 samples a cycle at the {dt_s * 1e3:g} ms step)")
    plant = SimPlant(device, None, _clamped_config(device, rod_m, seed=seed,
                                                   initial_spool_V=CENTRE_VOLTAGE_V))
    n = int(round((cycles + 1) / freq_Hz / dt_s))
    t, u, f = np.zeros(n), np.zeros(n), np.zeros(n)
    w = 2 * math.pi * freq_Hz
    for k in range(n):
        e = amplitude_V * math.sin(w * plant.t)
        plant.step(Command.from_effort(e), dt_s)
        t[k], u[k], f[k] = plant.t, e, plant.sample().force_N
    keep = t >= 1.0 / freq_Hz
    tk, fk = t[keep], f[keep]
    # first harmonic of the force vs the command (sin reference at the command's time)
    tc = tk - dt_s
    a = 2 * np.mean(fk * np.sin(w * tc))
    b = 2 * np.mean(fk * np.cos(w * tc))
    lag = -math.degrees(math.atan2(b, a))
    return SweepResult(freq_Hz, amplitude_V, t, u, f, float(fk.min()), float(fk.max()),
                       float(math.hypot(a, b)), lag)


# ---------------------------------------------------------------------------- subject
@dataclass(frozen=True)
class SubjectResult:
    subject: str
    resist_force_N: float | None
    resist_torque_Nm: float | None
    repetitions_done: int
    repetitions_target: int
    knee_min_rad: float               # over the movement
    knee_max_rad: float
    t_s: np.ndarray                   # decimated (every ``record_every`` ticks)
    knee_rad: np.ndarray
    intended_rad: np.ndarray
    force_N: np.ndarray               # load-cell reading
    actuator_force_N: np.ndarray      # true
    target_force_N: np.ndarray        # true force of the target muscle
    envelope_mvc: np.ndarray          # target-muscle EMG envelope / MVC
    moving: np.ndarray                # bool: subject in the MOVING phase
    mean_envelope_mvc: float          # over the movement
    mean_target_force_N: float
    sim_time_s: float
    wall_time_s: float


def subject_run(device: Device, subject: VirtualSubject | None = None, *,
                resist_force_N: float | None = None, resist_torque_Nm: float | None = None,
                force_reference=None,
                muscle: str = "rectus_femoris", repetitions: int | None = None,
                dt_s: float = 0.001, seed: int = 0, record_every: int = 10,
                ramp_s: float = 2.0, dither_N: float = 0.0, dither_Hz: float = 3.0,
                max_time_s: float | None = None,
                config: PlantConfig | None = None) -> SubjectResult:
    """A virtual subject exercising against a constant resistance held by :class:`ForcePI`:
    ``resist_force_N`` a pulling cylinder force (N, > 0 resists knee extension) or
    ``resist_torque_Nm`` a flexing knee torque (N m, converted with the linkage at the
    measured angle), or ``force_reference(t, sample) -> N`` any cylinder-force reference
    (e.g. a muscle profile through the inverse solver). The resistance ramps up over
    ``ramp_s`` while the subject holds the start angle; the subject starts its repetitions
    0.5 s after the ramp. An optional dither of ``dither_N`` at ``dither_Hz`` rides on the
    reference (thesis Sec. 5.4)."""
    import dataclasses

    subject = subject or VirtualSubject()
    ip = subject.intent
    subject = dataclasses.replace(subject, intent=dataclasses.replace(
        ip, autostart_s=ramp_s + 0.5,
        repetitions=ip.repetitions if repetitions is None else int(repetitions)))
    cfg = config or PlantConfig(seed=seed, emg_muscles=(muscle,))
    if muscle not in cfg.emg_muscles:
        cfg = dataclasses.replace(cfg, emg_muscles=tuple(cfg.emg_muscles) + (muscle,))
    plant = SimPlant(device, subject, cfg)
    ch_emg = cfg.emg_muscles.index(muscle)
    fs = 1.0 / cfg.control_period_s
    proc = EnvelopeProcessor(fs, mvc_V=mvc_reference_V(subject.emg, fs))
    pi = ForcePI.for_device(device)
    link = device.linkage
    wd = 2 * math.pi * dither_Hz
    ip = subject.intent
    if max_time_s is None:
        per_rep = 2 * (abs(ip.end_rad - ip.start_rad) / ip.velocity_rad_s / 0.8 + ip.ramp_s) \
            + ip.dwell_end_s + ip.dwell_start_s
        max_time_s = (ip.autostart_s or 0.0) + 2.0 + 1.3 * per_rep * subject.intent.repetitions
    n = int(round(max_time_s / dt_s))
    rec = []
    s = plant.sample()
    t0 = time.perf_counter()
    intent = plant.intent
    env = 0.0
    for k in range(n):
        ramp = min(1.0, plant.t / ramp_s) if ramp_s > 0 else 1.0
        if force_reference is not None:
            f_ref = ramp * force_reference(plant.t, s)
        elif resist_torque_Nm is not None:
            knee = s.knee_angle_rad
            if not math.isfinite(knee) and math.isfinite(s.rod_position_m):   # a rod sensor
                knee = link.knee_angle(s.rod_position_m, clamp=True)
            b = link.moment_arm(knee) if math.isfinite(knee) else link.moment_arm(ip.start_rad)
            f_ref = -ramp * resist_torque_Nm / b
        else:
            f_ref = -ramp * (resist_force_N or 0.0)
        if dither_N:
            f_ref += dither_N * math.sin(wd * plant.t)
        plant.step(pi.command(f_ref, s.force_N, dt_s), dt_s)
        s = plant.sample()
        env = proc.update(s.emg_V[ch_emg])
        if k % record_every == 0:
            rec.append((plant.t, plant.knee_angle_rad, intent.reference(plant.t)[0], s.force_N,
                        plant.actuator_force_N, plant.muscle_force(muscle), env / proc.mvc_V,
                        intent.phase.value == "moving"))
        if intent.done:
            break
    wall = time.perf_counter() - t0
    a = np.array(rec, dtype=float)
    moving = a[:, 7] > 0.5
    mv = a[moving] if moving.any() else a
    return SubjectResult(
        subject.name, resist_force_N, resist_torque_Nm, intent.repetitions_done,
        intent.repetitions_target, float(mv[:, 1].min()), float(mv[:, 1].max()),
        a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], moving,
        float(mv[:, 6].mean()), float(mv[:, 5].mean()), plant.t, wall)
