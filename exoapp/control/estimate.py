"""State estimates the loop and the supervisor share.

:class:`VelocityEstimator` differentiates a position that may update slower than the loop
(the Polhemus tracker runs at 120 Hz behind a 1 kHz loop): a raw velocity is formed only
when the reading changes, over the time since the previous change, then low-pass filtered
with time constant ``tau_s`` *in time*: each update's weight is ``span / (span + tau_s)``
with ``span`` the time that raw velocity covers (not the loop tick, which would stretch
the filter by the sensor-to-loop period ratio: 4-8x for the tracker); if the reading stays
unchanged longer than ``hold_s`` the estimate decays to 0.

:class:`PositionPredictor` undoes the same sensor's delay for a planner that needs the
position *now*: a reading that arrived ``age`` seconds ago (the tracker holds it between its
updates) was taken ``latency_s`` before it arrived, so the position now is about
``x + v (age + latency_s)``. At 0.6 rad/s of knee speed the Polhemus' 4 ms latency plus
half its 8.3 ms update period is ~5 mrad of lag, which moves a Table 4 force target by a
few percent (the desired torque changes ~100 N m per rad over the range).

:class:`KneeEstimator` is what a session plans with: the knee now (measured and predicted,
or derived from the rod through the linkage), its velocity from the rod's, the direction
of motion, and a low-passed rod position for a hold.
"""

from __future__ import annotations

import math

__all__ = ["VelocityEstimator", "PositionPredictor", "KneeEstimator"]


class VelocityEstimator:
    def __init__(self, tau_s: float = 0.01, hold_s: float = 0.05) -> None:
        self.tau_s, self.hold_s = tau_s, hold_s
        self.reset()

    def reset(self) -> None:
        self.value = 0.0
        self._x = math.nan
        self._t_change = math.nan
        self._t_last = math.nan
        self._t_filter = math.nan

    def update(self, t_s: float, x: float) -> float:
        isfinite = math.isfinite           # three calls a tick: locals
        if not (isfinite(x) and isfinite(t_s)):
            return self.value
        x0 = self._x
        if x0 != x0:                       # NaN: the first reading
            self._x = x
            self._t_change = self._t_last = self._t_filter = t_s
            return self.value
        if t_s <= self._t_last:
            return self.value
        self._t_last = t_s
        if x != x0:
            raw = (x - x0) / (t_s - self._t_change)
            self._x, self._t_change = x, t_s
        elif t_s - self._t_change > self.hold_s:
            raw = 0.0
        else:
            return self.value
        span = t_s - self._t_filter          # the time since the filter last moved
        self._t_filter = t_s
        a = span / (span + self.tau_s) if self.tau_s > 0 else 1.0
        self.value += a * (raw - self.value)
        return self.value


class PositionPredictor:
    """``x + v (age + latency_s)``, the age (time since the reading last changed) capped at
    ``max_age_s`` so a stuck or stopped sensor is not extrapolated without bound."""

    def __init__(self, latency_s: float = 0.0, max_age_s: float = 0.02) -> None:
        if not (latency_s >= 0.0 and max_age_s >= 0.0):
            raise ValueError(f"latency_s and max_age_s must be >= 0, got {latency_s!r}, "
                             f"{max_age_s!r}")
        self.latency_s, self.max_age_s = float(latency_s), float(max_age_s)
        self.reset()

    def reset(self) -> None:
        self._x = math.nan
        self._t_change = math.nan

    def update(self, t_s: float, x: float, v: float) -> float:
        if not math.isfinite(x):
            return x
        if x != self._x or not math.isfinite(self._t_change):
            self._x, self._t_change = x, t_s
        if not math.isfinite(v):
            return x
        age = t_s - self._t_change if math.isfinite(t_s) else 0.0
        # min(max(age, 0), max_age) per tick as conditionals (max(a, b) is ``b if b > a
        # else a``, min(a, b) ``b if b < a else a``: the same result, NaN included)
        age = 0.0 if 0.0 > age else age
        m = self.max_age_s
        age = m if m < age else age
        return x + v * (age + self.latency_s)


class KneeEstimator:
    """Knee state for a planner, from a sample and the loop's rod velocity (module doc).

    ``linkage`` the device's (:class:`~exoapp.model.linkage.KneeLinkage`); ``sensor`` its
    position sensor spec (latency, rate); ``hold_filter_s`` the rod position's low-pass for
    a hold; ``still_rad_s`` the knee speed below which the direction is 0 (still). After
    :meth:`update`: ``knee_rad``, ``knee_velocity_rad_s`` (NaN if unknown), ``direction``
    (+1 extending, -1 flexing, 0), ``rod_filtered_m``.
    """

    def __init__(self, linkage, sensor, hold_filter_s: float = 0.02,
                 still_rad_s: float = 0.05) -> None:
        self.link, self.hold_filter_s, self.still_rad_s = linkage, hold_filter_s, still_rad_s
        self._predict = PositionPredictor(sensor.latency_s, 1.5 / sensor.rate_Hz)
        self.knee_rad = self.knee_velocity_rad_s = math.nan
        self.rod_filtered_m = self._t_prev = math.nan
        self.direction = 0

    def update(self, s, rod_v: float) -> None:
        k = s.knee_angle_rad
        if math.isfinite(k):                 # a knee-angle sensor: last tick's knee speed
            kv = self.knee_velocity_rad_s
            k = self._predict.update(s.t_s, k, kv if math.isfinite(kv) else 0.0)
        else:
            x = self._predict.update(s.t_s, s.rod_position_m, rod_v)
            k = self.link.knee_angle(x, clamp=True) if math.isfinite(x) else math.nan
        self.knee_rad = k
        x = s.rod_position_m
        if math.isfinite(x):
            if not math.isfinite(self.rod_filtered_m):
                self.rod_filtered_m = x
            if math.isfinite(self._t_prev):      # max(0, t - t_prev), per tick inline
                dt = s.t_s - self._t_prev
                dt = dt if dt > 0.0 else 0.0
            else:
                dt = 0.0
            a = dt / (dt + self.hold_filter_s) if self.hold_filter_s > 0 else 1.0
            self.rod_filtered_m += a * (x - self.rod_filtered_m)
        self._t_prev = s.t_s
        v = self.link.knee_velocity(k, rod_v) if math.isfinite(k) and math.isfinite(rod_v) \
            else math.nan
        self.knee_velocity_rad_s = v
        self.direction = 0 if not math.isfinite(v) or abs(v) < self.still_rad_s \
            else (1 if v > 0 else -1)
