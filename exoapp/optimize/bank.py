"""The thesis' "state force bank" (Sec. 7.2, Fig. 20).

The thesis could not afford a QP loop per control tick, so it precomputed, for a profile and
a grid of knee velocities, the actuator (cylinder) force versus knee angle, fitted each curve
with a 4th-order polynomial, and at run time picked the nearest velocity's polynomial. The
exact inverse solver makes this unnecessary, but the bank is kept as an option (and as a
benchmark): ``lookup(..., mode="nearest")`` is the thesis, ``mode="interp"`` interpolates
linearly between the two neighbouring velocities.

A bank is keyed by the digests of the model, subject, device and profile it was built for;
:func:`load_bank` refuses a file whose key does not match the current configuration.
"""

from __future__ import annotations

import bisect
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from exoapp.errors import ConfigError, InputError

BANK_FORMAT = "exoapp-force-bank/1"
POLY_ORDER = 4


def digest_of(obj) -> str:
    """Stable short digest of a JSON-able object (a subject's or profile's parameters)."""
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class BankKey:
    model: str
    subject: str
    device: str
    profile: str

    def mismatch(self, other: "BankKey") -> list[str]:
        return [f for f in ("model", "subject", "device", "profile")
                if getattr(self, f) != getattr(other, f)]


@dataclass(frozen=True)
class ForceBank:
    muscle: str
    key: BankKey
    knee_range_rad: tuple[float, float]
    velocities_rad_s: tuple[float, ...]
    coeffs: tuple[tuple[float, ...], ...]    # per velocity, highest power first (np.polyval)
    worst_error_N: tuple[float, ...]         # per velocity, fit vs exact solver on the grid
    profile_name: str = ""
    _c: list = field(default=None, repr=False, compare=False)

    def _poly(self, i: int, knee: float) -> float:
        acc = 0.0
        for c in self.coeffs[i]:
            acc = acc * knee + c
        return acc

    def lookup(self, knee: float, knee_velocity: float, mode: str = "nearest") -> float:
        """Cylinder force (N) at a knee angle and velocity."""
        v = self.velocities_rad_s
        if mode == "nearest":           # ties to the lower velocity; bisect: per tick
            if knee_velocity <= v[0]:
                return self._poly(0, knee)
            if knee_velocity >= v[-1]:
                return self._poly(len(v) - 1, knee)
            j = bisect.bisect_right(v, knee_velocity)
            near = j - 1 if knee_velocity - v[j - 1] <= v[j] - knee_velocity else j
            return self._poly(near, knee)
        if mode != "interp":
            raise InputError(f"bank lookup mode '{mode}': use 'nearest' or 'interp'")
        if knee_velocity <= v[0]:
            return self._poly(0, knee)
        if knee_velocity >= v[-1]:
            return self._poly(len(v) - 1, knee)
        i = bisect.bisect_right(v, knee_velocity) - 1
        w = (knee_velocity - v[i]) / (v[i + 1] - v[i])
        return (1 - w) * self._poly(i, knee) + w * self._poly(i + 1, knee)

    def to_json(self) -> dict:
        return {"format": BANK_FORMAT, "muscle": self.muscle, "profile_name": self.profile_name,
                "key": self.key.__dict__, "knee_range_rad": list(self.knee_range_rad),
                "velocities_rad_s": list(self.velocities_rad_s),
                "coeffs": [list(c) for c in self.coeffs],
                "worst_error_N": list(self.worst_error_N)}


def build_bank(solver, linkage, muscle: str, desired_force: Callable[[float, float], float],
               key: BankKey, knee_range_rad=(-math.pi / 2, -math.pi / 4),
               velocities_rad_s=(-0.6, -0.3, 0.0, 0.3, 0.6), n_points: int = 41,
               hip: float = 0.0, ankle: float = 0.0, profile_name: str = "") -> ForceBank:
    """Fit cylinder force versus knee angle at each velocity (4th-order polynomials).

    ``solver`` is an :class:`~exoapp.optimize.inverse.InverseSolver` (exact method),
    ``linkage`` maps actuator torque to cylinder force, ``desired_force(knee, velocity)``
    the profile. Each fit's worst error is measured against the exact solver on a grid
    four times denser than the fit grid.
    """
    lo, hi = float(knee_range_rad[0]), float(knee_range_rad[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(f"knee range {knee_range_rad!r} must be [low, high] with low < high")
    vels = tuple(sorted(float(v) for v in velocities_rad_s))
    if not vels:
        raise InputError("at least one knee velocity is needed for a force bank")

    def exact(knee, vel):
        r = solver.solve(muscle, desired_force(knee, vel), [hip, knee, ankle], [0.0, vel, 0.0])
        return linkage.force_from_torque(knee, r.actuator_torque_Nm)

    coeffs, worst = [], []
    fit_k = np.linspace(lo, hi, n_points)
    chk_k = np.linspace(lo, hi, 4 * n_points - 3)
    for vel in vels:
        y = np.array([exact(k, vel) for k in fit_k])
        c = np.polyfit(fit_k, y, POLY_ORDER)
        yc = np.array([exact(k, vel) for k in chk_k])
        worst.append(float(np.max(np.abs(np.polyval(c, chk_k) - yc))))
        coeffs.append(tuple(float(x) for x in c))
    return ForceBank(muscle, key, (lo, hi), vels, tuple(coeffs), tuple(worst), profile_name)


def save_bank(bank: ForceBank, path: str | Path) -> None:
    Path(path).write_text(json.dumps(bank.to_json(), indent=1) + "\n", encoding="utf-8")


def load_bank(path: str | Path, expect: BankKey | None = None) -> ForceBank:
    """Load a bank file; with ``expect``, refuse it if it was built for another setup."""
    src = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"cannot read bank file: {e.strerror}", file=src) from e
    except json.JSONDecodeError as e:
        raise ConfigError(f"not a bank file (invalid JSON: {e.msg}, line {e.lineno})",
                          file=src) from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a bank file (not UTF-8 text: byte {e.start})",
                          file=src) from e
    if not isinstance(data, dict) or data.get("format") != BANK_FORMAT:
        raise ConfigError(f"not a bank file of format {BANK_FORMAT}", file=src, key="format",
                          value=data.get("format") if isinstance(data, dict) else None)
    try:
        key = BankKey(**{k: str(data["key"][k]) for k in ("model", "subject", "device",
                                                          "profile")})
        vels = tuple(float(v) for v in data["velocities_rad_s"])
        coeffs = tuple(tuple(float(x) for x in c) for c in data["coeffs"])
        bank = ForceBank(str(data["muscle"]), key,
                         tuple(float(x) for x in data["knee_range_rad"]), vels, coeffs,
                         tuple(float(x) for x in data["worst_error_N"]),
                         str(data.get("profile_name", "")))
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"malformed bank file ({e})", file=src) from e
    if len(coeffs) != len(vels) or any(len(c) != POLY_ORDER + 1 for c in coeffs):
        raise ConfigError("coefficient table does not match the velocity grid", file=src,
                          key="coeffs")
    if list(vels) != sorted(vels):
        raise ConfigError("velocities must be sorted", file=src, key="velocities_rad_s")
    if expect is not None:
        bad = key.mismatch(expect)
        if bad:
            raise ConfigError(f"stale force bank: built for another {', '.join(bad)} "
                              f"(rebuild it with 'exoapp bank build')", file=src, key="key")
    return bank
