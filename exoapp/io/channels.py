"""What crosses the I/O bus: named channels with units, one frozen sample per tick in, one
frozen command per tick out. Every backend (``sim``, ``nidaq``, ``can``) speaks these.

Channel names (SI, absolute pressures):

=====================  =====  ==================================================
channel                unit   meaning
=====================  =====  ==================================================
``valve_a_V``          V      command of the valve on chamber A (cap side)
``valve_b_V``          V      command of the valve on chamber B (rod side)
``pressure_a_Pa``      Pa     chamber A pressure transmitter
``pressure_b_Pa``      Pa     chamber B pressure transmitter
``force_N``            N      load cell in line with the rod (+ = pushing)
``rod_position_m``     m      rod extension from fully retracted (0 .. stroke)
``knee_angle_rad``     rad    knee angle if measured directly (NaN if not)
``emg_<muscle>_V``     V      raw EMG per electrode pair (one per listed muscle)
=====================  =====  ==================================================

Valve voltages follow the Festo MPYE convention (0-10 V, 5 V closed centre, above 5 V
supply -> chamber, below 5 V chamber -> exhaust); see :mod:`exoapp.model.valve`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from exoapp.fastinit import fast_constructor

#: both valves fully to exhaust: both chambers vented, zero actuator force
VENT_VOLTAGE_V = 0.0
#: closed centre of the valves (air trapped, force held)
CENTRE_VOLTAGE_V = 5.0
#: the valves' command range (V)
VALVE_MIN_V = 0.0
VALVE_MAX_V = 10.0

SENSOR_CHANNELS = ("pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m",
                   "knee_angle_rad")
COMMAND_CHANNELS = ("valve_a_V", "valve_b_V")

#: unit of every named channel (EMG channels are ``emg_<muscle>_V``, volts)
CHANNEL_UNITS: dict[str, str] = {
    "valve_a_V": "V", "valve_b_V": "V", "pressure_a_Pa": "Pa", "pressure_b_Pa": "Pa",
    "force_N": "N", "rod_position_m": "m", "knee_angle_rad": "rad",
}


def channel_unit(name: str) -> str:
    """Unit of channel ``name`` (``emg_<muscle>_V`` -> V); KeyError names the channel."""
    if name in CHANNEL_UNITS:
        return CHANNEL_UNITS[name]
    if name.startswith("emg_") and name.endswith("_V"):
        return "V"
    raise KeyError(f"unknown channel {name!r}")


@dataclass(frozen=True, slots=True)
class Sample:
    """One reading of every input channel, taken at ``t_s`` (backend clock, s)."""

    t_s: float
    pressure_a_Pa: float
    pressure_b_Pa: float
    force_N: float
    rod_position_m: float
    knee_angle_rad: float = math.nan
    emg_V: tuple[float, ...] = ()          # raw EMG, order = Backend.emg_muscles
    seq: int = 0                           # backend sample counter (staleness checks)

    def channel(self, name: str) -> float:
        return getattr(self, name)


@dataclass(frozen=True, slots=True)
class Command:
    """Valve voltages for one tick."""

    valve_a_V: float
    valve_b_V: float
    #: why this command is what it is ("controller", "safe", "hold", ...)
    source: str = field(default="controller", compare=False)

    def is_safe(self) -> bool:
        return self.valve_a_V == VENT_VOLTAGE_V and self.valve_b_V == VENT_VOLTAGE_V

    def is_finite(self) -> bool:
        return math.isfinite(self.valve_a_V) and math.isfinite(self.valve_b_V)

    def clamped(self) -> "Command":
        """This command with both voltages clipped to the valves' 0-10 V range."""
        # per tick: conditionals, not min(max()) (the same result, NaN -> 0 V included:
        # max(lo, x) is ``x if x > lo else lo``, min(hi, x) ``x if x < hi else hi``)
        va, vb = self.valve_a_V, self.valve_b_V
        a = va if va > VALVE_MIN_V else VALVE_MIN_V
        a = a if a < VALVE_MAX_V else VALVE_MAX_V
        b = vb if vb > VALVE_MIN_V else VALVE_MIN_V
        b = b if b < VALVE_MAX_V else VALVE_MAX_V
        if a == va and b == vb:
            return self
        return Command(a, b, source=self.source)

    @staticmethod
    def from_effort(effort_V: float, source: str = "controller") -> "Command":
        """The thesis' two-valve split of a signed effort (V) around the 5 V centre:
        positive charges A and vents B, negative the reverse (clipped to 0-10 V)."""
        a = CENTRE_VOLTAGE_V + effort_V      # per tick: clamped as in clamped()
        a = a if a > VALVE_MIN_V else VALVE_MIN_V
        a = a if a < VALVE_MAX_V else VALVE_MAX_V
        b = CENTRE_VOLTAGE_V - effort_V
        b = b if b > VALVE_MIN_V else VALVE_MIN_V
        b = b if b < VALVE_MAX_V else VALVE_MAX_V
        return _make_command(a, b, source)


#: ``Command(a, b, source)`` (positionally), fast: :meth:`Command.from_effort`, once a tick
_make_command = fast_constructor(Command)

SAFE_COMMAND = Command(VENT_VOLTAGE_V, VENT_VOLTAGE_V, source="safe")
