"""Muscle model as data: muscle groups, maximum forces and moment-arm functions.

The model lives in a TOML file (default: ``exoapp/data/models/thesis.toml``, the thesis'
Tables 1 and 3 verbatim). :func:`load_model` validates it and reports the file, muscle and
field at fault; a moment arm beyond :data:`MAX_MOMENT_ARM_M` anywhere in the joint's range
is refused (with a "looks like cm?" hint where /100 would make it plausible).

**Joint-torque sign convention (owned here).** ``tau = A(q) f`` with the sign of the
thesis' Table 3: positive = hip extension, knee flexion, ankle plantarflexion (clockwise,
opposite to the angles; see ``docs/conventions.md``). A muscle's *declared* function at a
joint therefore implies the sign of its moment arm:

=========  =================  =================
joint      positive (+)       negative (-)
=========  =================  =================
hip        extensor           flexor
knee       flexor             extensor
ankle      plantarflexor      dorsiflexor
=========  =================  =================

Loading warns (``ModelWarning``, also kept in ``MuscleModel.warnings``) where a moment arm's
sign contradicts the declared function somewhere in the joint's range: the thesis table
does so once, for the rectus femoris at the hip (SEED-NOTES 7.7). The default model keeps
it verbatim; ``thesis_corrected.toml`` flips it.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from exoapp.errors import ModelError

JOINTS: tuple[str, ...] = ("hip", "knee", "ankle")
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}

#: declared function -> required sign of the moment arm, per joint
FUNCTION_SIGN: dict[str, dict[str, int]] = {
    "hip": {"extensor": +1, "flexor": -1},
    "knee": {"flexor": +1, "extensor": -1},
    "ankle": {"plantarflexor": +1, "dorsiflexor": -1},
}

FORMS: dict[str, tuple[str, ...]] = {
    "poly": ("coeffs",),
    "const": ("value",),
    "expsin": ("amplitude", "rate", "offset"),
    "offset_linear": ("slope", "shift", "offset"),
}
#: the parameters of each form that are lengths (m, m/rad, m/rad^2; scaled by a unit slip)
_LENGTHS: dict[str, tuple[str, ...]] = {"const": ("value",), "expsin": ("amplitude", "offset"),
                                        "offset_linear": ("slope", "offset")}

#: |moment arm| (m) beyond which no human leg muscle's moment arm is plausible, anywhere in
#: the joint range (loading refuses it: a length typed in cm or mm). Knee and ankle arms are
#: a few cm; the hip's quadratic fits reach further at a seated posture (the thesis' rectus
#: femoris: 0.19 m at 1.75 rad), hence its wider bound.
MAX_MOMENT_ARM_M: dict[str, float] = {"hip": 0.25, "knee": 0.15, "ankle": 0.15}


class ModelWarning(UserWarning):
    """A model that loads but looks physiologically inconsistent."""


@dataclass(frozen=True)
class MomentArm:
    """One moment-arm function r(theta) in metres of one muscle at one joint."""

    joint: str
    function: str
    form: str
    params: tuple[float, ...]

    def compiled(self) -> Callable[[float], float]:
        """The same function as a branch-free closure (the per-tick hot path)."""
        p = self.params
        exp, sin = math.exp, math.sin
        if self.form == "poly":
            if len(p) == 3:
                c0, c1, c2 = p
                return lambda t: c0 + t * (c1 + t * c2)
            return self.__call__
        if self.form == "const":
            c = p[0]
            return lambda t: c
        if self.form == "expsin":
            a, b, c = p
            return lambda t: a * exp(b * t * t) * sin(-t) + c
        a, s_, c = p
        return lambda t: a * (t + s_) + c

    def __call__(self, theta: float) -> float:
        p = self.params
        if self.form == "poly":
            acc = 0.0
            for c in reversed(p):
                acc = acc * theta + c
            return acc
        if self.form == "const":
            return p[0]
        if self.form == "expsin":
            return p[0] * math.exp(p[1] * theta * theta) * math.sin(-theta) + p[2]
        return p[0] * (theta + p[1]) + p[2]  # offset_linear


@dataclass(frozen=True)
class Muscle:
    name: str
    label: str
    f_max_N: float
    arms: tuple[MomentArm, ...]

    def spans(self, joint: str) -> bool:
        return any(a.joint == joint for a in self.arms)


@dataclass(frozen=True)
class MuscleModel:
    """A validated musculoskeletal model (immutable)."""

    name: str
    description: str
    source: str
    specific_tension_N_per_cm2: float
    joint_ranges_rad: dict[str, tuple[float, float]]
    muscles: tuple[Muscle, ...]
    digest: str
    #: sign contradictions (also emitted as ModelWarning at load)
    warnings: tuple[str, ...] = ()
    #: softer findings, e.g. a fit crossing zero inside the range
    notes: tuple[str, ...] = ()
    _entries: tuple[tuple[int, int, Callable[[float], float]], ...] = field(
        default=(), repr=False, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    @property
    def f_max(self) -> np.ndarray:
        return np.array([m.f_max_N for m in self.muscles])

    def index(self, muscle: str) -> int:
        for i, m in enumerate(self.muscles):
            if m.name == muscle:
                return i
        raise ModelError(f"unknown muscle '{muscle}' (known: {', '.join(self.names)})",
                         file=self.source)

    def pcsa_cm2(self) -> np.ndarray:
        """Physiological cross-sectional areas f_max / sigma (cm^2)."""
        return self.f_max / self.specific_tension_N_per_cm2

    def moment_arms(self, q) -> np.ndarray:
        """A(q), shape (3, n_muscles), metres, in the joint-torque convention above."""
        n = len(self.muscles)
        flat = [0.0] * (3 * n)
        q0, q1, q2 = float(q[0]), float(q[1]), float(q[2])
        qs = (q0, q1, q2)
        for j, i, fn in self._entries:
            flat[j * n + i] = fn(qs[j])
        return np.array(flat).reshape(3, n)

    def check_posture(self, q) -> None:
        """Raise :class:`InputError` if ``q`` is non-finite or outside the model's range."""
        from exoapp.errors import InputError

        ranges = self.joint_ranges_rad
        for j, joint in enumerate(JOINTS):
            v = float(q[j])
            lo, hi = ranges[joint]
            if lo - 1e-9 <= v <= hi + 1e-9:
                continue
            if not math.isfinite(v):
                raise InputError(f"{joint} angle is {v}: must be a finite number (rad)")
            deg = math.radians(v)
            hint = (f" ({v:g} looks like degrees: {v:g} deg = {deg:.4g} rad)"
                    if abs(v) > 2 * math.pi and lo - 1e-9 <= deg <= hi + 1e-9 else "")
            raise InputError(
                f"{joint} angle {v:.4g} rad is outside the model '{self.name}' range "
                f"[{lo:.4g}, {hi:.4g}] rad{hint}")


