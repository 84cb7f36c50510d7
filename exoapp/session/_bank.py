"""The thesis' force bank in a session: ``inverse_method = "bank"`` (docs/protocols.md).

The thesis precomputed, for a profile and a few knee velocities, the cylinder force versus
knee angle (4th-order fits, :mod:`exoapp.optimize.bank`) and looked the force up at run
time. With ``inverse_method = "bank"`` a session does the same:

* At session start (before the backend is opened; never in the control loop) every set
  gets a bank built for the session's model, subject, device, target muscle and posture
  (the seated hip, ankle 0: the posture the exact path uses), the knee row, and the set's
  profile with its parameters, over the set's range of motion. Sets with the same inputs
  share one bank; banks are also kept in memory by their inputs' digest for later sessions
  of the same process (a batch).
* Velocity grid: ``[bank] velocities_rad_s``, else per set every multiple of half the
  set's knee velocity up to the protocol's knee velocity limit (the supervisor faults
  beyond it) in both directions, at most 41 velocities (coarser steps beyond that).
* Per tick in TRACK the planner takes the cylinder force from the bank (``[bank] lookup``:
  ``"nearest"`` velocity, the thesis, or ``"interp"``) at the knee estimate inside the set's
  range of motion (outside it the tick is solved exactly: a 4th-order fit is not
  extrapolated), instead of the exact inverse;
  the profile's desired force, the supervisor and the recording are unchanged, and the
  model-predicted muscle forces are the forward static optimization's for the force
  commanded. Where the way back's rate limit (planner.py) lowers the target force below
  the profile's, the bank has no entry: that tick is solved by the exact inverse (counted
  with the ticks outside the range in the manifest's ``exact_ticks``; scaling the bank's
  muscle torque instead missed by 24 N of cylinder force where the vasti saturate). The
  start load of the EMG wait (one solve at the transition) is exact in both methods.
* Accuracy: each bank's ``lookup_error_N`` bounds the difference between its lookup and the
  exact inverse (the same profile evaluation, at the same knee angle and velocity) over the
  set's range and every velocity within the limit: the worst fit error (4x denser knee
  grid than the fit's, at the grid velocities) plus the worst error of looking up the exact
  values at the grid velocities instead of the velocity itself (21 knee angles; on and
  either side of each grid velocity and midpoint, and at the limit). A profile is banked as
  a function of knee angle and velocity: its direction is the sign of the velocity and its
  time the steady repetition's (:func:`exoapp.profile.bridge.state_at`).

Refused at validation (:func:`check`): indirect sets (no inverse per tick to bank: the knee
muscle torque is held), profiles that depend on the repetition, set, ``t`` or
``direction`` (the bank's states do not carry them as a session does) or whose
dependencies are unknown (a Python profile that does not declare ``uses()``), constrained
joints other than the knee, and a velocity grid that does not cover every set's velocity in
both directions.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from exoapp.optimize.bank import POLY_ORDER
from exoapp.session.codes import Mode

__all__ = ["BankSpec", "SetBank", "check", "velocity_grid", "session_banks",
           "manifest_record", "LOOKUPS", "FIT_POINTS", "MAX_VELOCITIES"]

LOOKUPS = ("nearest", "interp")
FIT_POINTS = 41             # knee angles per velocity of each fit
MAX_VELOCITIES = 41         # of a default grid
_CHECK_KNEES = 21           # knee angles of the lookup-error check
_CACHE: dict[str, Any] = {}
_CACHE_MAX = 64


@dataclass(frozen=True)
class BankSpec:
    """The protocol's ``[bank]``: ``velocities_rad_s`` None = the default grid per set."""

    velocities_rad_s: tuple[float, ...] | None
    lookup: str


