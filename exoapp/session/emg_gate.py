"""The EMG side of a session: every channel's envelope each tick (band-pass, rectify,
low-pass, / MVC: :class:`~exoapp.sim.emg.EnvelopeProcessor`), and the gate that lets
tracking begin: the target muscle's envelope above the set's threshold for the hold time,
once the start load is in. While the session waits on it, a missing (NaN), implausible
(above ``max_frac`` x MVC) or stuck-flat envelope is a fault, not a trigger.
"""

from __future__ import annotations

import math

__all__ = ["EmgGate", "FLAT_TICKS"]

#: ticks of an identical envelope value that make the signal "flat" (stuck)
FLAT_TICKS = 200


class EmgGate:
    """``processors``: {muscle: EnvelopeProcessor} or None (no EMG); ``names`` the
    backend's EMG channels in order; ``target`` the target muscle. After :meth:`update`:
    ``env`` the envelopes (x MVC, NaN where a channel gave none) and ``target_env``."""

    def __init__(self, processors, names, target: str, max_frac: float = 3.0) -> None:
        self.processors = processors
        self.names = tuple(names)
        self.target = self.names.index(target) if target in self.names else None
        self.max_frac = max_frac
        self.env = [0.0] * len(self.names)
        self._flat = 0
        self._prev = None

    @property
    def target_env(self) -> float:
        return self.env[self.target] if self.target is not None else math.nan

    def update(self, raw) -> None:
        """This tick's raw EMG (V, in ``names`` order) into the envelopes."""
        procs = self.processors
        if procs is None:
            return
        env, n = self.env, len(raw)
        for i, name in enumerate(self.names):
            x = raw[i] if i < n else math.nan
            env[i] = procs[name].update_mvc(x) if math.isfinite(x) else math.nan

    def problem(self) -> str | None:
        """What is wrong with the target's envelope while the session waits on it, or None
        (its flat-count runs only while asked)."""
        e = self.target_env
        if not math.isfinite(e):
            return "EMG of the target muscle is missing (NaN): electrode off or no signal"
        if e > self.max_frac:
            return (f"EMG of the target muscle is implausible ({e:.2f} x MVC > "
                    f"{self.max_frac:g}): check the electrodes and the MVC level")
        self._flat = self._flat + 1 if self._prev == e else 0
        self._prev = e
        if self._flat > FLAT_TICKS:
            return "EMG of the target muscle is flat (stuck signal)"
        return None
