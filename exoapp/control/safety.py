"""Safety supervisor: sits between every controller and ``backend.write()``.

The loop calls :meth:`SafetySupervisor.filter` itself on every tick, with the sample, the
controller's command (``None`` if the plugin raised) and the tick's timing; plugins never
see the backend or the supervisor. On any violation the supervisor returns the safe
command (both chambers vented = zero actuator force, :data:`SAFE_COMMAND`) *in that same
tick*, latches a :class:`Fault` naming its cause, and keeps returning the safe command until
an operator calls :meth:`reset`.

Causes (``Fault.cause``, checked in this order):

============== ================================================================
plugin_error   a plugin raised: the controller, or the session's planner or profile
               (who, and the exception, are in the message)
plugin_output  the controller returned no command or a non-finite one
plugin_budget  the controller ran past ``plugin_budget_s``
overrun        the tick started more than ``max_lateness_s`` after its deadline
sensor_nonfinite a required channel is NaN/inf (knee angle may be NaN = not measured)
sensor_stale   the sample counter or its time did not advance for ``stale_ticks``
sensor_stuck   a channel bit-identical for ``stuck_ticks`` ticks while commanding
no_pressure    a chamber's valve commanded charging (at least ``charging_V``) for
               ``no_pressure_s`` while its pressure stayed within ``no_pressure_Pa`` of
               the atmosphere: no supply, or a dead pressure sensor (0 = off)
sensor_range   a reading outside its transducer's range (implausible)
force_limit    |force| above ``max_force_N``
pressure_limit a chamber above ``max_pressure_Pa``
range_of_motion rod or knee outside the allowed range
velocity_limit |rod velocity| or |knee velocity| above its limit
force_mismatch the load cell and the chamber pressures disagree for ``force_mismatch_s``
               away from the stroke's ends: a dead load cell (or pressure sensor)
               (:mod:`exoapp.control.force_check`; 0 = off)
watchdog       no tick completed for ``watchdog_s`` (set by the loop's watchdog)
external       :meth:`trip` called by the operator/session (e.g. a stop button)
signal         SIGINT/SIGTERM/SIGHUP reached the loop (set by the loop on its way out)
backend_io     the backend failed to read/write (set by the loop on its way out)
============== ================================================================

The knee checks (range of motion, velocity) use the knee channel; when the knee is not
measured (NaN: a rod position sensor) and the supervisor was given the device's
``linkage``, they use the knee the rod position gives through it.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from exoapp.control.estimate import VelocityEstimator
from exoapp.control.force_check import ForceCheck
from exoapp.control.safety_limits import (FORCE_MISMATCH_S, NO_PRESSURE_S, SENSOR_STALE_S,
                                          SafetyLimits, stale_ticks_for)
from exoapp.errors import SafetyFault
from exoapp.io.channels import SAFE_COMMAND, VALVE_MAX_V, Command, Sample

__all__ = ["SafetyLimits", "Fault", "SafetySupervisor", "CAUSES", "cause_code",
           "loggable", "NO_PRESSURE_S", "SENSOR_STALE_S", "FORCE_MISMATCH_S",
           "stale_ticks_for"]

CAUSES = ("plugin_error", "plugin_output", "plugin_budget", "overrun", "sensor_nonfinite",
          "sensor_stale", "sensor_range", "sensor_stuck", "force_limit", "pressure_limit",
          "range_of_motion", "velocity_limit", "watchdog", "external", "signal", "backend_io",
          "no_pressure", "force_mismatch")   # new causes at the end: a recording's codes
#                                              keep their meaning
_CODE = {c: i + 1 for i, c in enumerate(CAUSES)}

def cause_code(cause: str | None) -> int:
    """Integer code of ``cause`` for the recorder (0 = no fault)."""
    return 0 if cause is None else _CODE.get(cause, len(CAUSES) + 1)


@dataclass(frozen=True)
class Fault:
    """A latched fault. ``t_s``/``seq``: the sample's time on the backend's clock (the
    simulator's runs on through calibration and sessions) and number; ``loop_t_s``: the
    control loop's time of the tick, named ``time_base`` (a session's loop time is the
    session time of its events and samples). NaN / -1 where there was no tick."""

    cause: str
    message: str
    t_s: float
    seq: int
    loop_t_s: float = math.nan
    time_base: str = "loop"

    def as_error(self) -> SafetyFault:
        return SafetyFault(self.cause, self.message)

    def __str__(self) -> str:
        # the loop's time first (the time base of the session's events and samples), the
        # backend's clock labelled as such; a fault latched outside a tick has neither
        where = []
        if math.isfinite(self.loop_t_s):
            where.append(f"{self.time_base} t={self.loop_t_s:.3f} s")
        if self.seq >= 0 and math.isfinite(self.t_s):
            where.append(f"sample {self.seq} at backend clock t={self.t_s:.4f} s")
        return f"{self.cause}: {self.message}" + (f" ({'; '.join(where)})" if where else "")


#: channels that must be finite (SafetySupervisor._check tests them by name too, per tick:
#: keep both in step)
_REQUIRED = ("t_s", "pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m")


def _is_plain(cmd) -> bool:
    """A plain :class:`Command` of two plain floats (what reaches the bus)."""
    return (type(cmd) is Command and type(cmd.valve_a_V) is float
            and type(cmd.valve_b_V) is float)


def loggable(cmd) -> Command | None:
    """What a controller returned, for the tick's record: itself when a plain Command of
    floats, else a plain copy when its voltages are real numbers, else None (not a
    Command, or voltages a log cannot hold: the record shows NaN)."""
    if _is_plain(cmd):
        return cmd
    if not isinstance(cmd, Command):
        return None
    try:
        c = _plain(cmd)
    except (Exception, SystemExit):
        return None
    return c if _is_plain(c) else None


def _plain(cmd: Command) -> Command:
    """``cmd`` as a plain :class:`Command` of floats; a voltage that is not a real number
    (a string, a bool, an array) is kept as it is, for the check to refuse by name."""
    def num(v):
        if isinstance(v, numbers.Real) and not isinstance(v, bool):
            try:
                return float(v)
            except (TypeError, ValueError, OverflowError):
                return v
        return v

    return Command(num(cmd.valve_a_V), num(cmd.valve_b_V), source=str(cmd.source))


class SafetySupervisor:
    """Latching safety filter (see the module doc)."""

    def __init__(self, limits: SafetyLimits | None = None, linkage=None,
                 time_base: str = "loop") -> None:
        self.limits = limits or SafetyLimits()
        self.linkage = linkage
        #: what a fault calls the loop's time (a session's supervisor: "session")
        self.time_base = time_base
        self.fault: Fault | None = None
        self.history: list[Fault] = []
        self._clear_memory()

    def _knee(self, s) -> float:
        """The knee angle measured, else derived from the rod through the linkage."""
        k = s.knee_angle_rad
        if math.isfinite(k) or self.linkage is None or not math.isfinite(s.rod_position_m):
            return k
        return self.linkage.knee_angle(s.rod_position_m, clamp=True)

    def _clear_memory(self) -> None:
        self._last: Sample | None = None
        self._stale = 0
        self._stuck = 0
        self._charging_since = [math.nan, math.nan]   # chamber a, b: t_s, NaN = not
        self._charging = False                         # either one is
        self._rod_v = VelocityEstimator(self.limits.velocity_filter_s)
        lim = self.limits
        self._force = ForceCheck(lim) if lim.chamber_areas_m2 is not None \
            and lim.force_mismatch_s > 0 else None
        self._knee_v = VelocityEstimator(self.limits.velocity_filter_s)
        self.rod_velocity_m_s = 0.0
        self.knee_velocity_rad_s = 0.0

    # ------------------------------------------------------------------ public
    @property
    def latched(self) -> bool:
        return self.fault is not None

    def trip(self, cause: str, message: str, t_s: float = math.nan, seq: int = -1,
             loop_t_s: float = math.nan) -> Fault:
        """Latch a fault (first cause wins until reset); returns the latched fault.
        ``t_s``/``seq``: the sample's (backend clock); ``loop_t_s``: the loop's time."""
        if self.fault is None:
            self.fault = Fault(cause, message, t_s, seq, loop_t_s, self.time_base)
            self.history.append(self.fault)
        return self.fault

    def reset(self) -> None:
        """Operator reset: clear the latch and the sensor memory (a cause still present
        trips again on the next tick)."""
        self.fault = None
        self._clear_memory()

    def filter(self, sample: Sample, command: Command | None, *, lateness_s: float = 0.0,
               plugin_elapsed_s: float = 0.0,
               plugin_error: BaseException | None = None,
               loop_t_s: float = math.nan, error_source: str = "controller") -> Command:
        """The command to write this tick: ``command`` if everything is in bounds (its
        voltages clamped to the valves' 0..10 V), else the safe command (and a latched
        fault, at the loop's time ``loop_t_s``). ``error_source`` names who raised
        ``plugin_error`` in the fault's message."""
        if isinstance(command, Command) and not _is_plain(command):
            # what goes on is a plain Command of plain floats built here: a plugin's
            # subclass (its own clamped(), say) or odd number types never reach the bus
            try:
                command = _plain(command)
            except (Exception, SystemExit) as e:   # a subclass's attribute raising
                command, plugin_error = None, plugin_error or e
        if plugin_error is not None:
            problem = ("plugin_error", f"{error_source} raised "
                                       f"{type(plugin_error).__name__}: {plugin_error}")
        else:
            problem = self._check(sample, command, lateness_s, plugin_elapsed_s)
        if problem is not None:
            self.trip(problem[0], problem[1], sample.t_s, sample.seq, loop_t_s)
        if self.fault is not None:
            return SAFE_COMMAND
        a, b = command.valve_a_V, command.valve_b_V   # type: ignore[union-attr]
        if not (0.0 <= a <= VALVE_MAX_V and 0.0 <= b <= VALVE_MAX_V):
            # a plugin's own step() skipped the base class's clamp: what is written (and
            # recorded) is what the valves can take
            return command.clamped()  # type: ignore[union-attr]
        return command  # type: ignore[return-value]

    # ------------------------------------------------------------------ checks
    def _check(self, s: Sample, cmd: Command | None, lateness: float,
               elapsed: float) -> tuple[str, str] | None:
        lim = self.limits
        isfinite = math.isfinite
        # per tick: _is_plain(cmd) and cmd.is_finite() inline (the messages only off it)
        if not (type(cmd) is Command and type(cmd.valve_a_V) is float
                and type(cmd.valve_b_V) is float):
            if cmd is None or not isinstance(cmd, Command):
                return "plugin_output", f"controller returned {type(cmd).__name__}"
            return "plugin_output", (f"command voltages are not numbers: valve_a_V="
                                     f"{cmd.valve_a_V!r}, valve_b_V={cmd.valve_b_V!r}")
        if not (isfinite(cmd.valve_a_V) and isfinite(cmd.valve_b_V)):
            return "plugin_output", (f"non-finite command valve_a_V={cmd.valve_a_V!r}, "
                                     f"valve_b_V={cmd.valve_b_V!r}")
        if lim.plugin_budget_s is not None and elapsed > lim.plugin_budget_s:
            return "plugin_budget", (f"controller took {elapsed * 1e3:.3f} ms > budget "
                                     f"{lim.plugin_budget_s * 1e3:.3f} ms")
        if lim.max_lateness_s is not None and lateness > lim.max_lateness_s:
            return "overrun", (f"tick started {lateness * 1e3:.3f} ms late > "
                               f"{lim.max_lateness_s * 1e3:.3f} ms")
        # per tick: the channels of _REQUIRED by name (the loop only to name a bad one)
        if not (isfinite(s.t_s) and isfinite(s.pressure_a_Pa) and isfinite(s.pressure_b_Pa)
                and isfinite(s.force_N) and isfinite(s.rod_position_m)):
            for ch in _REQUIRED:
                v = getattr(s, ch)
                if not isfinite(v):
                    return "sensor_nonfinite", f"channel '{ch}' value {v!r}"
        if math.isinf(s.knee_angle_rad):
            return "sensor_nonfinite", f"channel 'knee_angle_rad' value {s.knee_angle_rad!r}"
        knee = self._knee(s)                 # measured, or from the rod (once a tick)
        problem = self._check_stale_and_stuck(s, cmd, knee)
        if problem is None:
            problem = self._check_ranges(s, knee)
        if problem is None and self._force is not None:
            problem = self._force.update(s, self.rod_velocity_m_s)
        self._last = s
        return problem

    def _check_stale_and_stuck(self, s: Sample, cmd: Command,
                               knee: float) -> tuple[str, str] | None:
        lim, last = self.limits, self._last
        if last is None:
            return None
        if s.seq <= last.seq or s.t_s <= last.t_s:
            self._stale += 1
            if lim.stale_ticks and self._stale >= lim.stale_ticks:
                return "sensor_stale", (f"sample seq {s.seq} / t_s {s.t_s!r} did not "
                                        f"advance (previous seq {last.seq}, t_s "
                                        f"{last.t_s!r}) for {self._stale} tick(s)")
            return None
        self._stale = 0
        self.rod_velocity_m_s = self._rod_v.update(s.t_s, s.rod_position_m)
        self.knee_velocity_rad_s = self._knee_v.update(s.t_s, knee)
        if lim.stuck_ticks:
            same = (s.pressure_a_Pa == last.pressure_a_Pa
                    and s.pressure_b_Pa == last.pressure_b_Pa and s.force_N == last.force_N)
            self._stuck = self._stuck + 1 if (same and not cmd.is_safe()) else 0
            if self._stuck >= lim.stuck_ticks:
                return "sensor_stuck", (f"channels 'pressure_a_Pa', 'pressure_b_Pa', "
                                        f"'force_N' unchanged for {self._stuck} ticks "
                                        f"while commanding")
        if lim.no_pressure_s and (cmd.valve_a_V >= lim.charging_V or cmd.valve_b_V >=
                                  lim.charging_V or self._charging):
            return self._check_pressure_response(s, cmd)
        return None

    def _check_pressure_response(self, s: Sample, cmd: Command) -> tuple[str, str] | None:
        """A valve charging its chamber for ``no_pressure_s`` while the chamber stays at
        atmosphere: the supply is off, or the pressure sensor is dead (a dead load cell
        then lets the controller hold the valve open: full supply force unseen)."""
        lim, since = self.limits, self._charging_since
        flat = lim.atmosphere_Pa + lim.no_pressure_Pa
        self._charging = False
        for i, (v, p, ch) in enumerate(((cmd.valve_a_V, s.pressure_a_Pa, "a"),
                                        (cmd.valve_b_V, s.pressure_b_Pa, "b"))):
            if v >= lim.charging_V and p < flat:
                t0 = since[i]
                self._charging = True
                if t0 != t0:               # NaN: starts now
                    since[i] = s.t_s
                elif s.t_s - t0 >= lim.no_pressure_s:
                    return "no_pressure", (
                        f"valve {ch} commanded charging ({v:.1f} V) for {s.t_s - t0:.2f} s "
                        f"but channel 'pressure_{ch}_Pa' stayed at {p:.0f} Pa (within "
                        f"{lim.no_pressure_Pa:g} Pa of the atmosphere): no supply "
                        f"pressure, or a dead pressure sensor")
            else:
                since[i] = math.nan
        return None

    def _check_ranges(self, s: Sample, knee: float) -> tuple[str, str] | None:
        lim = self.limits
        if lim.pressure_range_Pa is not None:
            lo, hi = lim.pressure_range_Pa
            # per tick: both channels by name first (the loop only to name a bad one)
            if not (lo <= s.pressure_a_Pa <= hi and lo <= s.pressure_b_Pa <= hi):
                for ch in ("pressure_a_Pa", "pressure_b_Pa"):
                    v = getattr(s, ch)
                    if not lo <= v <= hi:
                        return "sensor_range", (f"channel '{ch}' value {v!r} outside "
                                                f"[{lo}, {hi}]")
        if lim.force_range_N is not None:
            lo, hi = lim.force_range_N
            if not lo <= s.force_N <= hi:
                return "sensor_range", f"channel 'force_N' value {s.force_N!r} outside " \
                                       f"[{lo}, {hi}]"
        if lim.rod_range_m is not None:
            lo, hi = lim.rod_range_m
            if not lo <= s.rod_position_m <= hi:
                return "sensor_range", (f"channel 'rod_position_m' value "
                                        f"{s.rod_position_m!r} outside [{lo}, {hi}]")
        if lim.max_force_N is not None and abs(s.force_N) > lim.max_force_N:
            return "force_limit", (f"channel 'force_N' value {s.force_N:.1f} beyond "
                                   f"+-{lim.max_force_N}")
        if lim.max_pressure_Pa is not None and (s.pressure_a_Pa > lim.max_pressure_Pa
                                                or s.pressure_b_Pa > lim.max_pressure_Pa):
            for ch in ("pressure_a_Pa", "pressure_b_Pa"):
                v = getattr(s, ch)
                if v > lim.max_pressure_Pa:
                    return "pressure_limit", (f"channel '{ch}' value {v:.0f} above "
                                              f"{lim.max_pressure_Pa:.0f}")
        if lim.rod_min_m is not None and s.rod_position_m < lim.rod_min_m or \
                lim.rod_max_m is not None and s.rod_position_m > lim.rod_max_m:
            return "range_of_motion", (f"channel 'rod_position_m' value "
                                       f"{s.rod_position_m!r} outside [{lim.rod_min_m}, "
                                       f"{lim.rod_max_m}]")
        k = knee
        if math.isfinite(k) and (lim.knee_min_rad is not None and k < lim.knee_min_rad
                                 or lim.knee_max_rad is not None and k > lim.knee_max_rad):
            what = ("channel 'knee_angle_rad' value" if math.isfinite(s.knee_angle_rad)
                    else f"knee from channel 'rod_position_m' ({s.rod_position_m!r} m)")
            return "range_of_motion", (f"{what} {k!r} outside "
                                       f"[{lim.knee_min_rad}, {lim.knee_max_rad}]")
        if lim.max_rod_velocity_m_s is not None and \
                abs(self.rod_velocity_m_s) > lim.max_rod_velocity_m_s:
            return "velocity_limit", (f"rod velocity {self.rod_velocity_m_s:.3f} m/s beyond "
                                      f"+-{lim.max_rod_velocity_m_s}")
        if lim.max_knee_velocity_rad_s is not None and \
                abs(self.knee_velocity_rad_s) > lim.max_knee_velocity_rad_s:
            return "velocity_limit", (f"knee velocity {self.knee_velocity_rad_s:.3f} rad/s "
                                      f"beyond +-{lim.max_knee_velocity_rad_s}")
        return None