@dataclass(frozen=True)
class SetBank:
    """One set's bank, its lookup mode and its measured accuracy (see the module doc)."""

    bank: Any                       # exoapp.optimize.bank.ForceBank
    lookup: str
    lookup_error_N: float
    velocity_limit_rad_s: float
    posture: tuple[float, float]
    digest: str

    def covers(self, knee: float) -> bool:
        """The knee is inside the bank's range (outside it the planner solves exactly:
        the bank's end value there is not the physics at the real knee)."""
        lo, hi = self.bank.knee_range_rad
        return lo <= knee <= hi

    def force(self, knee: float, knee_v: float) -> float:
        """Cylinder force (N) at a knee inside the bank's range and a velocity."""
        return self.bank.lookup(knee, knee_v, self.lookup)

    def record(self) -> dict:
        """What the manifest says of this bank: its parameters, accuracy, digest and the
        bank itself (``exoapp-force-bank/1``, as ``exoapp bank show`` reads it)."""
        return {"digest": self.digest, "lookup": self.lookup, "poly_order": POLY_ORDER,
                "fit_points": FIT_POINTS, "hip_rad": self.posture[0],
                "ankle_rad": self.posture[1], "constrained_joints": ["knee"],
                "knee_range_rad": list(self.bank.knee_range_rad),
                "velocities_rad_s": list(self.bank.velocities_rad_s),
                "fit_error_N": max(self.bank.worst_error_N),
                "lookup_error_N": self.lookup_error_N,
                "lookup_error_velocity_range_rad_s": [-self.velocity_limit_rad_s,
                                                      self.velocity_limit_rad_s],
                "bank": self.bank.to_json()}


# ------------------------------------------------------------------ validation
def check(r, data: dict, method: str, sets, limits, joints) -> BankSpec | None:
    """The protocol's bank settings, or a one-line refusal naming file, key and value
    (the module doc); None for ``inverse_method = "exact"``."""
    t = r.table(data, "bank", allowed=("velocities_rad_s", "lookup"))
    if method != "bank":
        if "bank" in data:
            raise r.fail("bank", f"only for inverse_method = 'bank' (this protocol's is "
                         f"'{method}')", t)
        return None
    if tuple(joints) != ("knee",):
        raise r.fail("constrained_joints", "inverse_method = 'bank' banks the knee row "
                     "only (the thesis' bank); use [\"knee\"] or inverse_method = 'exact'",
                     list(joints))
    for s in sets:
        key = f"sets[{s.index}]"
        if s.mode is Mode.INDIRECT:
            raise r.fail(f"{key}.mode", "inverse_method = 'bank' has no indirect mode: an "
                         "indirect set holds the knee muscle torque and solves no inverse "
                         "per tick, so there is nothing to bank; use mode = 'direct' or "
                         "inverse_method = 'exact'", "indirect")
        uses = s.profile_impl.uses()
        if uses is None:
            raise r.fail(f"{key}.profile", f"profile '{s.profile}' does not declare what it "
                         "depends on (a Python profile without uses()): a force bank is a "
                         "table over knee angle and velocity and could drop a dependence on "
                         "the repetition or set; use inverse_method = 'exact'", s.profile)
        if uses & {"rep", "set", "t", "direction"}:
            raise r.fail(f"{key}.profile", f"profile '{s.profile}' depends on "
                         f"{', '.join(sorted(uses & {'rep', 'set', 't', 'direction'}))}: a "
                         "force bank is a table over knee angle and velocity only; use "
                         "inverse_method = 'exact'", s.profile)
    lookup = r.string(t, "lookup", "bank", "nearest", choices=LOOKUPS)
    return BankSpec(_velocities(r, t, sets, limits), lookup)


def _velocities(r, t: dict, sets, limits) -> tuple[float, ...] | None:
    if "velocities_rad_s" not in t:
        return None
    key, v = "bank.velocities_rad_s", t["velocities_rad_s"]
    if not isinstance(v, list) or not v or any(
            isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)
            for x in v):
        raise r.fail(key, "must be a non-empty list of finite numbers (rad/s)", v)
    vels = tuple(sorted(float(x) for x in v))
    if len(set(vels)) != len(vels):
        raise r.fail(key, "lists a velocity twice", v)
    lim = limits.max_knee_velocity_rad_s
    if max(abs(x) for x in vels) > lim + 1e-9:
        hint = " (rad/s, not deg/s?)" if max(abs(x) for x in vels) > 2 * math.pi else ""
        raise r.fail(key, f"beyond the knee velocity limit +-{lim:g} rad/s "
                     f"(limits.max_knee_velocity_rad_s): never reached{hint}", v)
    for s in sets:
        sv = s.knee_velocity_rad_s
        if vels[0] > -sv + 1e-9 or vels[-1] < sv - 1e-9:
            raise r.fail(key, f"does not cover set {s.index + 1}'s knee velocity: the grid "
                         f"spans [{vels[0]:g}, {vels[-1]:g}] rad/s, the set moves at "
                         f"+-{sv:g} rad/s (extending and returning)", v)
    return vels


