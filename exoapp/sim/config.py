"""Configuration of the simulated plant: :class:`PlantConfig` (frozen, validated).

Mechanics modes (``mechanics``)
-------------------------------
``"knee"`` (default, the thesis rig)
    Hip and ankle held by the exoskeleton at ``posture_rad``; one degree of freedom, the
    knee. The rod is kinematically tied to the knee through the linkage; its moving mass
    adds ``m B^2`` to the knee inertia (and ``m B B' qd^2`` to the velocity terms).
``"leg3"``
    The full 3-DOF leg (hip, knee, ankle free, pelvis fixed); the subject holds the hip and
    ankle with its own muscles (delayed feedback plus intrinsic co-contraction impedance).
``"clamped"``
    The rod is clamped at ``clamp_rod_m`` (thesis Fig. 9 force tracking): the chambers have
    fixed volumes, the load cell (between rod and clamp) reads the piston force
    ``Pa Aa - Pb Ab - Patm Arod`` (seal friction carries no load in a clamp). No leg.
    ``clamp_rod_m`` None = the rod length at ``posture_rad``'s knee angle.
``"free_rod"``
    No leg: the rod (moving mass, seal friction, end stops, optional constant external
    load ``free_rod_load_N``) moves freely. Used for stiction/dither tests.

``attach_actuator = False`` (knee/leg3 only) removes the cylinder from the leg: no actuator
force, no rod inertia; the cylinder stays at the initial rod position (energy tests).

Rates and physiology live in the virtual subject (:mod:`exoapp.sim.subject`); sensor ranges
and noise in the device file (``[sensors.*]``), overridable by ``sensor_noise = False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from exoapp.errors import ConfigError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD, STANDARD_GRAVITY

__all__ = ["PlantConfig", "MECHANICS_MODES", "FRICTION_OPTIONS", "POSITION_OPTIONS",
           "SEATED_POSTURE_RAD"]

MECHANICS_MODES = ("knee", "leg3", "clamped", "free_rod")
#: ``device``: the device file's model; ``viscous``: only its viscous part (no stiction,
#: smooth: used by the solve_ivp accuracy check); ``none``: frictionless.
FRICTION_OPTIONS = ("device", "viscous", "none")
#: what the position tracker measures: the knee angle (rod position derived through the
#: linkage) or the rod position (knee angle channel NaN)
POSITION_OPTIONS = ("knee", "rod")
#: seated (thesis rig): hip flexed 90 deg, knee bent 90 deg, ankle neutral
SEATED_POSTURE_RAD = (SEATED_HIP_RAD, -math.pi / 2, SEATED_ANKLE_RAD)


def _fail(key: str, value: object, why: str) -> ConfigError:
    return ConfigError(f"{why}, got {value!r}", key=f"sim.{key}", value=value)


def _num(obj, key: str, *, lo: float | None = None, lo_open: bool = False,
         allow_none: bool = False) -> None:
    v = getattr(obj, key)
    if v is None and allow_none:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _fail(key, v, "must be a finite number")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise _fail(key, v, f"must be {'>' if lo_open else '>='} {lo}")
    object.__setattr__(obj, key, float(v))


@dataclass(frozen=True)
class PlantConfig:
    """Everything about the simulated plant that is not the device or the subject.

    Units SI. ``control_period_s`` is the nominal tick (EMG sample period, latency unit;
    ``step()`` accepts any dt, latencies are rounded to whole nominal ticks).
    ``max_substep_s`` caps the integration substep; the plant takes more substeps when the
    stiff parts (air springs, end stops, range-of-motion stops) need them
    (``omega h <= stability_factor``). ``knee_rom_rad`` None = the device's
    ``limits.knee_min_rad/knee_max_rad`` (the exoskeleton's mechanical stops);
    ``hip_rom_rad``/``ankle_rom_rad`` None = the muscle model's joint ranges (leg3 only).
    ``joint_damping_Nms_rad`` passive joint viscosity; None = the subject's
    (``joints.damping_Nms_rad`` of its anthropometrics file, which the controller's leg
    model shares; the active muscles add their intrinsic damping). ``initial_pressure_*``
    None = atmosphere. ``seed`` seeds every random stream (sensor noise, EMG) together with
    the subject's own seed.
    """

    mechanics: str = "knee"
    attach_actuator: bool = True
    posture_rad: tuple[float, float, float] = SEATED_POSTURE_RAD
    pelvis_angle_rad: float = 0.0
    gravity_mps2: float = STANDARD_GRAVITY
    clamp_rod_m: float | None = None
    free_rod_load_N: float = 0.0
    control_period_s: float = 0.001
    max_substep_s: float = 0.001
    stability_factor: float = 0.3
    joint_damping_Nms_rad: float | None = None
    knee_rom_rad: tuple[float, float] | None = None
    hip_rom_rad: tuple[float, float] | None = None
    ankle_rom_rad: tuple[float, float] | None = None
    rom_stiffness_Nm_rad: float = 2.0e4
    rom_damping_Nms_rad: float = 100.0
    friction: str = "device"
    initial_pressure_a_Pa: float | None = None
    initial_pressure_b_Pa: float | None = None
    initial_spool_V: float = 0.0
    emg_muscles: tuple[str, ...] = ("rectus_femoris",)
    position_measures: str | None = None   # None: the device's sensors.position.measures
    sensor_noise: bool = True
    daq_bits: int = 16
    daq_range_V: float = 10.0
    daq_latency_s: float = 0.001
    seed: int = 0
    faults: tuple = field(default=())

    def __post_init__(self) -> None:
        if self.mechanics not in MECHANICS_MODES:
            raise _fail("mechanics", self.mechanics, f"must be one of {MECHANICS_MODES}")
        if self.friction not in FRICTION_OPTIONS:
            raise _fail("friction", self.friction, f"must be one of {FRICTION_OPTIONS}")
        if self.position_measures is not None and self.position_measures not in POSITION_OPTIONS:
            raise _fail("position_measures", self.position_measures,
                        f"must be one of {POSITION_OPTIONS}")
        post = tuple(self.posture_rad)
        if len(post) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v)
                                     for v in post):
            raise _fail("posture_rad", self.posture_rad, "must be 3 finite angles (rad)")
        object.__setattr__(self, "posture_rad", tuple(float(v) for v in post))
        for k in ("pelvis_angle_rad", "free_rod_load_N"):
            _num(self, k)
        _num(self, "gravity_mps2", lo=0.0)
        for k in ("control_period_s", "max_substep_s", "stability_factor"):
            _num(self, k, lo=0.0, lo_open=True)
        for k in ("rom_stiffness_Nm_rad", "rom_damping_Nms_rad", "daq_latency_s",
                  "daq_range_V"):
            _num(self, k, lo=0.0)
        _num(self, "joint_damping_Nms_rad", lo=0.0, allow_none=True)
        for k in ("clamp_rod_m", "initial_pressure_a_Pa", "initial_pressure_b_Pa"):
            _num(self, k, lo=0.0, allow_none=True)
        _num(self, "initial_spool_V", lo=0.0)
        if self.clamp_rod_m is not None and self.has_leg:
            raise _fail("clamp_rod_m", self.clamp_rod_m, "applies only to mechanics "
                        "'clamped' or 'free_rod' (a leg moves the rod); it would be ignored")
        for k in ("attach_actuator", "sensor_noise"):
            if not isinstance(getattr(self, k), bool):
                raise _fail(k, getattr(self, k), "must be true or false")
        for k in ("knee_rom_rad", "hip_rom_rad", "ankle_rom_rad"):
            r = getattr(self, k)
            if r is None:
                continue
            if len(r) != 2 or not float(r[0]) < float(r[1]):
                raise _fail(k, r, "must be (low, high) with low < high (rad)")
            object.__setattr__(self, k, (float(r[0]), float(r[1])))
        if not isinstance(self.daq_bits, int) or not 8 <= self.daq_bits <= 24:
            raise _fail("daq_bits", self.daq_bits, "must be an integer in [8, 24]")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise _fail("seed", self.seed, "must be a non-negative integer")
        if isinstance(self.emg_muscles, str):
            object.__setattr__(self, "emg_muscles", (self.emg_muscles,))
        object.__setattr__(self, "emg_muscles", tuple(self.emg_muscles))
        object.__setattr__(self, "faults", tuple(self.faults))

    @property
    def has_leg(self) -> bool:
        """True when a leg is simulated (knee, leg3); clamped and free_rod have none."""
        return self.mechanics in ("knee", "leg3")

    def latency_ticks(self, latency_s: float) -> int:
        """A latency (s) in whole nominal control periods."""
        return max(0, int(round(latency_s / self.control_period_s)))
