"""Feasibility check and preview data of a profile: muscles, inverse solver, device.

:func:`check_profile` runs the profile over its range of motion, a set of velocities in both
directions and (if it may depend on them) every repetition and set, and at each point asks:

1. does the profile give a finite force >= 0 (no division by zero, overflow, NaN)?
2. is the force within the target muscle's f_max (the model's Table 1 value)?
3. can the inverse solver find an actuator torque that makes the static optimization put
   exactly that force in the muscle (status ``ok``, not ``unattainable``)?
4. with a device: is that torque within the device's capacity through the linkage, i.e. is
   the cylinder force ``F = -tau / B(knee)`` within the usable push/pull: the lesser of the
   pneumatic capacity at the supply pressure (the chamber pressure it needs is reported)
   and ``limits.max_force_N`` (the failure says which limits); is the range of motion
   inside the device's?
5. is the force smooth (a step would jerk the leg)? At rest, the force may change by at
   most ``max_slope_N_per_deg`` between neighbouring angles; in motion, by at most
   ``max_rate_N_per_s`` over the time between them (so a ramp in ``t`` counts too).

A profile targeting several muscles is validated (it loads and evaluates) but refused: the
inverse solver takes one target muscle. The session calls :func:`check_profile` and refuses
a profile whose report is not ``ok`` (:meth:`CheckReport.raise_for_failure`).

Posture: the experiment holds hip and ankle, by default as every session does: seated,
hip flexed 90 deg (:data:`exoapp.model.leg.SEATED_HIP_RAD`), ankle 0 rad (standing, hip 0,
the leg's gravity torque differs: about 16 N m at knee -1.5 rad); only the knee row
constrains the muscles; the leg's gravity and velocity torques come from
the subject (``subject=None``: massless leg). Sampled states: knee on ``n_angles`` points of
the range of motion; speed 0 (direction 0) and ``n_speeds`` speeds up to the profile's
``max_velocity_rad_s`` in both directions; a repetition extends from the low end of the range
of motion to the high end and returns, ``t`` counting from its start.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from exoapp.errors import ExoError, ProfileError
from exoapp.model.leg import SEATED_ANKLE_RAD, SEATED_HIP_RAD
from exoapp.profile.api import Profile, ProfileState

__all__ = ["CheckPoint", "CheckReport", "check_profile", "DEFAULT", "posture_text"]


def posture_text(posture_rad) -> str:
    """The held (hip, ankle) as the reports say it: ``posture hip 90.0 deg (seated, as a
    session), ankle 0.0 deg``."""
    hip, ankle = (float(x) for x in posture_rad)
    tag = " (seated, as a session)" if abs(hip - SEATED_HIP_RAD) < 1e-6 else \
        (" (standing)" if hip == 0.0 else "")
    return f"posture hip {math.degrees(hip):.1f} deg{tag}, ankle {math.degrees(ankle):.1f} deg"

#: "use the default" (default subject, default device) as opposed to None = "none"
DEFAULT = "default"


#: which problem a one-line summary names first (lower first)
_SEVERITY = {"evaluation": 0, "declaration": 1, "muscle": 2, "device": 3, "smoothness": 4}


@dataclass(frozen=True)
class CheckPoint:
    """One sampled state where the check failed, and why (``kind``: evaluation | muscle |
    device | smoothness | declaration)."""

    kind: str
    reason: str
    knee_rad: float | None = None
    knee_velocity_rad_s: float | None = None
    time_s: float | None = None
    repetition: int | None = None
    set_index: int | None = None
    muscle: str | None = None
    desired_force_N: float | None = None
    actuator_torque_Nm: float | None = None
    cylinder_force_N: float | None = None

    def describe(self) -> str:
        if self.knee_rad is None:
            return f"[{self.kind}] {self.reason}"
        where = (f"knee {math.degrees(self.knee_rad):7.2f} deg, "
                 f"vel {math.degrees(self.knee_velocity_rad_s or 0.0):+6.1f} deg/s, "
                 f"rep {self.repetition}, set {self.set_index}")
        return f"[{self.kind}] {where}: {self.reason}"


@dataclass(frozen=True)
class CheckReport:
    """The result of :func:`check_profile`. ``ok`` is true iff ``failures`` is empty."""

    profile: str
    origin: str
    model: str
    subject: str | None
    device: str | None
    points_checked: int
    failures: tuple[CheckPoint, ...]
    notes: tuple[str, ...] = ()
    peak_force_N: float = 0.0
    #: None where no point was solved (several target muscles, or none attainable)
    peak_actuator_torque_Nm: float | None = 0.0
    peak_cylinder_force_N: float | None = None
    #: (muscle, largest desired force N) of each target muscle, over every evaluated point
    peak_forces_N: tuple[tuple[str, float], ...] = ()
    #: the held (hip, ankle) of the check (rad)
    posture_rad: tuple[float, float] = (SEATED_HIP_RAD, SEATED_ANKLE_RAD)

    @property
    def ok(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        """One line: OK or how many points fail and the first reason."""
        if self.ok:
            return (f"profile '{self.profile}' passes its check: {self.points_checked} points "
                    f"(model {self.model}, device {self.device or 'not checked'})")
        n = len(self.failures)
        states = len({(f.knee_rad, f.knee_velocity_rad_s, f.repetition, f.set_index)
                      for f in self.failures if f.knee_rad is not None})
        what = f" ({states} of {self.points_checked} points unattainable or unsafe)" \
            if states else ""
        # the worst first: a profile that raises or asks beyond f_max before a rough one
        first = min(self.failures, key=lambda f: _SEVERITY.get(f.kind, len(_SEVERITY)))
        return (f"profile '{self.profile}' fails its check: {n} problem(s){what}; first: "
                f"{first.describe()}")

    def lines(self, max_failures: int | None = 12) -> list[str]:
        """The human report; at most ``max_failures`` failing points are listed (None:
        all; ``--json`` has every one), the rest counted."""
        out = [f"profile {self.profile} ({self.origin})",
               f"model {self.model}; subject {self.subject or 'massless leg'}; "
               f"device {self.device or 'not checked'}; {posture_text(self.posture_rad)}",
               f"checked {self.points_checked} points; peak desired force "
               + (", ".join(f"{mu} {f:.1f} N" for mu, f in self.peak_forces_N)
                  if len(self.peak_forces_N) > 1 else f"{self.peak_force_N:.1f} N")
               + ("; actuator torque not solved ("
                  + ("the inverse solver takes one target muscle)"
                     if len(self.peak_forces_N) > 1 else "no point solved)")
                  if self.peak_actuator_torque_Nm is None
                  else f"; peak actuator torque {self.peak_actuator_torque_Nm:+.1f} N m")
               + (f"; peak cylinder force {self.peak_cylinder_force_N:+.1f} N"
                  if self.peak_cylinder_force_N is not None else "")]
        out += [f"note: {n}" for n in self.notes]
        shown = self.failures if max_failures is None else self.failures[:max_failures]
        out += [f.describe() for f in shown]
        if len(shown) < len(self.failures):
            kinds = sorted({f.kind for f in self.failures[len(shown):]})
            out.append(f"... and {len(self.failures) - len(shown)} more ({', '.join(kinds)}; "
                       f"--json lists every point)")
        out.append("OK" if self.ok else f"FAILED: {len(self.failures)} problem(s)")
        return out

    def raise_for_failure(self) -> None:
        """Raise :class:`ProfileError` (one line) unless the check passed."""
        if not self.ok:
            raise ProfileError(self.summary(), file=self.origin)


@dataclass
class _Setup:
    model: object
    solver: object | None
    device: object | None
    subject_name: str | None
    q_rest: tuple[float, float]
    notes: list[str] = field(default_factory=list)


def _setup(profile: Profile, model, subject, device, hip_rad, ankle_rad,
           constrained_joints) -> _Setup:
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, MuscleModel, load_model
    from exoapp.model.subject import Subject, load_subject
    from exoapp.optimize.inverse import InverseSolver

    notes: list[str] = []
    if not isinstance(model, MuscleModel):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelWarning)
            model = load_model(model)
    notes += [f"model: {w}" for w in model.warnings]
    klo, khi = model.joint_ranges_rad["knee"]
    model.check_posture((hip_rad, 0.5 * (klo + khi), ankle_rad))  # InputError if outside
    leg, subject_name = None, None
    if subject is not None:
        subj = subject if isinstance(subject, Subject) else load_subject(
            None if subject == DEFAULT else subject)
        leg, subject_name = LegModel(subj), subj.name
    if device == DEFAULT:
        from exoapp.model.device import load_device
        device = load_device()
    elif isinstance(device, (str, Path)):
        from exoapp.model.device import load_device
        device = load_device(device)
    solver = InverseSolver(model, leg=leg, constrained_joints=constrained_joints,
                           actuated_joint="knee")
    return _Setup(model, solver, device, subject_name, (float(hip_rad), float(ankle_rad)),
                  notes)


def _states(profile: Profile, n_angles: int, n_speeds: int, reps, sets):
    """One list of states along the knee per sampled motion (rest, then each speed
    extending and flexing), for every repetition and set."""
    lo, hi = profile.rom_rad
    span = hi - lo
    knees = np.linspace(lo, hi, max(n_angles, 2))
    speeds = [profile.max_velocity_rad_s * k / n_speeds for k in range(1, n_speeds + 1)]
    for rep in reps:
        for st in sets:
            yield [ProfileState(float(k), 0.0, 0.0, rep, st, 0) for k in knees]
            for v in speeds:
                yield [ProfileState(float(k), v, (k - lo) / v, rep, st, 1) for k in knees]
                yield [ProfileState(float(k), -v, span / v + (hi - k) / v, rep, st, -1)
                       for k in knees]


def _fail(kind: str, reason: str, s: ProfileState | None = None, **kw) -> CheckPoint:
    if s is None:
        return CheckPoint(kind, reason, **kw)
    return CheckPoint(kind, reason, s.knee_rad, s.knee_velocity_rad_s, s.time_s,
                      s.repetition, s.set_index, **kw)


def check_profile(profile: Profile, *, model=None, subject=DEFAULT, device=DEFAULT,
                  params: Mapping[str, float] | None = None,
                  hip_rad: float = SEATED_HIP_RAD, ankle_rad: float = SEATED_ANKLE_RAD,
                  constrained_joints=("knee",), n_angles: int = 31,
                  n_speeds: int = 4, max_slope_N_per_deg: float = 50.0,
                  max_rate_N_per_s: float = 1000.0) -> CheckReport:
    """Check ``profile`` at every sampled state (module docstring); never raises for a
    failing point, only for bad arguments (e.g. an unreadable device file).

    ``model``: MuscleModel, file or built-in name (None: default); ``subject``: Subject,
    file, ``DEFAULT`` or None (massless leg); ``device``: Device, file/name, ``DEFAULT`` or
    None (device not checked); ``params``: parameter overrides.
    """
    su = _setup(profile, model, subject, device, hip_rad, ankle_rad, constrained_joints)
    failures: list[CheckPoint] = []
    notes = list(su.notes)
    m = su.model
    try:
        pvals = profile.param_values(params)
    except ProfileError as e:
        return _report(profile, su, 0, [_fail("declaration", str(e))], notes, [], {})
    known = set(m.names)
    fatal = False
    for mu in profile.muscles:
        if mu not in known:
            fatal = True
            failures.append(_fail("declaration", f"unknown muscle '{mu}' in model "
                                  f"'{m.name}' (known: {', '.join(m.names)})"))
    lo, hi = profile.rom_rad
    mlo, mhi = m.joint_ranges_rad["knee"]
    if lo < mlo - 1e-9 or hi > mhi + 1e-9:
        fatal = True
        failures.append(_fail("declaration", f"range of motion [{math.degrees(lo):.1f}, "
                              f"{math.degrees(hi):.1f}] deg is outside the model's knee range "
                              f"[{math.degrees(mlo):.1f}, {math.degrees(mhi):.1f}] deg"))
    single = len(profile.muscles) == 1
    if not single:
        failures.append(_fail("declaration", f"targets {len(profile.muscles)} muscles "
                              f"({', '.join(profile.muscles)}): the inverse solver takes one "
                              "target muscle, so this profile cannot run (yet)"))
    dev = su.device
    if dev is not None:
        dlo, dhi = dev.limits.knee_min_rad, dev.limits.knee_max_rad
        if lo < dlo - 1e-9 or hi > dhi + 1e-9:
            failures.append(_fail("device", f"range of motion [{math.degrees(lo):.1f}, "
                                  f"{math.degrees(hi):.1f}] deg is outside device "
                                  f"'{dev.name}' [{math.degrees(dlo):.1f}, "
                                  f"{math.degrees(dhi):.1f}] deg"))
    if fatal:
        return _report(profile, su, 0, failures, notes, [], {})
    uses = profile.uses()
    varies = uses is None or bool(uses & {"rep", "set"})
    reps = range(profile.repetitions) if varies else (0,)
    sets = range(profile.sets) if varies else (0,)
    if not varies:
        notes.append("the force does not depend on repetition or set: checked once")
    step_deg = math.degrees(hi - lo) / max(n_angles - 1, 1)
    count = 0
    peaks: list[tuple[float, float, float | None]] = []
    wanted: dict[str, float] = {}       # each muscle's largest desired force
    for motion in _states(profile, n_angles, n_speeds, reps, sets):
        prev: float | None = None
        for s in motion:
            count += 1
            try:
                want = profile.desired(s, pvals)
            except ProfileError as e:
                failures.append(_fail("evaluation", _strip(str(e), profile), s))
                prev = None
                continue
            over = False
            for mu, f in want.forces_N:
                wanted[mu] = max(wanted.get(mu, -math.inf), f)
                fmax = m.muscles[m.index(mu)].f_max_N
                if f > fmax:
                    over = True
                    failures.append(_fail("muscle", f"desired {f:.5g} N exceeds f_max "
                                          f"{fmax:.0f} N of {mu}", s, muscle=mu,
                                          desired_force_N=f))
            mu, f = want.forces_N[0]
            if single and prev is not None:
                jump = _jump(f - prev, step_deg, s, max_slope_N_per_deg, max_rate_N_per_s)
                if jump:
                    failures.append(_fail("smoothness", jump, s, muscle=mu,
                                          desired_force_N=f))
            prev = f
            if single and not over:
                here, peak = _point(su, s, mu, f)
                failures += here
                if peak is not None:
                    peaks.append(peak)
    return _report(profile, su, count, failures, notes, peaks, wanted)


def _jump(df: float, step_deg: float, s: ProfileState, slope: float, rate: float) -> str:
    v = abs(s.knee_velocity_rad_s)
    if v == 0.0:
        if abs(df) > slope * step_deg:
            return (f"desired force jumps by {df:+.1f} N within {step_deg:.2f} deg (limit "
                    f"{slope:g} N/deg)")
        return ""
    dt = math.radians(step_deg) / v
    if abs(df) > rate * dt:
        return (f"desired force changes by {df:+.1f} N in {dt * 1000:.0f} ms "
                f"({df / dt:+.0f} N/s, limit {rate:g} N/s)")
    return ""


def _strip(msg: str, profile: Profile) -> str:
    """Drop the file name (the report names it once) but keep a line number."""
    if msg.startswith(f"{profile.origin}:"):
        rest = msg[len(profile.origin) + 1:]
        head, sep, tail = rest.partition(": ")
        msg = f"line {head}: {tail}" if head.isdigit() and sep else rest.lstrip()
    return msg.removeprefix(f"profile '{profile.name}' ")


def _point(su: _Setup, s: ProfileState, mu: str, f: float):
    q = (su.q_rest[0], s.knee_rad, su.q_rest[1])
    qd = (0.0, s.knee_velocity_rad_s, 0.0)
    try:
        r = su.solver.solve(mu, f, q, qd)
    except ExoError as e:
        return [_fail("muscle", f"inverse solver: {e}", s, muscle=mu, desired_force_N=f)], None
    if r.status != "ok":
        return [_fail("muscle", f"unattainable: the muscles give {mu} at most "
                      f"{r.achieved_force_N:.1f} N here (asked {f:.1f} N)", s, muscle=mu,
                      desired_force_N=f, actuator_torque_Nm=r.actuator_torque_Nm)], None
    tau = r.actuator_torque_Nm
    dev = su.device
    if dev is None:
        return [], (f, tau, None)
    try:
        force = dev.linkage.force_from_torque(s.knee_rad, tau)
    except ExoError as e:
        return [_fail("device", str(e), s, muscle=mu, desired_force_N=f,
                      actuator_torque_Nm=tau)], None
    out = []
    kw = dict(muscle=mu, desired_force_N=f, actuator_torque_Nm=tau, cylinder_force_N=force)
    c, sup = dev.cylinder, dev.supply
    if force < 0:
        cap, p_need, side = dev.max_pull_force_N(), sup.atmosphere_Pa - force / c.area_b_m2, "B"
    else:
        cap, p_need, side = dev.max_push_force_N(), sup.atmosphere_Pa + force / c.area_a_m2, "A"
    what = "pull" if force < 0 else "push"
    lim = dev.limits.max_force_N
    # the usable force is the lesser of the cylinder's capacity and the device's limit
    pneumatic = (f"chamber {side} would need {p_need / 1e5:.2f} bar abs, the supply gives "
                 f"{sup.pressure_Pa / 1e5:.2f} bar")
    if abs(force) > min(cap, lim):
        if lim <= cap:
            why = (f"limited by the device's force limit (limits.max_force_N; the cylinder's "
                   f"{what} capacity at supply is {cap:.0f} N"
                   + (f": {pneumatic})" if abs(force) > cap else ")"))
        else:
            why = (f"limited by the cylinder's {what} capacity at supply: {pneumatic} "
                   f"(limits.max_force_N {lim:.0f} N)")
        out.append(_fail("device", f"needs a {what} of {abs(force):.0f} N (torque {tau:+.1f} "
                         f"N m): usable {what} {min(cap, lim):.0f} N, {why}", s, **kw))
    elif p_need > dev.limits.max_pressure_Pa:
        out.append(_fail("device", f"chamber {side} would need {p_need / 1e5:.2f} bar abs: "
                         f"above limits.max_pressure_Pa", s, **kw))
    return out, (f, tau, force)


def _report(profile, su, count, failures, notes, peaks, wanted) -> CheckReport:
    per = tuple((mu, wanted[mu]) for mu in profile.muscles if mu in wanted)
    pf = max((f for _, f in per), default=0.0)
    pt = max((p[1] for p in peaks), key=abs, default=None)
    pc = max((p[2] for p in peaks if p[2] is not None), key=abs, default=None)
    return CheckReport(profile.name, profile.origin, su.model.name, su.subject_name,
                       su.device.name if su.device is not None else None, count,
                       tuple(failures), tuple(notes), pf, pt, pc, per, su.q_rest)
