"""Preview data of a profile: the curves of thesis Fig. 17-18 over the range of motion.

For a few knee velocities (default: 0 and +/- the profile's maximum): the desired muscle
force, the actuator knee torque the inverse solver needs for it and the cylinder force
through the device's linkage, with the device's torque capacity and which points are
attainable. Uses the same setup (model, subject, device, posture) as
:func:`exoapp.profile.check.check_profile`. :mod:`exoapp.profile.plot` draws it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from exoapp.errors import ProfileError
from exoapp.profile.api import Profile, ProfileState
from exoapp.profile.check import DEFAULT, _point, _setup

__all__ = ["PreviewCurve", "PreviewData", "preview_data"]


@dataclass(frozen=True)
class PreviewCurve:
    """Desired force, actuator torque and cylinder force over the knee for one velocity
    (NaN where not defined: unattainable, several muscles, no device)."""

    label: str
    knee_velocity_rad_s: float
    desired_N: tuple[tuple[str, tuple[float, ...]], ...]
    actuator_torque_Nm: tuple[float, ...]
    cylinder_force_N: tuple[float, ...]
    attainable: tuple[bool, ...]


@dataclass(frozen=True)
class PreviewData:
    profile: str
    title: str
    knee_rad: tuple[float, ...]
    curves: tuple[PreviewCurve, ...]
    model: str
    subject: str | None
    device: str | None
    torque_capacity_Nm: tuple[tuple[float, float], ...] | None
    cylinder_range_N: tuple[float, float] | None = None   # (pull < 0, push > 0)


def preview_data(profile: Profile, *, velocities_rad_s=None, repetition: int = 0,
                 set_index: int = 0, n: int = 61, model=None, subject=DEFAULT,
                 device=DEFAULT, params: Mapping[str, float] | None = None,
                 hip_rad: float = 0.0, ankle_rad: float = 0.0,
                 constrained_joints=("knee",)) -> PreviewData:
    """The curves of thesis Fig. 17-18 for ``profile`` (default velocities: 0 and +/- the
    profile's maximum)."""
    su = _setup(profile, model, subject, device, hip_rad, ankle_rad, constrained_joints)
    pvals = profile.param_values(params)
    vmax = profile.max_velocity_rad_s
    vels = [0.0, vmax, -vmax] if velocities_rad_s is None else list(velocities_rad_s)
    lo, hi = profile.rom_rad
    knees = [float(k) for k in np.linspace(lo, hi, n)]
    nan = float("nan")
    curves = []
    for v in vels:
        if v > 0:
            times = [(k - lo) / v for k in knees]
        elif v < 0:
            times = [(hi - lo) / -v + (hi - k) / -v for k in knees]
        else:
            times = [0.0] * len(knees)
        want = {mu: [] for mu in profile.muscles}
        taus, forces, ok = [], [], []
        for k, t in zip(knees, times):
            s = ProfileState(k, v, t, repetition, set_index)
            try:
                d = profile.desired(s, pvals).as_dict()
            except ProfileError:
                d = {mu: nan for mu in profile.muscles}
            for mu in profile.muscles:
                want[mu].append(d[mu])
            tau = force = nan
            good = False
            if len(profile.muscles) == 1 and math.isfinite(d[profile.muscles[0]]):
                fails, peak = _point(su, s, profile.muscles[0], d[profile.muscles[0]])
                if peak is not None:
                    tau = peak[1]
                    force = peak[2] if peak[2] is not None else nan
                elif fails and fails[0].actuator_torque_Nm is not None:
                    tau = fails[0].actuator_torque_Nm
                if fails and fails[0].cylinder_force_N is not None:
                    force = fails[0].cylinder_force_N
                good = not fails
            taus.append(tau)
            forces.append(force)
            ok.append(good)
        label = "static" if v == 0 else (
            f"{'extending' if v > 0 else 'flexing'} {abs(math.degrees(v)):.0f} deg/s")
        curves.append(PreviewCurve(label, v, tuple((mu, tuple(x)) for mu, x in want.items()),
                                   tuple(taus), tuple(forces), tuple(ok)))
    cap = rng = None
    if su.device is not None:
        cap = tuple(su.device.knee_torque_capacity(k) for k in knees)
        rng = su.device.force_range_N()
    return PreviewData(profile.name, profile.title or profile.name, tuple(knees),
                       tuple(curves), su.model.name, su.subject_name,
                       su.device.name if su.device is not None else None, cap, rng)