DEFAULT_MODEL = "thesis"


def _builtin(name: str) -> Path:
    return Path(str(resources.files("exoapp") / "data" / "models" / f"{name}.toml"))


def builtin_models() -> list[str]:
    folder = Path(str(resources.files("exoapp") / "data" / "models"))
    return sorted(p.stem for p in folder.glob("*.toml"))


def load_model(path: str | Path | None = None) -> MuscleModel:
    """Load and validate a model file; ``None`` or a built-in name loads a shipped one."""
    if path is None:
        path = _builtin(DEFAULT_MODEL)
    elif not str(path).endswith(".toml") and str(path) in builtin_models():
        path = _builtin(str(path))
    path = Path(path)
    src = str(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ModelError(f"cannot read model file: {e.strerror}", file=src) from e
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ModelError(f"not valid TOML: {e}", file=src) from e
    return _build(data, src, hashlib.sha256(raw).hexdigest()[:16])


def _num(v, src, key, *, positive=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ModelError(f"must be a number, got {v!r}", file=src, key=key, value=v)
    v = float(v)
    if not math.isfinite(v):
        raise ModelError(f"must be finite, got {v!r}", file=src, key=key, value=v)
    if positive and v <= 0:
        raise ModelError(f"must be > 0, got {v!r}", file=src, key=key, value=v)
    return v


def _unknown(table: dict, allowed: set[str], src: str, prefix: str) -> None:
    for k in table:
        if k not in allowed:
            raise ModelError(f"unknown key (allowed: {', '.join(sorted(allowed))})",
                             file=src, key=f"{prefix}{k}", value=table[k])


def _build(data: dict, src: str, digest: str) -> MuscleModel:
    _unknown(data, {"name", "description", "specific_tension_N_per_cm2", "joints",
                    "muscles"}, src, "")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ModelError("missing or empty model name", file=src, key="name", value=name)
    sigma = _num(data.get("specific_tension_N_per_cm2", 31.39), src,
                 "specific_tension_N_per_cm2", positive=True)
    joints = data.get("joints")
    if not isinstance(joints, dict):
        raise ModelError("missing [joints] table", file=src, key="joints")
    _unknown(joints, set(JOINTS), src, "joints.")
    ranges: dict[str, tuple[float, float]] = {}
    for jn in JOINTS:
        jt = joints.get(jn)
        key = f"joints.{jn}.range_rad"
        if not isinstance(jt, dict) or "range_rad" not in jt:
            raise ModelError("missing joint range", file=src, key=key)
        _unknown(jt, {"range_rad"}, src, f"joints.{jn}.")
        r = jt["range_rad"]
        if not isinstance(r, list) or len(r) != 2:
            raise ModelError("must be [low, high]", file=src, key=key, value=r)
        lo, hi = (_num(x, src, key) for x in r)
        if max(abs(lo), abs(hi)) > 2 * math.pi:
            raise ModelError(f"[{lo:g}, {hi:g}]: a bound beyond +-2 pi rad (+-360 deg) is "
                             f"not a plausible joint angle; it looks like degrees (in "
                             f"radians that is "
                             f"[{math.radians(lo):.4g}, {math.radians(hi):.4g}])",
                             file=src, key=key, value=r)
        if not lo < hi:
            raise ModelError(f"[{lo:g}, {hi:g}]: low must be below high", file=src,
                             key=key, value=r)
        ranges[jn] = (lo, hi)
    mtab = data.get("muscles")
    if not isinstance(mtab, dict) or not mtab:
        raise ModelError("missing or empty [muscles] table", file=src, key="muscles")
    muscles: list[Muscle] = []
    notes: list[str] = []
    warns: list[str] = []
    for mname, mt in mtab.items():
        pre = f"muscles.{mname}"
        if not isinstance(mt, dict):
            raise ModelError("must be a table", file=src, key=pre, value=mt)
        _unknown(mt, {"label", "f_max_N", *JOINTS}, src, pre + ".")
        if "f_max_N" not in mt:
            raise ModelError("missing f_max_N", file=src, key=f"{pre}.f_max_N")
        fmax = _num(mt["f_max_N"], src, f"{pre}.f_max_N", positive=True)
        arms = []
        for jn in JOINTS:
            if jn in mt:
                arm = _arm(mt[jn], src, f"{pre}.{jn}", jn)
                _check_magnitude(mname, arm, ranges[jn], src, f"{pre}.{jn}")
                arms.append(arm)
                note = _sign_note(mname, arm, ranges[jn])
                if note:
                    (warns if note[0] == "warning" else notes).append(note[1])
        if not arms:
            raise ModelError("muscle spans no joint", file=src, key=pre)
        muscles.append(Muscle(mname, str(mt.get("label", mname.replace("_", " "))),
                              fmax, tuple(arms)))
    entries = tuple((JOINT_INDEX[a.joint], i, a.compiled()) for i, m in enumerate(muscles)
                    for a in m.arms)
    for n in warns:
        warnings.warn(f"{src}: {n}", ModelWarning, stacklevel=3)
    return MuscleModel(name, str(data.get("description", "")), src, sigma, ranges,
                       tuple(muscles), digest, tuple(warns), tuple(notes), entries)


def _arm(t, src: str, key: str, joint: str) -> MomentArm:
    if not isinstance(t, dict):
        raise ModelError("must be a table {function, form, ...}", file=src, key=key, value=t)
    function = t.get("function")
    if function not in FUNCTION_SIGN[joint]:
        raise ModelError(f"function must be one of {sorted(FUNCTION_SIGN[joint])}",
                         file=src, key=f"{key}.function", value=function)
    form = t.get("form")
    if form not in FORMS:
        raise ModelError(f"form must be one of {sorted(FORMS)}", file=src,
                         key=f"{key}.form", value=form)
    _unknown(t, {"function", "form", *FORMS[form]}, src, key + ".")
    if form == "poly":
        c = t.get("coeffs")
        if not isinstance(c, list) or not c:
            raise ModelError("coeffs must be a non-empty list [c0, c1, ...]", file=src,
                             key=f"{key}.coeffs", value=c)
        params = tuple(_num(x, src, f"{key}.coeffs") for x in c)
    else:
        params = []
        for p in FORMS[form]:
            if p not in t:
                raise ModelError(f"missing '{p}' for form '{form}'", file=src,
                                 key=f"{key}.{p}")
            params.append(_num(t[p], src, f"{key}.{p}"))
        params = tuple(params)
    return MomentArm(joint, function, form, params)


def _peak(arm: MomentArm, rng: tuple[float, float]) -> tuple[float, float]:
    """(theta, r) where |r(theta)| is largest on the joint range (sampled)."""
    thetas = np.linspace(rng[0], rng[1], 201)
    vals = [arm(float(t)) for t in thetas]
    i = int(np.argmax(np.abs(vals)))
    return float(thetas[i]), vals[i]


def _check_magnitude(muscle: str, arm: MomentArm, rng: tuple[float, float], src: str,
                     key: str) -> None:
    """Refuse a moment arm beyond :data:`MAX_MOMENT_ARM_M` anywhere in the joint range,
    naming the length parameter at fault and, where /100 (/1000) would make the arm
    plausible, that it looks like cm (mm)."""
    bound = MAX_MOMENT_ARM_M[arm.joint]
    at, peak = _peak(arm, rng)
    if abs(peak) <= bound:
        return
    names = (tuple(f"coeffs[{i}]" for i in range(len(arm.params))) if arm.form == "poly"
             else FORMS[arm.form])
    lengths = [i for i, n in enumerate(names)
               if arm.form == "poly" or n in _LENGTHS[arm.form]]
    big = [i for i in lengths if abs(arm.params[i]) > bound]
    culprit = big if len(big) == 1 else lengths
    field_key, value = key, peak
    if len(big) == 1:
        what = f"{names[big[0]]} = {arm.params[big[0]]:g} looks"
        field_key = f"{key}.{'coeffs' if arm.form == 'poly' else names[big[0]]}"
        value = arm.params[big[0]]
    else:
        what = "its lengths look"
    hint = ""
    for scale, unit in ((100, "cm"), (1000, "mm")):
        fixed = MomentArm(arm.joint, arm.function, arm.form, tuple(
            p / scale if i in culprit else p for i, p in enumerate(arm.params)))
        if abs(_peak(fixed, rng)[1]) <= bound:
            hint = (f"; {what} like {unit}? (/ {scale}: the arm peaks at "
                    f"{_peak(fixed, rng)[1]:+.4g} m)")
            break
    raise ModelError(f"{muscle}'s {arm.joint} moment arm reaches {peak:+.4g} m (at "
                     f"{at:.3g} rad): beyond +-{bound:g} m, not a plausible human "
                     f"{arm.joint} moment arm (m){hint}", file=src, key=field_key,
                     value=value)


def _sign_note(muscle: str, arm: MomentArm, rng: tuple[float, float]) -> tuple[str, str] | None:
    """Compare the moment arm's sign with the declared function over the joint's range.

    Returns ``("warning", text)`` where the sign is wrong over the whole range (the
    function is contradicted), ``("note", text)`` where a fit merely crosses zero inside
    the range (e.g. the thesis' hip quadratics at high flexion), else ``None``.
    """
    want = FUNCTION_SIGN[arm.joint][arm.function]
    thetas = np.linspace(rng[0], rng[1], 81)
    wrong = [float(t) for t in thetas if arm(float(t)) * want < 0]
    if not wrong:
        return None
    where = f"muscles.{muscle}.{arm.joint}"
    need = "+" if want > 0 else "-"
    if len(wrong) == len(thetas):
        return ("warning", f"{where}: declared {arm.function} but the moment arm has the "
                f"opposite sign over the whole range (a {arm.joint} {arm.function} needs "
                f"{need} in the joint-torque convention; "
                f"e.g. {arm(0.0 if rng[0] <= 0 <= rng[1] else rng[0]):+.4f} m)")
    return ("note", f"{where}: moment arm changes sign inside the joint range: contradicts "
            f"'{arm.function}' on [{min(wrong):.2f}, {max(wrong):.2f}] rad")
