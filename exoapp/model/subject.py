"""Anthropometrics of the exercised leg: the :class:`Subject` and its TOML file.

A subject is the three segments of one leg (thigh, shank, foot) plus the whole-body mass and
height used for scaling. The default subject is the thesis' Table 2 (chapter 3):

=====  ==========  =====================  =========  ==================
seg.   length (m)  COM from proximal (m)  mass (kg)  I about COM (kg m^2)
=====  ==========  =====================  =========  ==================
thigh  0.5         0.244                  10         0.2431
shank  0.45        0.279                  3.5        0.0476
foot   --          0.08 (hypotenuse)      0.99       0.005
=====  ==========  =====================  =========  ==================

The foot has no length in the table: its COM is given as the straight-line ("hypotenuse")
distance from the ankle joint because it lies off the shank axis. We therefore describe it by
that distance ``foot.com_m`` and the angle ``foot.com_angle_rad`` of the ankle->foot-COM line,
measured counter-clockwise (docs/conventions.md) from the distal shank axis (the direction
knee->ankle) at ankle angle 0. The thesis gives no angle; the default is 70 degrees
(1.2217 rad): with the shank vertical the foot COM lies 0.08 sin70 = 0.075 m in front of and
0.08 cos70 = 0.027 m below the ankle. Justification: the foot COM sits about half-way along
the line from the lateral malleolus to the head of the second metatarsal (Dempster/Winter,
"Biomechanics and Motor Control of Human Movement", Table 4.1); the malleolus is about 7 cm
above the sole and the metatarsal heads about 2-3 cm, so that line slopes down by roughly
20 degrees from the horizontal.

The thesis does not give the subject's body mass and height either. The default file uses
75 kg and 1.80 m, which agree with Winter's segment ratios for the shank (3.5/75 = 0.047 vs
0.0465 of body mass; 0.45/1.80 = 0.25 vs 0.246 of height).

File format (all keys required except ``notes``; unknown keys are errors)::

    name = "..."
    notes = "..."                  # optional
    [body]   mass_kg, height_m
    [thigh]  length_m, com_m, mass_kg, inertia_kgm2
    [shank]  length_m, com_m, mass_kg, inertia_kgm2
    [foot]   com_m, com_angle_rad, mass_kg, inertia_kgm2
    [joints] damping_Nms_rad       # optional (default 0): passive joint viscosity

``joints.damping_Nms_rad`` is the passive viscosity of each leg joint (N m s/rad, soft
tissue and joint capsule: ``-c qd`` at hip, knee and ankle), the part of the leg's
resistance to motion that is neither inertia, gravity nor muscle. The simulated plant
applies it (unless its config overrides it) and the session's planner models it, so a
virtual subject whose true model is the controller's has the same passive leg. The shipped
file's 0.3 N m s/rad is an assumption (the thesis gives none; measured relaxed-knee
viscosities are ~0.1-1 N m s/rad).

Every validation failure raises :class:`exoapp.errors.ConfigError` naming the file, the dotted
key and the offending value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import tomli_w

from exoapp.errors import ConfigError, InputError

__all__ = ["Segment", "Foot", "Subject", "DEFAULT_SUBJECT_FILE", "load_subject",
           "save_subject", "subject_from_dict"]

#: The shipped default subject (thesis Table 2).
DEFAULT_SUBJECT_FILE = Path(__file__).resolve().parent.parent / "data" / "subjects" \
    / "thesis_subject.toml"


@dataclass(frozen=True)
class Segment:
    """A straight link (thigh or shank).

    ``length_m`` joint-to-joint length (m); ``com_m`` distance of the centre of mass from the
    proximal joint along the segment axis (m); ``mass_kg`` (kg); ``inertia_kgm2`` moment of
    inertia about the COM, sagittal axis (kg m^2).
    """

    length_m: float
    com_m: float
    mass_kg: float
    inertia_kgm2: float


@dataclass(frozen=True)
class Foot:
    """The foot, known by the position of its COM relative to the ankle.

    ``com_m`` ankle-to-COM straight-line distance (m); ``com_angle_rad`` angle of the
    ankle->COM line, counter-clockwise from the distal shank axis at ankle angle 0 (rad;
    pi/2 would put the COM level with the ankle, in front of it); ``mass_kg`` (kg);
    ``inertia_kgm2`` about the COM (kg m^2).
    """

    com_m: float
    com_angle_rad: float
    mass_kg: float
    inertia_kgm2: float


@dataclass(frozen=True)
class Subject:
    """One subject's leg anthropometrics plus whole-body mass (kg) and height (m)."""

    name: str
    thigh: Segment
    shank: Segment
    foot: Foot
    body_mass_kg: float
    height_m: float
    notes: str = ""
    joint_damping_Nms_rad: float = 0.0

    @property
    def leg_mass_kg(self) -> float:
        """Mass of the three leg segments (kg)."""
        return self.thigh.mass_kg + self.shank.mass_kg + self.foot.mass_kg

    def scaled(self, height_m: float | None = None, mass_kg: float | None = None) -> Subject:
        """This subject scaled to another body height (m) and/or mass (kg).

        Geometric similarity: every length (segment lengths, COM distances) scales with the
        height ratio h = height_m / self.height_m, every mass with the mass ratio
        m = mass_kg / self.body_mass_kg, and every moment of inertia (mass x length^2) with
        m h^2. Angles are unchanged. ``None`` keeps the current value (ratio 1), so
        ``s.scaled()`` equals ``s``. The name is kept.
        """
        h = 1.0 if height_m is None else _ratio("height_m", height_m, self.height_m)
        m = 1.0 if mass_kg is None else _ratio("mass_kg", mass_kg, self.body_mass_kg)
        i = m * h * h

        def seg(s: Segment) -> Segment:
            return Segment(s.length_m * h, s.com_m * h, s.mass_kg * m, s.inertia_kgm2 * i)

        f = self.foot
        return replace(
            self, thigh=seg(self.thigh), shank=seg(self.shank),
            foot=Foot(f.com_m * h, f.com_angle_rad, f.mass_kg * m, f.inertia_kgm2 * i),
            body_mass_kg=self.body_mass_kg if mass_kg is None else float(mass_kg),
            height_m=self.height_m if height_m is None else float(height_m))

    def to_dict(self) -> dict[str, Any]:
        """The TOML-shaped dictionary (inverse of :func:`subject_from_dict`)."""
        d: dict[str, Any] = {"name": self.name}
        if self.notes:
            d["notes"] = self.notes
        d["body"] = {"mass_kg": self.body_mass_kg, "height_m": self.height_m}
        for key in ("thigh", "shank"):
            s: Segment = getattr(self, key)
            d[key] = {"length_m": s.length_m, "com_m": s.com_m, "mass_kg": s.mass_kg,
                      "inertia_kgm2": s.inertia_kgm2}
        f = self.foot
        d["foot"] = {"com_m": f.com_m, "com_angle_rad": f.com_angle_rad,
                     "mass_kg": f.mass_kg, "inertia_kgm2": f.inertia_kgm2}
        if self.joint_damping_Nms_rad:
            d["joints"] = {"damping_Nms_rad": self.joint_damping_Nms_rad}
        return d


