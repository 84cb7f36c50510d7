"""The safety supervisor's limits (:class:`SafetyLimits`), and the values sessions and
calibrations on a device use. The supervisor and its causes: :mod:`exoapp.control.safety`
(which re-exports these)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from exoapp.errors import ConfigError

__all__ = ["SafetyLimits", "NO_PRESSURE_S", "SENSOR_STALE_S", "FORCE_MISMATCH_S",
           "stale_ticks_for"]

#: what sessions and calibrations on a device use (the generic supervisor has them off /
#: at one tick): a chamber its valve charges this long must leave the atmosphere (5x the
#: chamber fill time of the thesis' valve, ~0.1 s), and the sensors may go this long
#: without a new sample (a CAN box's frames jitter against the loop's ticks)
NO_PRESSURE_S = 0.5
SENSOR_STALE_S = 0.005
#: ... and the load cell may disagree with the chamber pressures this long
#: (:mod:`exoapp.control.force_check`): a dead cell under a force controller let the
#: sim_rig_pfc's valves take the cylinder from 760 to 1360 N in 20 ms
FORCE_MISMATCH_S = 0.01


def stale_ticks_for(stale_s: float, rate_Hz: float) -> int:
    """``stale_s`` as whole ticks of a ``rate_Hz`` loop (at least one)."""
    return max(1, math.ceil(stale_s * rate_Hz - 1e-9))



@dataclass(frozen=True)
class SafetyLimits:
    """Limits of the supervisor (SI; ``None`` disables a check).

    Device limits: ``max_force_N`` on |force|; ``max_pressure_Pa`` (absolute) on each
    chamber; rod range ``rod_min_m``..``rod_max_m``; knee range ``knee_min_rad``..
    ``knee_max_rad`` (checked when the knee is measured or, given the linkage, derived from
    the rod); ``max_rod_velocity_m_s``,
    ``max_knee_velocity_rad_s``. Sensor plausibility (transducer ranges):
    ``pressure_range_Pa``, ``force_range_N``, ``rod_range_m``. Staleness: ``stale_ticks``
    consecutive samples whose ``seq`` or ``t_s`` did not advance; stuck: ``stuck_ticks``
    bit-identical values of pressure/force while the valves are commanded (0 = off).
    Timing: ``max_lateness_s`` tick-start lateness, ``plugin_budget_s`` controller time.
    """

    max_force_N: float | None = 450.0
    max_pressure_Pa: float | None = 8.5e5
    rod_min_m: float | None = -0.005
    rod_max_m: float | None = 0.20
    knee_min_rad: float | None = -2.2
    knee_max_rad: float | None = 0.1
    max_rod_velocity_m_s: float | None = 1.0
    max_knee_velocity_rad_s: float | None = 6.0
    pressure_range_Pa: tuple[float, float] | None = (0.0, 1.2e6)
    force_range_N: tuple[float, float] | None = (-2000.0, 2000.0)
    rod_range_m: tuple[float, float] | None = (-0.05, 0.5)
    stale_ticks: int = 1
    stuck_ticks: int = 0
    #: the pressure response check (``no_pressure``; 0 = off): its time, the valve voltage
    #: that counts as charging, how far above ``atmosphere_Pa`` the pressure must get
    no_pressure_s: float = 0.0
    charging_V: float = 8.0
    no_pressure_Pa: float = 1.0e4
    atmosphere_Pa: float = 101325.0
    #: the load cell against the chamber pressures (``force_mismatch``,
    #: :mod:`exoapp.control.force_check`; off without the piston's areas (A_a, A_b,
    #: A_rod) or with ``force_mismatch_s`` 0): the difference allowed (N, plus a fraction
    #: of the pressures' force, plus N per m/s of rod velocity), for how long, and how far
    #: inside the rod limits the ends of the stroke are left out
    chamber_areas_m2: tuple[float, float, float] | None = None
    force_mismatch_N: float = 150.0
    force_mismatch_frac: float = 0.25
    force_mismatch_N_s_m: float = 0.0
    force_mismatch_s: float = 0.0
    end_margin_m: float = 0.015
    max_lateness_s: float | None = 0.005
    plugin_budget_s: float | None = 0.002
    velocity_filter_s: float = 0.005

    @classmethod
    def for_device(cls, device=None, **overrides) -> "SafetyLimits":
        """Limits from a device (:class:`exoapp.model.device.Device`, a shipped name or a
        file; None = the default device): its force/pressure limits and knee range, the rod
        within the stroke (+-5 mm), the transducers' ranges."""
        from exoapp.model.device import Device, load_device
        dev = device if isinstance(device, Device) else load_device(device)
        lim, sen = dev.limits, dev.sensors
        patm = dev.supply.atmosphere_Pa
        lc = sen.load_cell.range_N
        cyl = dev.cylinder
        stroke = cyl.stroke_m
        fr = dev.friction
        # the seals' breakaway, 1 % of range error on each pressure sensor over the piston,
        # the load cell's noise, 50 N more
        mismatch = (fr.stiction_N + 0.02 * sen.pressure.range_Pa_gauge * cyl.area_a_m2
                    + 5.0 * sen.load_cell.noise_N + 50.0)
        values = dict(
            max_force_N=lim.max_force_N, max_pressure_Pa=lim.max_pressure_Pa,
            rod_min_m=-0.005, rod_max_m=stroke + 0.005,
            knee_min_rad=lim.knee_min_rad - 0.05, knee_max_rad=lim.knee_max_rad + 0.05,
            pressure_range_Pa=(0.0, patm + 1.05 * sen.pressure.range_Pa_gauge),
            force_range_N=(-1.05 * lc, 1.05 * lc), rod_range_m=(-0.05, stroke + 0.05),
            atmosphere_Pa=patm,
            chamber_areas_m2=(cyl.area_a_m2, cyl.area_b_m2, cyl.area_rod_m2),
            force_mismatch_N=mismatch, force_mismatch_N_s_m=fr.viscous_N_s_m)
        values.update(overrides)
        return cls(**values)

    @classmethod
    def for_running(cls, device, rate_Hz: float, stale_s: float = SENSOR_STALE_S,
                    **overrides) -> "SafetyLimits":
        """:meth:`for_device`, plus what a loop that drives the device uses (a session, a
        calibration, ``track``): the sensors may go ``stale_s`` without a new sample (as
        ticks of ``rate_Hz``), the chambers must answer the valves
        (:data:`NO_PRESSURE_S`) and the load cell agree with them
        (:data:`FORCE_MISMATCH_S`)."""
        values = dict(stale_ticks=stale_ticks_for(stale_s, rate_Hz),
                      no_pressure_s=NO_PRESSURE_S, force_mismatch_s=FORCE_MISMATCH_S)
        values.update(overrides)
        return cls.for_device(device, **values)

    def __post_init__(self) -> None:
        for key in ("max_force_N", "max_pressure_Pa", "max_rod_velocity_m_s",
                    "max_knee_velocity_rad_s", "max_lateness_s", "plugin_budget_s"):
            v = getattr(self, key)
            if v is not None and not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"must be > 0 or None, got {v!r}", key=key, value=v)
        for key in ("no_pressure_s", "charging_V", "no_pressure_Pa", "atmosphere_Pa",
                    "force_mismatch_N", "force_mismatch_frac", "force_mismatch_N_s_m",
                    "force_mismatch_s", "end_margin_m"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"must be a number >= 0, got {v!r}", key=key, value=v)
        for key in ("stale_ticks", "stuck_ticks"):
            v = getattr(self, key)
            if not isinstance(v, int) or v < 0:
                raise ConfigError(f"must be an integer >= 0, got {v!r}", key=key, value=v)

    @classmethod
    def from_mapping(cls, data: dict, file: str | None = None) -> "SafetyLimits":
        known = set(cls.__dataclass_fields__)
        for k in data:
            if k not in known:
                raise ConfigError("unknown safety limit", file=file, key=k, value=data[k])
        conv = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**conv)
