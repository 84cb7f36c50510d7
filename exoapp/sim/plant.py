"""The simulated plant: device (valves, cylinder, linkage, friction) + leg + virtual subject
+ EMG + sensors, advanced tick by tick behind the ``sim`` backend.

::

    plant = SimPlant(load_device(), VirtualSubject(), PlantConfig())
    plant.step(Command(7.0, 3.0), 0.001)     # advance 1 ms with these valve voltages
    s = plant.sample()                       # exoapp.io.channels.Sample (sensor readings)
    plant.state()                            # PlantState: the full true state
    plant.intent.start()                     # the session's hook into the subject

One :meth:`step` (see the component modules for the physics):

1. the subject's nervous system updates if due (every 5 ms: feedback on the delayed state,
   static optimization with the subject's true model, activation, EMD) -> muscle torque;
2. ``n`` substeps ``h = dt / n``: spools (exact first order) -> piston force -> mechanics
   (semi-implicit Euler: leg, rod, stops, seal friction) -> chambers (exact volume change,
   exponential secant flow update). ``n`` is the smallest count with ``omega h <= 0.3``
   for the stiffest active spring (air, end stop, range-of-motion stop) and
   ``c h / m <= 0.3`` for the dampers, and ``h <= max_substep_s``;
3. sensors sample the true values (latency, noise, range, 16-bit quantization), EMG is
   synthesized in 10 ms blocks for the electrode muscles, faults are applied.

Deterministic: every random stream derives from ``(config.seed, subject.seed)`` (or the seed
given to :meth:`reset`).

Ground truth for tests/reports (:class:`~exoapp.sim.truth.PlantTruth`): ``knee_angle_rad``,
``knee_velocity_rad_s``, ``q``, ``qd``, ``muscle_forces_N`` (``muscle_names``),
``actuator_force_N`` (through the rod into the leg), ``actuator_torque_Nm``,
``piston_force_N``, ``pressure_a_Pa``/``pressure_b_Pa`` and :meth:`state`.
"""

from __future__ import annotations

import math
import warnings

from exoapp.errors import ConfigError, InputError
from exoapp.fastinit import fast_constructor
from exoapp.io.channels import Command, Sample
from exoapp.model.device import Device, load_device
from exoapp.model.leg import LegModel
from exoapp.model.muscles import ModelWarning, MuscleModel, load_model
from exoapp.model.valve import clamp_voltage
from exoapp.sim.config import PlantConfig
from exoapp.sim.emg import EmgParams, EmgSynth
from exoapp.sim.faults import FaultInjector, FaultSpec
from exoapp.sim.kernel import STATE as KSTATE
from exoapp.sim.kernel import KneeKernel, kernel_applies
from exoapp.sim.leg3 import Leg3Mechanics
from exoapp.sim.mechanics import (ClampedMechanics, FreeRodMechanics, KneeMechanics,
                                  ViscousFriction)
from exoapp.sim.nervous import NervousSystem
from exoapp.sim.noise import stream
from exoapp.sim.pneumatic import ChamberPair
from exoapp.sim.sensors import CHANNELS, SensorBank
from exoapp.sim.truth import PlantTruth
from exoapp.sim.subject import VirtualSubject

__all__ = ["SimPlant"]


#: ``Sample(...)`` (every field, positionally), fast: once a tick
_make_sample = fast_constructor(Sample)

#: ticks between re-evaluations of the substep count (contact changes act at once)
_RESUB_TICKS = 8
_INF = math.inf
_I_Q, _I_W, _I_B, _I_X, _I_LOAD, _I_CONTACT, _I_PA, _I_PB = (KSTATE.index(k) for k in (
    "q", "w", "b", "x", "load", "contact", "pa", "pb"))