def _ratio(name: str, new: float, old: float) -> float:
    if isinstance(new, bool) or not isinstance(new, (int, float)) \
            or not math.isfinite(new) or new <= 0:
        raise InputError(f"Subject.scaled: {name} must be a positive finite number, "
                         f"got {new!r}")
    return float(new) / old


# ---------------------------------------------------------------------------- validation

_SEGMENT_KEYS = ("length_m", "com_m", "mass_kg", "inertia_kgm2")
_FOOT_KEYS = ("com_m", "com_angle_rad", "mass_kg", "inertia_kgm2")
_BODY_KEYS = ("mass_kg", "height_m")
_JOINT_KEYS = ("damping_Nms_rad",)
#: a passive joint viscosity beyond this is a unit or typing error, not a leg
MAX_JOINT_DAMPING_NMS_RAD = 20.0
#: plausibility bounds of a person's file values (units slips: cm for m, g for kg)
HEIGHT_RANGE_M = (0.5, 2.75)
BODY_MASS_RANGE_KG = (10.0, 400.0)
MAX_SEGMENT_LENGTH_M = 1.2
_TOP_KEYS = ("name", "notes", "body", "thigh", "shank", "foot", "joints")


class _Reader:
    """Pulls typed, validated values out of a parsed TOML document."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str | None, message: str, value: object = None) -> ConfigError:
        return ConfigError(message, file=self.source, key=key, value=value)

    def table(self, data: dict[str, Any], key: str, allowed: tuple[str, ...]) -> dict:
        if key not in data:
            raise self.fail(key, "missing table")
        t = data[key]
        if not isinstance(t, dict):
            raise self.fail(key, f"must be a table, got {t!r}", t)
        self.no_unknown(t, allowed, prefix=key + ".")
        return t

    def no_unknown(self, t: dict, allowed: tuple[str, ...], prefix: str = "") -> None:
        for k in t:
            if k not in allowed:
                raise self.fail(prefix + k, f"unknown key (value {t[k]!r}); allowed: "
                                f"{', '.join(allowed)}", t[k])

    def string(self, t: dict, key: str, *, required: bool = True) -> str:
        if key not in t:
            if required:
                raise self.fail(key, "missing key")
            return ""
        v = t[key]
        if not isinstance(v, str):
            raise self.fail(key, f"must be a string, got {v!r}", v)
        if required and not v.strip():
            raise self.fail(key, f"must not be empty, got {v!r}", v)
        return v

    def number(self, t: dict, table: str, key: str, *, positive: bool = True) -> float:
        dotted = f"{table}.{key}"
        if key not in t:
            raise self.fail(dotted, "missing key")
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(dotted, f"must be a number, got {v!r}", v)
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(dotted, f"must be finite, got {v!r}", v)
        if positive and v <= 0:
            raise self.fail(dotted, f"must be > 0, got {v!r}", v)
        return v


def subject_from_dict(data: dict[str, Any], source: str = "<subject>") -> Subject:
    """Build and validate a :class:`Subject` from a TOML-shaped dict.

    ``source`` names the origin (a file path) in error messages. Checks: every key present
    and of the right type, no unknown keys, all numbers finite and > 0 (the foot angle may be
    any finite value in [-pi, pi]), each COM strictly inside its segment, each inertia
    physically possible (radius of gyration not beyond the farther segment end:
    I <= m max(c, L - c)^2), leg mass below body mass, thigh + shank below height.
    """
    r = _Reader(source)
    if not isinstance(data, dict):
        raise r.fail(None, f"a subject must be a table, got {data!r}", data)
    r.no_unknown(data, _TOP_KEYS)
    name = r.string(data, "name")
    notes = r.string(data, "notes", required=False)

    segs = {}
    for key in ("thigh", "shank"):
        t = r.table(data, key, _SEGMENT_KEYS)
        length, com, mass, inertia = (r.number(t, key, k) for k in _SEGMENT_KEYS)
        if length > MAX_SEGMENT_LENGTH_M:
            raise r.fail(f"{key}.length_m", f"must be <= {MAX_SEGMENT_LENGTH_M:g} m (metres, "
                         f"not cm?), got {length!r}", length)
        if com >= length:
            raise r.fail(f"{key}.com_m", f"COM must lie inside the segment "
                         f"(0 < com_m < length_m = {length!r}), got {com!r}", com)
        i_max = mass * max(com, length - com) ** 2
        if inertia > i_max:
            raise r.fail(f"{key}.inertia_kgm2", f"impossible for a {mass!r} kg, "
                         f"{length!r} m segment (must be <= m*max(c, L-c)^2 = "
                         f"{i_max:.4g}), got {inertia!r}", inertia)
        segs[key] = Segment(length, com, mass, inertia)

    t = r.table(data, "foot", _FOOT_KEYS)
    angle = r.number(t, "foot", "com_angle_rad", positive=False)
    if abs(angle) > math.pi:
        raise r.fail("foot.com_angle_rad", f"must be in [-pi, pi] (radians, not degrees?), "
                     f"got {angle!r}", angle)
    foot = Foot(r.number(t, "foot", "com_m"), angle, r.number(t, "foot", "mass_kg"),
                r.number(t, "foot", "inertia_kgm2"))

    t = r.table(data, "body", _BODY_KEYS)
    body_mass = r.number(t, "body", "mass_kg")
    height = r.number(t, "body", "height_m")
    lo, hi = HEIGHT_RANGE_M
    if not lo <= height <= hi:
        raise r.fail("body.height_m", f"must be in [{lo:g}, {hi:g}] m (a person's height in "
                     f"metres, not cm?), got {height!r}", height)
    lo, hi = BODY_MASS_RANGE_KG
    if not lo <= body_mass <= hi:
        raise r.fail("body.mass_kg", f"must be in [{lo:g}, {hi:g}] kg (kilograms, not "
                     f"grams or pounds?), got {body_mass!r}", body_mass)
    leg_mass = segs["thigh"].mass_kg + segs["shank"].mass_kg + foot.mass_kg
    if body_mass <= leg_mass:
        raise r.fail("body.mass_kg", f"must exceed the leg's mass {leg_mass!r} kg, "
                     f"got {body_mass!r}", body_mass)
    leg_length = segs["thigh"].length_m + segs["shank"].length_m
    if height <= leg_length:
        raise r.fail("body.height_m", f"must exceed thigh + shank length {leg_length!r} m, "
                     f"got {height!r}", height)
    damping = 0.0
    if "joints" in data:
        t = r.table(data, "joints", _JOINT_KEYS)
        damping = r.number(t, "joints", "damping_Nms_rad", positive=False)
        if not 0 <= damping <= MAX_JOINT_DAMPING_NMS_RAD:
            raise r.fail("joints.damping_Nms_rad", f"must be in [0, "
                         f"{MAX_JOINT_DAMPING_NMS_RAD:g}] N m s/rad (a relaxed knee: "
                         f"~0.1-1), got {damping!r}", damping)
    return Subject(name=name, thigh=segs["thigh"], shank=segs["shank"], foot=foot,
                   body_mass_kg=body_mass, height_m=height, notes=notes,
                   joint_damping_Nms_rad=damping)


def builtin_subjects() -> dict[str, Path]:
    """Shipped subject files by name (``thesis`` for ``thesis_subject.toml``)."""
    folder = DEFAULT_SUBJECT_FILE.parent
    out = {p.stem: p for p in folder.glob("*.toml")}
    out.update({p.stem.removesuffix("_subject"): p for p in folder.glob("*_subject.toml")})
    return out


def load_subject(path: str | Path | None = None) -> Subject:
    """Read and validate a subject TOML file or a shipped subject's name (default:
    :data:`DEFAULT_SUBJECT_FILE`)."""
    p = DEFAULT_SUBJECT_FILE if path is None else Path(path)
    if not p.exists() and p.suffix == "" and p.parent == Path("."):
        shipped = builtin_subjects()
        if p.name in shipped:
            p = shipped[p.name]
        else:
            raise ConfigError(f"subject file not found (shipped subjects: "
                              f"{', '.join(sorted(shipped))})", file=str(p))
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as e:
        raise ConfigError("subject file not found", file=str(p)) from e
    except OSError as e:
        raise ConfigError(f"cannot read subject file: {e.strerror or e}", file=str(p)) from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a text (UTF-8) file: {e.reason} at byte {e.start}",
                          file=str(p)) from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"invalid TOML: {e}", file=str(p)) from e
    return subject_from_dict(data, source=str(p))


def save_subject(subject: Subject, path: str | Path) -> None:
    """Write ``subject`` as a TOML file that :func:`load_subject` reads back unchanged."""
    p = Path(path)
    try:
        with open(p, "wb") as fh:
            tomli_w.dump(subject.to_dict(), fh)
    except OSError as e:
        raise ConfigError(f"cannot write subject file: {e.strerror or e}", file=str(p)) from e
