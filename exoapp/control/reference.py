"""Force reference sources for the loop: ``value(t_s)`` (N) and ``rate(t_s)`` (N/s).

The loop evaluates the reference at the tick's time; a session replaces the reference
through the loop's command path (never from inside a tick). :func:`make_reference` builds
one from a plain mapping (``{"kind": "sine", ...}``) so a child process can rebuild it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from exoapp.errors import ConfigError

__all__ = ["Reference", "ConstantReference", "SineReference", "StepReference",
           "make_reference"]


class Reference:
    def value(self, t_s: float) -> float:
        raise NotImplementedError

    def rate(self, t_s: float) -> float:
        return math.nan

    def spec(self) -> dict[str, Any]:
        raise NotImplementedError


@dataclass(frozen=True)
class ConstantReference(Reference):
    force_N: float = 0.0

    def value(self, t_s: float) -> float:
        return self.force_N

    def rate(self, t_s: float) -> float:
        return 0.0

    def spec(self) -> dict[str, Any]:
        return {"kind": "constant", "force_N": self.force_N}


@dataclass(frozen=True)
class SineReference(Reference):
    """``mid + amp sin(2 pi f t)`` between ``low_N`` and ``high_N`` (starts at mid, rising).

    ``ramp_s``: the amplitude ramps in linearly over this time (0 = none)."""

    low_N: float
    high_N: float
    freq_Hz: float
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.high_N > self.low_N:
            raise ConfigError(f"high {self.high_N!r} N must exceed low {self.low_N!r} N",
                              key="high", value=self.high_N)
        if not self.freq_Hz > 0:
            raise ConfigError(f"must be > 0 Hz, got {self.freq_Hz!r}", key="freq",
                              value=self.freq_Hz)

    @property
    def mid_N(self) -> float:
        return 0.5 * (self.low_N + self.high_N)

    @property
    def amplitude_N(self) -> float:
        return 0.5 * (self.high_N - self.low_N)

    def _env(self, t_s: float) -> tuple[float, float]:
        if self.ramp_s > 0 and t_s < self.ramp_s:
            return max(0.0, t_s) / self.ramp_s, 1.0 / self.ramp_s if t_s >= 0 else 0.0
        return 1.0, 0.0

    def value(self, t_s: float) -> float:
        e, _ = self._env(t_s)
        return self.mid_N + e * self.amplitude_N * math.sin(2 * math.pi * self.freq_Hz * t_s)

    def rate(self, t_s: float) -> float:
        e, de = self._env(t_s)
        w = 2 * math.pi * self.freq_Hz
        return self.amplitude_N * (e * w * math.cos(w * t_s) + de * math.sin(w * t_s))

    def spec(self) -> dict[str, Any]:
        return {"kind": "sine", "low_N": self.low_N, "high_N": self.high_N,
                "freq_Hz": self.freq_Hz, "ramp_s": self.ramp_s}


@dataclass(frozen=True)
class StepReference(Reference):
    before_N: float
    after_N: float
    t_step_s: float

    def value(self, t_s: float) -> float:
        return self.after_N if t_s >= self.t_step_s else self.before_N

    def rate(self, t_s: float) -> float:
        return 0.0

    def spec(self) -> dict[str, Any]:
        return {"kind": "step", "before_N": self.before_N, "after_N": self.after_N,
                "t_step_s": self.t_step_s}


_KINDS = {"constant": ConstantReference, "sine": SineReference, "step": StepReference}


def make_reference(spec: dict[str, Any] | Reference) -> Reference:
    """A reference from ``{"kind": ..., **fields}`` (or pass a Reference through)."""
    if isinstance(spec, Reference):
        return spec
    data = dict(spec)
    kind = data.pop("kind", None)
    if kind not in _KINDS:
        raise ConfigError(f"unknown reference kind {kind!r}; known: {', '.join(_KINDS)}",
                          key="reference.kind", value=kind)
    try:
        return _KINDS[kind](**data)
    except TypeError as e:
        raise ConfigError(f"reference '{kind}': {e}", key="reference", value=data) from e
