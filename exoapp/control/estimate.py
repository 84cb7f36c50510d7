"""State estimates the loop and the supervisor share.

:class:`VelocityEstimator` differentiates a position that may update slower than the loop
(the Polhemus tracker runs at 120 Hz behind a 1 kHz loop): a raw velocity is formed only
when the reading changes, over the time since the previous change, then low-pass filtered
(``tau_s``); if the reading stays unchanged longer than ``hold_s`` the estimate decays to 0.
"""

from __future__ import annotations

import math

__all__ = ["VelocityEstimator"]


class VelocityEstimator:
    def __init__(self, tau_s: float = 0.01, hold_s: float = 0.05) -> None:
        self.tau_s, self.hold_s = tau_s, hold_s
        self.reset()

    def reset(self) -> None:
        self.value = 0.0
        self._x = math.nan
        self._t_change = math.nan
        self._t_last = math.nan

    def update(self, t_s: float, x: float) -> float:
        if not (math.isfinite(x) and math.isfinite(t_s)):
            return self.value
        if math.isnan(self._x):
            self._x, self._t_change, self._t_last = x, t_s, t_s
            return self.value
        dt = t_s - self._t_last
        if dt <= 0.0:
            return self.value
        self._t_last = t_s
        if x != self._x:
            raw = (x - self._x) / (t_s - self._t_change)
            self._x, self._t_change = x, t_s
        elif t_s - self._t_change > self.hold_s:
            raw = 0.0
        else:
            return self.value
        a = dt / (dt + self.tau_s) if self.tau_s > 0 else 1.0
        self.value += a * (raw - self.value)
        return self.value
