"""Knee linkage: cylinder rod length, knee angle and moment arm (thesis Eq. 18-19).

This module owns the cylinder/knee sign conventions of ``docs/conventions.md``:

* The cylinder is pinned to the thigh at ``l1_m`` from the knee pivot and to the shank at
  ``l2_m`` from it (both on the segment axes). ``l3_m`` is the pin-to-pin length of the
  fully retracted cylinder.
* The included angle at the knee between the two attachment lines is
  ``thetaC = pi + knee`` (knee 0 = straight leg, -pi/2 = bent 90 degrees; flexion is
  negative). With the leg straight the pins are collinear with the pivot (thetaC = pi): the
  cylinder spans the *back* (flexion side) of the knee.
* Pin distance (law of cosines) ``D = sqrt(l1^2 + l2^2 - 2 l1 l2 cos(thetaC))`` and rod
  extension ``X = D - l3`` (Eq. 18), measured from fully retracted: 0 <= X <= stroke.
  X grows as the knee extends.
* Moment arm ``B = dX/dknee = l1 l2 sin(thetaC) / D = -l1 l2 sin(knee) / D`` (> 0 for knee
  in (-pi, 0)). Erratum 4: the thesis' printed Xdot mixes sin(knee) and thetaC; here B is
  derived from X(thetaC) directly (dthetaC/dknee = 1). It equals the thesis' Eq. 19
  ``l2 sin(acos((l2^2 + (l3+X)^2 - l1^2) / (2 l2 (l3+X))))`` (the perpendicular distance
  from the pivot to the cylinder axis), see :meth:`KneeLinkage.moment_arm_law_of_cosines`.
* Cylinder force ``F`` > 0 pushes (extends the rod). The generalized knee force is
  ``Q = B F``; in the joint-torque convention (positive = knee flexion, clockwise)
  ``tau_actuator_knee = -B F``: pushing extends the knee, pulling flexes it and so loads the
  knee extensors (the rectus femoris exercise pulls).

Units: m, rad, rad/s, m/s, N, N m. All functions are scalar ``math`` code (no numpy): they
run inside the simulator's integration substeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exoapp.errors import ConfigError, InputError

__all__ = ["KneeLinkage"]

#: Moment arms below this (m) are treated as singular (leg straight or fully folded).
_MIN_MOMENT_ARM_M = 1e-9


def _config_error(key: str, value: object, why: str) -> ConfigError:
    err = ConfigError(f"{why}, got {value!r}", key=key, value=value)
    err.detail = f"{why}, got {value!r}"  # type: ignore[attr-defined]
    return err


#: the longest pin distance or cylinder a knee linkage may name (m): beyond it a length is
#: millimetres or a typo
MAX_LENGTH_M = 2.0

@dataclass(frozen=True)
class KneeLinkage:
    """Three-bar knee linkage of thesis Fig. 19 (lengths in m).

    ``l1_m`` thigh attachment distance from the knee pivot, ``l2_m`` shank attachment
    distance, ``l3_m`` fully retracted cylinder pin-to-pin length. Construction raises
    :class:`ConfigError` (key = field name) for non-positive/non-finite lengths or a geometry
    that cannot be assembled (``l3 >= l1 + l2``: even the straight leg is shorter than the
    retracted cylinder).
    """

    l1_m: float
    l2_m: float
    l3_m: float

    def __post_init__(self) -> None:
        for key in ("l1_m", "l2_m", "l3_m"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise _config_error(key, v, "must be a finite number")
            if v <= 0:
                raise _config_error(key, v, "must be > 0")
            if v > MAX_LENGTH_M:         # a knee linkage's pins are centimetres apart
                hint = f" ({v:g} looks like mm: {v:g} mm = {v / 1000:.4g} m)" \
                    if v / 1000 <= MAX_LENGTH_M else ""
                raise _config_error(key, v, f"must be at most {MAX_LENGTH_M:g} m{hint}")
            object.__setattr__(self, key, float(v))
        if self.l3_m >= self.l1_m + self.l2_m:
            raise _config_error(
                "l3_m", self.l3_m,
                f"cannot be assembled: the retracted cylinder must be shorter than the "
                f"largest pin distance l1 + l2 = {self.l1_m + self.l2_m!r} m")
        # the geometry's constant products, once (several calls a tick; the same values)
        l1, l2 = self.l1_m, self.l2_m
        object.__setattr__(self, "_ss", l1 * l1 + l2 * l2)
        object.__setattr__(self, "_tc", 2.0 * l1 * l2)
        object.__setattr__(self, "_nb", -l1 * l2)

    # ------------------------------------------------------------------ geometry
    def pin_distance(self, knee_rad: float) -> float:
        """Pin-to-pin distance D = l3 + X (m) at knee angle ``knee_rad``."""
        # l1^2 + l2^2 + 2 l1 l2 cos(knee): cos(thetaC) = cos(pi + knee) = -cos(knee)
        return math.sqrt(self._ss + self._tc * math.cos(knee_rad))

    def rod_length(self, knee_rad: float) -> float:
        """Rod extension X (m) from fully retracted at knee angle ``knee_rad`` (Eq. 18).

        May be negative or exceed the stroke: this is pure geometry; the device checks its
        range of motion against the cylinder stroke.
        """
        return self.pin_distance(knee_rad) - self.l3_m

    def knee_angle(self, rod_length_m: float, *, clamp: bool = False) -> float:
        """Inverse of :meth:`rod_length`: knee angle (rad, in [-pi, 0]) for extension X (m).

        The branch is the physical one (knee flexed, thetaC in [0, pi]). A rod length outside
        the linkage's reach (D outside [|l1 - l2|, l1 + l2]) raises :class:`InputError`
        unless ``clamp`` is true, which returns the nearest end (0 or -pi) instead (for noisy
        measurements near full extension).
        """
        d = self.l3_m + rod_length_m
        c = (self._ss - d * d) / self._tc                  # cos(thetaC)
        if c > 1.0 or c < -1.0:
            if not clamp and abs(c) > 1.0 + 1e-12:
                l1, l2 = self.l1_m, self.l2_m
                raise InputError(
                    f"rod length {rod_length_m!r} m is outside the linkage's reach "
                    f"(pin distance {d!r} m not in [{abs(l1 - l2)!r}, {l1 + l2!r}] m)")
            c = 1.0 if c > 0 else -1.0
        return math.acos(c) - math.pi

    def moment_arm(self, knee_rad: float) -> float:
        """Linkage moment arm B = dX/dknee (m) at ``knee_rad`` (> 0 for knee in (-pi, 0)).

        Derived from Eq. 18 directly (erratum 4): ``B = -l1 l2 sin(knee) / D``.
        """
        # -l1 l2 sin(knee) / pin_distance(knee), inlined (per tick)
        return self._nb * math.sin(knee_rad) / math.sqrt(self._ss
                                                          + self._tc * math.cos(knee_rad))

    def moment_arm_law_of_cosines(self, knee_rad: float) -> float:
        """The thesis' Eq. 19 form ``l2 sin(acos((l2^2 + D^2 - l1^2) / (2 l2 D)))`` (m).

        Always >= 0; equals :meth:`moment_arm` for knee in [-pi, 0]. Kept for verification.
        """
        l1, l2 = self.l1_m, self.l2_m
        d = self.pin_distance(knee_rad)
        c = (l2 * l2 + d * d - l1 * l1) / (2.0 * l2 * d)
        c = min(1.0, max(-1.0, c))
        return l2 * math.sin(math.acos(c))

    # ------------------------------------------------------------------ kinematics
    def rod_velocity(self, knee_rad: float, knee_velocity_rad_s: float) -> float:
        """Rod velocity Xdot = B(knee) * knee_velocity (m/s)."""
        return self.moment_arm(knee_rad) * knee_velocity_rad_s

    def knee_velocity(self, knee_rad: float, rod_velocity_m_s: float) -> float:
        """Knee velocity (rad/s) from rod velocity: Xdot / B. Raises :class:`InputError`
        where B vanishes (leg straight)."""
        return rod_velocity_m_s / self._nonsingular_arm(knee_rad)

    # ------------------------------------------------------------------ statics
    def torque_from_force(self, knee_rad: float, force_N: float) -> float:
        """Actuator knee torque (N m, + = flexion, docs/conventions.md) of cylinder force
        ``force_N`` (+ = push): ``tau_actuator_knee = -B F``."""
        return -self.moment_arm(knee_rad) * force_N

    def force_from_torque(self, knee_rad: float, torque_Nm: float) -> float:
        """Cylinder force (N, + = push) that applies actuator knee torque ``torque_Nm``
        (+ = flexion): ``F = -tau / B``. Raises :class:`InputError` where B vanishes."""
        return -torque_Nm / self._nonsingular_arm(knee_rad)

    def _nonsingular_arm(self, knee_rad: float) -> float:
        b = self.moment_arm(knee_rad)
        if abs(b) < _MIN_MOMENT_ARM_M:
            raise InputError(f"knee angle {knee_rad!r} rad is a singular linkage posture "
                             f"(moment arm {b!r} m): no force maps to a knee torque there")
        return b
