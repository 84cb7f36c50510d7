"""Preview data of a profile: the curves of thesis Fig. 17-18 over the range of motion.

For a few knee velocities (default: 0 and +/- the profile's maximum): the desired muscle
force, the actuator knee torque the inverse solver needs for it and the cylinder force
through the device's linkage, with the device's torque capacity and which points are
attainable. Uses the same setup (model, subject, device, posture) as
:func:`exoapp.profile.check.check_profile`. :mod:`exoapp.profile.plot` draws it.

:func:`dry_run` goes one step further: the whole session timeline (sets, repetitions,
ticks) through the profile, the inverse solver and the linkage, behind the check gate a
session applies. It assumes a perfect plant; the simulated pneumatics are the session's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from exoapp.errors import InputError, ProfileError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD
from exoapp.profile.api import Profile, ProfileState
from exoapp.profile.check import DEFAULT, CheckReport, _point, _setup, check_profile

__all__ = ["PreviewCurve", "PreviewData", "preview_data", "DryRun", "dry_run"]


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
    posture_rad: tuple[float, float] = (SEATED_HIP_RAD, SEATED_ANKLE_RAD)  # held hip, ankle


def preview_data(profile: Profile, *, velocities_rad_s=None, repetition: int = 0,
                 set_index: int = 0, n: int = 61, model=None, subject=DEFAULT,
                 device=DEFAULT, params: Mapping[str, float] | None = None,
                 hip_rad: float = SEATED_HIP_RAD, ankle_rad: float = SEATED_ANKLE_RAD,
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
                       su.device.name if su.device is not None else None, cap, rng,
                       su.q_rest)


# -- dry run of a session -------------------------------------------------------------------
@dataclass(frozen=True)
class DryRun:
    """What a session would command, tick by tick, with a perfect plant: the knee follows
    the repetition exactly (extend over the range of motion, return) at a constant speed."""

    profile: str
    report: CheckReport
    time_s: tuple[float, ...]
    knee_rad: tuple[float, ...]
    knee_velocity_rad_s: tuple[float, ...]
    repetition: tuple[int, ...]
    set_index: tuple[int, ...]
    desired_N: tuple[float, ...]
    actuator_torque_Nm: tuple[float, ...]
    cylinder_force_N: tuple[float, ...]


def dry_run(profile: Profile, *, velocity_rad_s: float | None = None, dt_s: float = 0.02,
            repetitions: int | None = None, sets: int | None = None, model=None,
            subject=DEFAULT, device=DEFAULT, params: Mapping[str, float] | None = None,
            hip_rad: float = SEATED_HIP_RAD, ankle_rad: float = SEATED_ANKLE_RAD,
            constrained_joints=("knee",)) -> DryRun:
    """Run the profile through its sets and repetitions as a session would (after the same
    :func:`check_profile` gate: a failing profile raises :class:`ProfileError`)."""
    setup = dict(model=model, subject=subject, device=device, params=params,
                 hip_rad=hip_rad, ankle_rad=ankle_rad, constrained_joints=constrained_joints)
    report = check_profile(profile, **setup)
    report.raise_for_failure()
    v = profile.max_velocity_rad_s if velocity_rad_s is None else float(velocity_rad_s)
    if not 0.0 < v <= profile.max_velocity_rad_s + 1e-12:
        raise InputError(f"dry-run velocity {v:g} rad/s must be in (0, "
                         f"{profile.max_velocity_rad_s:g}] (the profile's checked maximum)")
    if not 0.0 < dt_s <= 0.5:
        raise InputError(f"dt_s {dt_s:g} must be in (0, 0.5] s")
    su = _setup(profile, model, subject, device, hip_rad, ankle_rad, constrained_joints)
    pvals = profile.param_values(params)
    lo, hi = profile.rom_rad
    half = (hi - lo) / v
    cols: dict[str, list] = {k: [] for k in ("t", "k", "v", "r", "s", "f", "tau", "F")}
    clock = 0.0
    nan = float("nan")
    for st in range(profile.sets if sets is None else sets):
        for rep in range(profile.repetitions if repetitions is None else repetitions):
            n = max(int(round(2 * half / dt_s)), 2)
            for i in range(n + 1):
                t = min(i * dt_s, 2 * half)
                up = t < half
                knee = lo + v * t if up else hi - v * (t - half)
                vel = v if up else -v
                s = ProfileState(min(max(knee, lo), hi), vel, t, rep, st)
                f = profile.desired(s, pvals).force_N
                fails, peak = _point(su, s, profile.muscles[0], f)
                if fails:
                    raise ProfileError(f"dry run stopped: {fails[0].describe()}",
                                       file=profile.origin)
                for key, val in zip(cols, (clock + t, s.knee_rad, vel, rep, st, f, peak[1],
                                           nan if peak[2] is None else peak[2])):
                    cols[key].append(val)
            clock += 2 * half + dt_s
    return DryRun(profile.name, report, *(tuple(cols[k]) for k in cols))