class SimPlant(PlantTruth):
    """The simulated plant (see the module doc).

    ``device`` None = the default device (``sim_rig``); ``subject`` None = no subject (the
    leg is passive, EMG channels carry electrode noise only); ``model`` the nominal muscle
    model the subject's true model derives from (None = the default model).
    """

    def __init__(self, device: Device | None = None, subject: VirtualSubject | None = None,
                 config: PlantConfig | None = None, *, model: MuscleModel | None = None,
                 use_kernel: bool = True):
        self.device = device if device is not None else load_device()
        self.config = config if config is not None else PlantConfig()
        self.subject = subject
        cfg = self.config
        if subject is not None and not cfg.has_leg:
            raise ConfigError(f"mechanics '{cfg.mechanics}' has no leg: a virtual subject "
                              f"needs 'knee' or 'leg3'", key="sim.mechanics",
                              value=cfg.mechanics)
        if model is None and (subject is not None or cfg.mechanics == "leg3"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ModelWarning)
                model = load_model()
        self.nominal_model = model
        self.true_model = subject.muscle_model(model) if subject is not None else None
        names = self.true_model.names if self.true_model is not None else \
            (model.names if model is not None else ())
        for m in cfg.emg_muscles:
            if names and m not in names:
                raise ConfigError(f"unknown EMG muscle {m!r} (known: {', '.join(names)})",
                                  key="sim.emg_muscles", value=m)
        self.emg_muscles: tuple[str, ...] = cfg.emg_muscles
        self.channels = CHANNELS + tuple(f"emg_{m}_V" for m in self.emg_muscles)
        self._extra_faults: list[FaultSpec] = []
        #: use the fused knee-mode fast path when it applies (False: component path)
        self.use_kernel = use_kernel
        self.reset()

    # ------------------------------------------------------------------ construction
    def _friction(self):
        f = self.device.friction
        if self.config.friction == "none":
            return None
        if self.config.friction == "viscous":
            return ViscousFriction(f.viscous_N_s_m)
        return f

    def _build_mechanics(self):
        cfg, dev = self.config, self.device
        cyl, link = dev.cylinder, dev.linkage
        posture = list(cfg.posture_rad)
        lim = dev.limits
        knee_rom = cfg.knee_rom_rad or (lim.knee_min_rad, lim.knee_max_rad)
        self.leg = None
        damping = cfg.joint_damping_Nms_rad
        if cfg.has_leg:
            body = self.subject.anthropometrics() if self.subject is not None else None
            if body is None:
                from exoapp.model.subject import load_subject
                body = load_subject()
            self.leg = LegModel(body, cfg.pelvis_angle_rad, g_mps2=cfg.gravity_mps2)
            if damping is None:
                damping = body.joint_damping_Nms_rad
        damping = 0.0 if damping is None else damping
        attached = cyl if cfg.attach_actuator else None
        if cfg.mechanics == "knee":
            return KneeMechanics(self.leg, link, attached, self._friction(), posture,
                                 knee_rom, cfg.rom_stiffness_Nm_rad, cfg.rom_damping_Nms_rad,
                                 damping, cfg.gravity_mps2)
        if cfg.mechanics == "leg3":
            ranges = (self.nominal_model or self.true_model).joint_ranges_rad
            roms = (cfg.hip_rom_rad or ranges["hip"], knee_rom,
                    cfg.ankle_rom_rad or ranges["ankle"])
            return Leg3Mechanics(self.leg, link, attached, self._friction(), posture, roms,
                                 cfg.rom_stiffness_Nm_rad, cfg.rom_damping_Nms_rad,
                                 damping)
        x = cfg.clamp_rod_m
        if x is None:
            x = min(max(link.rod_length(posture[1]), 0.0), cyl.stroke_m)
        if x > cyl.stroke_m:
            raise ConfigError(f"must be within the stroke [0, {cyl.stroke_m}] m",
                              key="sim.clamp_rod_m", value=x)
        if cfg.mechanics == "clamped":
            return ClampedMechanics(cyl, x)
        return FreeRodMechanics(cyl, self._friction(), x, cfg.free_rod_load_N)

    def reset(self, seed: int | None = None, *, knee_rad: float | None = None,
              pressure_a_Pa: float | None = None, pressure_b_Pa: float | None = None) -> None:
        """Back to t = 0: leg at ``posture_rad`` (or ``knee_rad``), chambers at the
        configured pressures (default atmosphere), spools at ``initial_spool_V``, all random
        streams re-seeded from ``seed`` (default ``config.seed``) and the subject's seed.
        Faults added with :meth:`inject_fault` are kept."""
        cfg, dev = self.config, self.device
        self.seed = cfg.seed if seed is None else int(seed)
        sseed = self.subject.seed if self.subject is not None else 0
        seeds = (self.seed, sseed)
        self.t = 0.0
        self.seq = 0
        self.substeps = 1
        self._resub, self._contact, self._dt = 0, None, None
        self.command = Command(cfg.initial_spool_V, cfg.initial_spool_V, source="reset")
        self._ua = self._ub = clamp_voltage(cfg.initial_spool_V)
        self.mech = self._build_mechanics()
        if knee_rad is not None:
            if not cfg.has_leg:
                raise InputError(f"knee_rad given but mechanics '{cfg.mechanics}' has no leg")
            self.mech.set_knee(float(knee_rad), 0.0)
        patm = dev.supply.atmosphere_Pa
        self.chambers = ChamberPair(dev.cylinder, dev.valve_a, dev.valve_b,
                                    dev.supply.pressure_Pa, patm,
                                    dev.supply.line_resistance_Pa_s_kg)
        pa = pressure_a_Pa if pressure_a_Pa is not None else cfg.initial_pressure_a_Pa
        pb = pressure_b_Pa if pressure_b_Pa is not None else cfg.initial_pressure_b_Pa
        self.chambers.reset(patm if pa is None else pa, patm if pb is None else pb,
                            self._ua, self._ub, self.mech.x)
        self._mass0 = self.chambers.masses_kg(self.mech.x)
        self._kernel = KneeKernel(self.mech, self.chambers) \
            if self.use_kernel and kernel_applies(self.mech, self.chambers) else None
        self._dirty = False
        self._clamped = cfg.mechanics == "clamped"
        if self._clamped:
            self.mech.load_N = self.chambers.force()
        # subject
        self.ns = None
        if self.subject is not None:
            mkk = float(self.leg.mass_matrix(cfg.posture_rad)[1, 1])
            self.ns = NervousSystem(self.subject, self.true_model, self.mech,
                                    joints3=cfg.mechanics == "leg3",
                                    posture=cfg.posture_rad, mkk=mkk,
                                    intent_rng=stream(seeds, "intent"))
            self.mech.q_ref = [cfg.posture_rad[0], self.mech.q[1], cfg.posture_rad[2]]
        # sensors, EMG, faults
        measures = cfg.position_measures or dev.sensors.position.measures
        self.sensors = SensorBank(dev, cfg, seeds, measure_knee=cfg.has_leg and measures == "knee")
        self._sensors_update = self.sensors.update
        fs = 1.0 / cfg.control_period_s
        emg_params = self.subject.emg if self.subject is not None else EmgParams()
        n = len(self.emg_muscles)
        self.emg = EmgSynth(emg_params, n, fs, stream(seeds, "emg")) if n else None
        self._emg_idx = [self.true_model.index(m) for m in self.emg_muscles] \
            if (n and self.true_model is not None) else []
        self._emg_lat = cfg.latency_ticks(cfg.daq_latency_s)
        blk = self.emg.block if self.emg else 1
        self._emg_ring_n = blk * (2 + (self._emg_lat + blk) // blk)
        self._emg_ring = [[0.0] * self._emg_ring_n for _ in range(n)]
        self._emg_next = 0       # sample index of the next block to generate
        self._emg_single = n == 1
        self.faults = FaultInjector(self.channels, self.sensors.channel_limits,
                                    stream(seeds, "faults"))
        for spec in tuple(cfg.faults) + tuple(self._extra_faults):
            self.faults.add(spec)
        self._readings = self.sensors.update(0.0, self.mech.load_N, self.chambers.pa,
                                             self.chambers.pb, self.mech.x, self.mech.q[1])
        self._emg_sample(0)
        self._sample: Sample | None = None

    # ------------------------------------------------------------------ faults
    def inject_fault(self, channel: str | FaultSpec, mode: str | None = None,
                     start_s: float = 0.0, duration_s: float | None = None,
                     magnitude: float | None = None, probability: float = 1.0) -> FaultSpec:
        """Add a sensor fault by channel name and time (see :mod:`exoapp.sim.faults`)."""
        spec = channel if isinstance(channel, FaultSpec) else FaultSpec(
            channel, mode, start_s, duration_s, magnitude, probability)
        self.faults.add(spec)
        self._extra_faults.append(spec)
        return spec

    def clear_faults(self, channel: str | None = None) -> None:
        self.faults.clear(channel)
        self._extra_faults = [f for f in self._extra_faults
                              if channel is not None and f.channel != channel]

    # ------------------------------------------------------------------ stepping
    def _substep_count(self, dt: float, limits: tuple[float, float] | None = None) -> int:
        cfg = self.config
        omega, rate = limits or self.mech.omega_max(self.chambers.stiffness())
        h = cfg.max_substep_s
        sf = cfg.stability_factor
        if omega * h > sf:
            h = sf / omega
        if rate * h > sf:
            h = sf / rate
        n = int(math.ceil(dt / h - 1e-9))
        return n if n > 0 else 1

    def _sync(self) -> None:
        """Bring ``mech``/``chambers`` up to date with the fused kernel's state."""
        if self._dirty:
            self._kernel.sync()
            self._dirty = False

    def step(self, command: Command, dt: float) -> None:
        """Advance by ``dt`` seconds with ``command`` held (voltages clamped to 0-10 V,
        NaN -> the safe voltage, as the valve would see it)."""
        if not 0.0 < dt < _INF:
            raise InputError(f"plant step dt must be a positive finite number (s), got {dt!r}")
        self.command = command
        ua, ub = command.valve_a_V, command.valve_b_V
        if not 0.0 <= ua <= 10.0:
            ua = clamp_voltage(ua)
        if not 0.0 <= ub <= 10.0:
            ub = clamp_voltage(ub)
        t = self.t
        ns = self.ns
        kern = self._kernel
        if ns is not None and t >= ns.next_t - 1e-12:
            mech = self.mech
            if kern is not None:          # the knee state straight from the kernel
                S = kern.S
                q = (mech.q[0], S[_I_Q], mech.q[2])
                qd = (0.0, S[_I_W], 0.0)
                pad = -S[_I_B] * S[_I_LOAD]
            else:
                q, qd = mech.q, mech.qd
                pad = -mech._b * mech.load_N if mech.attached else 0.0
            while t >= ns.next_t - 1e-12:
                ns.update(t, q, qd, pad)
                ns.next_t += ns.period
        if kern is not None:
            S = kern.S
            # substep count: re-evaluated every few ticks, and at once on a contact change
            self._resub -= 1
            if self._resub <= 0 or S[_I_CONTACT] is not self._contact or dt != self._dt:
                self._contact, self._dt, self._resub = S[_I_CONTACT], dt, _RESUB_TICKS
                self.substeps = self._substep_count(dt, kern.omega_max())
            n = self.substeps
            kern.run(n, dt / n, ua, ub)
            self._dirty = True
            self.t = t = t + dt
            self.seq = k = self.seq + 1
            self._readings = self._sensors_update(t, S[_I_LOAD], S[_I_PA], S[_I_PB], S[_I_X],
                                                  S[_I_Q])
        else:
            mech, ch = self.mech, self.chambers
            self._resub -= 1
            if self._resub <= 0 or mech.in_contact is not self._contact or dt != self._dt:
                self._contact, self._dt, self._resub = mech.in_contact, dt, _RESUB_TICKS
                self.substeps = self._substep_count(dt)
            n = self.substeps
            h = dt / n
            for _ in range(n):
                x0 = mech.x
                mech.advance(h, ch.pa * ch.aa - ch.pb * ch.ab - ch.patm * ch.arod)
                ch.advance(h, x0, mech.x, ua, ub)
            if self._clamped:          # the clamp reads the piston force at the tick's end
                mech.load_N = ch.force()
            self.t = t = t + dt
            self.seq = k = self.seq + 1
            self._readings = self._sensors_update(t, mech.load_N, ch.pa, ch.pb, mech.x,
                                                  mech.q[1])
        if self.emg is not None:
            if k >= self._emg_next:
                self._emg_generate(k)
            j = (k - self._emg_lat) % self._emg_ring_n
            ring = self._emg_ring
            self._emg_now = (ring[0][j],) if self._emg_single else tuple(r[j] for r in ring)
        self._sample = None

    def _emg_generate(self, k: int) -> None:
        """Synthesize EMG blocks up to sample index ``k`` (activation held per block)."""
        emg = self.emg
        q = self.sensors.quantize_emg
        while k >= self._emg_next:
            if self.ns is not None:
                act = self.ns.activation
                a = [act[i] for i in self._emg_idx]
            else:
                a = [0.0] * len(self.emg_muscles)
            start = self._emg_next % self._emg_ring_n
            for ring, row in zip(self._emg_ring, emg.next_lists(a)):
                ring[start:start + emg.block] = q(row)
            self._emg_next += emg.block

    def _emg_sample(self, k: int) -> None:
        """Make sure EMG sample ``k`` exists; keep the delayed reading in ``_emg_now``."""
        if self.emg is None:
            self._emg_now = ()
            return
        self._emg_generate(k)
        j = (k - self._emg_lat) % self._emg_ring_n
        self._emg_now = tuple(r[j] for r in self._emg_ring)

    def sample(self) -> Sample:
        """The sensor readings at the current time (what the DAQ returns), faults applied."""
        s = self._sample
        if s is not None:
            return s
        v = self._readings
        emg = self._emg_now
        if self.faults.next_start <= self.t:
            vals = list(v) + list(emg)
            self.faults.apply(self.t, vals)
            v, emg = vals, tuple(vals[5:])
        s = _make_sample(self.t, v[0], v[1], v[2], v[3], v[4], emg, self.seq)
        self._sample = s
        return s

    def __repr__(self) -> str:
        subj = self.subject.name if self.subject is not None else "none"
        return (f"SimPlant(device={self.device.name!r}, subject={subj!r}, "
                f"mechanics={self.config.mechanics!r}, t={self.t:.3f} s)")