def velocity_grid(p, cs) -> tuple[float, ...]:
    """The velocities of set ``cs``'s bank (the module doc)."""
    if p.bank is not None and p.bank.velocities_rad_s is not None:
        return p.bank.velocities_rad_s
    lim = p.limits.max_knee_velocity_rad_s
    step = 0.5 * cs.knee_velocity_rad_s
    n = math.ceil(lim / step - 1e-9)
    half = (MAX_VELOCITIES - 1) // 2
    if n > half:
        n, step = half, lim / half
    return tuple(k * step for k in range(-n, n + 1))


# ------------------------------------------------------------------ session start
def session_banks(p, *, model, leg, device, inverse, posture, subject_digest: str) -> dict:
    """{set index: :class:`SetBank`} for a bank protocol, {} for an exact one."""
    if p.inverse_method != "bank":
        return {}
    from exoapp.model.device import device_hash
    from exoapp.optimize.bank import BankKey, digest_of
    from exoapp.profile.bridge import profile_digest

    out = {}
    for cs in p.sets:
        prof = cs.profile_impl
        key = BankKey(model.digest, subject_digest, device_hash(device),
                      profile_digest(prof, dict(cs.parameters)))
        vels = velocity_grid(p, cs)
        lim = p.limits.max_knee_velocity_rad_s
        lookup = p.bank.lookup if p.bank is not None else "nearest"
        inputs = digest_of({"key": key.__dict__, "muscle": p.target_muscle,
                            "range": list(cs.range_rad), "velocities": list(vels),
                            "points": FIT_POINTS, "posture": list(posture), "lookup": lookup,
                            "limit": lim, "joints": list(p.constrained_joints)})
        sb = _CACHE.get(inputs)
        if sb is None:
            sb = _build(p, cs, key, vels, lim, lookup, inverse, device.linkage, posture)
            if len(_CACHE) >= _CACHE_MAX:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[inputs] = sb
        out[cs.index] = sb
    return out


def _build(p, cs, key, vels, lim, lookup, inverse, linkage, posture) -> SetBank:
    import numpy as np

    from exoapp.optimize.bank import build_bank, digest_of
    from exoapp.profile.bridge import state_at

    prof, params, muscle = cs.profile_impl, cs.parameters, p.target_muscle
    hip, ankle = float(posture[0]), float(posture[1])

    def desired(knee: float, v: float) -> float:
        return float(prof.desired(state_at(prof, knee, v), params)[muscle])

    def exact(knee: float, v: float) -> float:
        r = inverse.solve(muscle, desired(knee, v), [hip, knee, ankle], [0.0, v, 0.0])
        return linkage.force_from_torque(knee, r.actuator_torque_Nm)

    bank = build_bank(inverse, linkage, muscle, desired, key, cs.range_rad, vels,
                      n_points=FIT_POINTS, hip=hip, ankle=ankle, profile_name=prof.name)
    g = bank.velocities_rad_s
    test = set(g) | {-lim, lim}
    for a, b in zip(g, g[1:]):
        eps = 1e-6 * (b - a)
        test |= {a + eps, b - eps, 0.5 * (a + b) - eps, 0.5 * (a + b) + eps}
    test = sorted(v for v in test if -lim <= v <= lim)
    # the lookup's error at (k, v) is at most the fit's at the grid velocities it uses plus
    # what using those velocities costs: the same lookup of the exact values there (a
    # "bank" of constants, through ForceBank.lookup itself) against the exact value at v
    quantization = 0.0
    for knee in np.linspace(cs.range_rad[0], cs.range_rad[1], _CHECK_KNEES):
        k = float(knee)
        ideal = dataclasses.replace(bank, coeffs=tuple((0.0,) * 4 + (exact(k, x),) for x in g))
        for v in test:
            quantization = max(quantization, abs(ideal.lookup(k, v, lookup) - exact(k, v)))
    err = max(bank.worst_error_N) + quantization
    return SetBank(bank, lookup, float(err), float(lim), (hip, ankle),
                   digest_of(bank.to_json()))


def manifest_record(p, banks: dict, planner=None) -> dict:
    """The manifest's ``inverse``: the method, and for a bank session every set's bank
    (:meth:`SetBank.record`); with ``planner`` (the session's end) the ticks the way back's
    rate limit lowered the target on (solved exactly)."""
    rec: dict = {"method": p.inverse_method}
    if banks:
        rec["banks"] = [{"set": i + 1, **banks[i].record()} for i in sorted(banks)]
        if planner is not None:
            rec["exact_ticks"] = int(planner.bank_limited_ticks)
    return rec
