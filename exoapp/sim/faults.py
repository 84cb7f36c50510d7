"""Sensor fault injection by channel name and time.

Channels: ``pressure_a_Pa``, ``pressure_b_Pa``, ``force_N``, ``rod_position_m``,
``knee_angle_rad`` and ``emg_<muscle>_V``. Modes (applied to the *reading*, after the DAQ):

========== ==================================================================================
``stuck``    the reading freezes at its value when the fault starts
``nan``      the reading is NaN
``rail``     the reading sits at the channel's high rail (``magnitude`` < 0: low rail)
``dropout``  lost samples, each with probability ``probability``: a DAQ channel reads its
             open-input value (0 V: 0 N, 0 gauge = atmosphere, 0 V EMG); the tracker's
             channels (serial frames lost) read NaN
``spike``    ``magnitude`` (channel units; default: half the range) added to single samples:
             with the default ``duration_s`` None exactly one sample, else each sample of the
             window with probability ``probability``
``liftoff``  (EMG only) electrode lift-off: large motion artifact and mains pick-up that
             rail the amplifier (``magnitude`` = artifact amplitude in V, default 8 V)
========== ==================================================================================

``duration_s`` None = until cleared (spike: one sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exoapp.errors import ConfigError

__all__ = ["FAULT_MODES", "FaultSpec", "FaultInjector"]

FAULT_MODES = ("stuck", "nan", "rail", "dropout", "spike", "liftoff")
_TRACKER = ("rod_position_m", "knee_angle_rad")


@dataclass(frozen=True)
class FaultSpec:
    """One fault: ``channel``, ``mode`` (see the module doc), from ``start_s`` for
    ``duration_s`` (None: until cleared; spike: one sample)."""

    channel: str
    mode: str
    start_s: float
    duration_s: float | None = None
    magnitude: float | None = None
    probability: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in FAULT_MODES:
            raise ConfigError(f"unknown fault mode {self.mode!r} (modes: "
                              f"{', '.join(FAULT_MODES)})", key="fault.mode", value=self.mode)
        if self.mode == "liftoff" and not self.channel.startswith("emg_"):
            raise ConfigError(f"'liftoff' applies to EMG channels, not {self.channel!r}",
                              key="fault.channel", value=self.channel)
        for k in ("start_s", "duration_s", "magnitude"):
            v = getattr(self, k)
            if v is None and k != "start_s":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"must be a finite number, got {v!r}", key=f"fault.{k}",
                                  value=v)
        if self.duration_s is not None and self.duration_s < 0:
            raise ConfigError("must be >= 0", key="fault.duration_s", value=self.duration_s)
        if not 0.0 < self.probability <= 1.0:
            raise ConfigError("must be in (0, 1]", key="fault.probability",
                              value=self.probability)

    @property
    def end_s(self) -> float:
        return math.inf if self.duration_s is None else self.start_s + self.duration_s


class _Active:
    __slots__ = ("spec", "index", "held", "fired", "lo", "hi", "zero", "tracker")

    def __init__(self, spec, index, lo, hi, zero):
        self.spec, self.index = spec, index
        self.held = None
        self.fired = False
        self.lo, self.hi, self.zero = lo, hi, zero
        self.tracker = spec.channel in _TRACKER


class FaultInjector:
    """Applies :class:`FaultSpec` s to the readings of one plant.

    ``channels`` the reading names in value order; ``limits(name) -> (lo, hi, zero)``;
    ``rng`` a numpy Generator (dropout/spike draws).
    """

    def __init__(self, channels: tuple[str, ...], limits, rng):
        self.channels = tuple(channels)
        self._index = {c: i for i, c in enumerate(self.channels)}
        self._limits = limits
        self._rng = rng
        self._faults: list[_Active] = []
        self.next_start = math.inf

    def add(self, spec: FaultSpec) -> None:
        if spec.channel not in self._index:
            raise ConfigError(f"unknown channel {spec.channel!r} for a fault (channels: "
                              f"{', '.join(self.channels)})", key="fault.channel",
                              value=spec.channel)
        lo, hi, zero = self._limits(spec.channel)
        self._faults.append(_Active(spec, self._index[spec.channel], lo, hi, zero))
        self.next_start = min(f.spec.start_s for f in self._faults)

    def clear(self, channel: str | None = None) -> None:
        self._faults = [f for f in self._faults if channel is not None
                        and f.spec.channel != channel]
        self.next_start = min((f.spec.start_s for f in self._faults), default=math.inf)

    @property
    def specs(self) -> tuple[FaultSpec, ...]:
        return tuple(f.spec for f in self._faults)

    def apply(self, t: float, values: list[float]) -> None:
        """Modify ``values`` (readings at time ``t``) in place."""
        if t < self.next_start:
            return
        for f in self._faults:
            s = f.spec
            if t < s.start_s:
                continue
            i = f.index
            mode = s.mode
            if mode == "spike":
                if s.duration_s is None:
                    if f.fired:
                        continue
                    f.fired = True
                elif t > s.end_s or (s.probability < 1.0
                                     and self._rng.random() >= s.probability):
                    continue
                mag = s.magnitude if s.magnitude is not None else 0.5 * (f.hi - f.lo)
                v = values[i] + mag
                values[i] = f.hi if v > f.hi else f.lo if v < f.lo else v
                continue
            if t > s.end_s:
                continue
            if mode == "stuck":
                if f.held is None:
                    f.held = values[i]
                values[i] = f.held
            elif mode == "nan":
                values[i] = math.nan
            elif mode == "rail":
                values[i] = f.lo if (s.magnitude is not None and s.magnitude < 0) else f.hi
            elif mode == "dropout":
                if s.probability >= 1.0 or self._rng.random() < s.probability:
                    values[i] = math.nan if f.tracker else f.zero
            elif mode == "liftoff":
                amp = 8.0 if s.magnitude is None else s.magnitude
                tt = t - s.start_s
                v = amp * math.sin(2 * math.pi * 0.8 * tt) + 0.3 * amp * math.sin(
                    2 * math.pi * 50.0 * t) + 0.05 * amp * float(self._rng.standard_normal())
                values[i] = f.hi if v > f.hi else f.lo if v < f.lo else v
