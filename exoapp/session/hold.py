"""The machine's hold impedance: how the actuator keeps the leg where it is.

In WAIT_EMG, REST and DITHER the session asks for a feedforward force plus an impedance
about a rest point ``x_hold`` on the rod, ``F = F_ff + K (x_hold - x) - D xdot`` (x the
low-pass filtered rod position, xdot the rod velocity), within the protocol's force limit.
Its defaults, 5 kN/m and 800 N s/m, are the stiffest that held: stiffer holds oscillated
with the 90 rad/s force loop and the person's reflexes. The rest point is taken where the
leg is on entering a state (:meth:`capture`); in REST it follows the leg (:meth:`follow`),
so the spring lets go together with the unloading force; with ``spring=False`` (DITHER)
only the damping acts.
"""

from __future__ import annotations

import math


class HoldImpedance:
    """Spring-damper about a rest point on the rod (see the module doc)."""

    def __init__(self, stiffness_N_m: float, damping_N_s_m: float, max_force_N: float):
        self.stiffness_N_m, self.damping_N_s_m = stiffness_N_m, damping_N_s_m
        self.max_force_N = max_force_N
        self.x_hold_m = math.nan

    def capture(self, x_m: float) -> None:
        """Hold about ``x_m`` (NaN: about wherever the rod is at the next :meth:`force`)."""
        self.x_hold_m = x_m

    def follow(self, x_m: float, fraction: float) -> None:
        """Move the rest point ``fraction`` (0..1) of the way to the rod at ``x_m``."""
        if math.isfinite(self.x_hold_m) and math.isfinite(x_m):
            self.x_hold_m += (x_m - self.x_hold_m) * min(1.0, fraction)

    def force(self, feedforward_N: float, x_m: float, v_m_s: float,
              spring: bool = True) -> float:
        """Feedforward plus the impedance, within the force limit (N); the feedforward
        alone if the rod position is unknown."""
        if not math.isfinite(self.x_hold_m) or not spring:
            self.x_hold_m = x_m
        F = feedforward_N + self.stiffness_N_m * (self.x_hold_m - x_m) \
            - self.damping_N_s_m * (v_m_s if math.isfinite(v_m_s) else 0.0)
        lim = self.max_force_N
        if not math.isfinite(F):
            return feedforward_N
        F = -lim if -lim > F else F             # min(max(F, -lim), lim), per tick inline
        return lim if lim < F else F
