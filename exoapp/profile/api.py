"""The muscle-profile API: what a profile is given, what it declares, what it returns.

A profile says how hard one target muscle should work at each moment of an exercise: the
desired muscle force (N) as a function of the :class:`ProfileState` (knee angle and velocity,
time in the repetition, repetition and set index, direction of motion) and of its declared
parameters (:class:`ProfileParam`). It never sees the hardware: it gets a frozen state in and
gives a frozen :class:`DesiredForce` out; the inverse solver turns that into an actuator
torque, the controller into valve commands.

Write one in Python by subclassing :class:`Profile` and overriding the hook ``_force``::

    class Ramp(Profile):
        name = "rf_ramp"
        muscles = ("rectus_femoris",)
        rom_rad = (-math.pi / 2, -math.pi / 4)
        params = (ProfileParam("start_N", "N", (0.0, 800.0), 200.0),)

        def _force(self, state, p):
            return p["start_N"] + 300.0 * self.position(state.knee_rad)

The public :meth:`Profile.desired` (owned by the base class) validates the state and the
parameters, calls the hook and checks its result (finite, >= 0, one value per target
muscle), so a faulty profile raises :class:`exoapp.errors.ProfileError` naming itself.
Declarative (TOML) profiles are instances of the same class (``exoapp.profile.declarative``).

Conventions (docs/conventions.md): knee 0 = straight, -pi/2 = bent 90 degrees; the knee
velocity is > 0 while the knee *extends*. ``direction`` is +1 extending, -1 flexing, 0 still
(by default the sign of the velocity; a session may set it while holding at a turning point).
``repetition`` and ``set_index`` count from 0. ``time_s`` restarts at 0 with each repetition.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

from exoapp.errors import ProfileError

__all__ = ["ProfileState", "ProfileParam", "DesiredForce", "ProfileInfo", "Profile",
           "check_unit", "DEFAULT_MAX_VELOCITY_RAD_S", "NAME_RE", "COUNT_LIMITS"]

#: the thesis exercise: "slow constant velocity (below 45 deg/s)"
DEFAULT_MAX_VELOCITY_RAD_S = math.radians(45.0)
NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
#: the most ``repetitions`` (a set) and ``sets`` a profile may declare (at least 1 each)
COUNT_LIMITS = MappingProxyType({"repetitions": 1000, "sets": 100})
_PROFILE_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]*$")


def _finite(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProfileError(f"{what} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ProfileError(f"{what} must be finite, got {v!r}")
    return v


@dataclass(frozen=True)
class ProfileState:
    """The state a profile sees (SI units).

    ``knee_rad`` knee angle; ``knee_velocity_rad_s`` (> 0 extending); ``time_s`` since the
    start of this repetition; ``repetition`` and ``set_index`` (from 0); ``direction`` +1
    extending, -1 flexing, 0 still (``None``: the sign of the velocity).
    """

    knee_rad: float
    knee_velocity_rad_s: float = 0.0
    time_s: float = 0.0
    repetition: int = 0
    set_index: int = 0
    direction: int | None = None

    def __post_init__(self) -> None:
        for k in ("knee_rad", "knee_velocity_rad_s", "time_s"):
            object.__setattr__(self, k, _finite(getattr(self, k), f"state {k}"))
        for k in ("repetition", "set_index"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ProfileError(f"state {k} must be an integer >= 0, got {v!r}")
        d = self.direction
        if d is None:
            v = self.knee_velocity_rad_s
            d = 1 if v > 0 else (-1 if v < 0 else 0)
        if d not in (-1, 0, 1) or isinstance(d, bool):
            raise ProfileError(f"state direction must be -1, 0 or +1, got {d!r}")
        object.__setattr__(self, "direction", int(d))


# -- units ---------------------------------------------------------------------------------
_BASE_UNITS = {"N", "m", "rad", "s", "kg", "1", "rep", "set"}
_NOT_SI = {
    "%": "give a fraction with unit '1' (60 % = 0.6): a formula gets the value as written",
    "kN": "use N (1 kN = 1000 N)", "lbf": "use N (1 lbf = 4.448 N)",
    "kgf": "use N (1 kgf = 9.807 N)", "deg": "use rad (1 deg = pi/180 rad)",
    "degree": "use rad", "degrees": "use rad", "ms": "use s", "min": "use s",
    "mm": "use m", "cm": "use m", "in": "use m", "lb": "use kg", "g": "use kg",
    "Nm": "write 'N m' or 'N*m'", "bar": "use Pa", "psi": "use Pa",
}
_UNIT_TOKEN = re.compile(r"[A-Za-z%]+|\d+|[*/^()\s.-]")


def check_unit(unit: object) -> str:
    """Validate a unit string built from SI tokens (N m rad s kg, 1, rep, set, Pa).

    ``*``/space/``.`` multiply, ``/`` divides, ``^n`` powers, parentheses group: ``N``,
    ``N/rad``, ``N/(rad/s)``, ``N/rep``, ``1``. Raises :class:`ProfileError` with a hint for
    non-SI units (kN, lbf, deg, ...). Returns the unit unchanged.
    """
    if not isinstance(unit, str) or not unit.strip():
        raise ProfileError(f"unit must be a non-empty string such as 'N' or '1', got {unit!r}")
    pos = 0
    for m in _UNIT_TOKEN.finditer(unit):
        if m.start() != pos:
            break
        pos = m.end()
        tok = m.group()
        if tok.isalpha() or tok == "%":
            if tok in _NOT_SI:
                raise ProfileError(f"unit '{unit}': '{tok}' is not an SI unit: {_NOT_SI[tok]}")
            if tok not in _BASE_UNITS | {"Pa"}:
                raise ProfileError(f"unit '{unit}': unknown unit '{tok}' (use N, m, rad, s, "
                                   "kg, Pa, rep, set or 1)")
    if pos != len(unit):
        raise ProfileError(f"unit '{unit}': cannot read '{unit[pos:]}'")
    return unit


#: an angle (rad) or angular velocity (rad/s) parameter beyond this reads as degrees (the
#: protocols' knee velocity limits go up to 4 pi rad/s)
_MAX_ANGLE = {"rad": 2.0 * math.pi, "rad/s": 4.0 * math.pi}


def _in_unit(x: float, unit: str) -> str:
    """``x`` with its unit (none shown for a plain number, unit ``1``)."""
    return f"{x:g}" if unit == "1" else f"{x:g} {unit}"


_SUFFIX_UNITS = {"_N": "N", "_rad": "rad", "_s": "s", "_m": "m", "_kg": "kg",
                 "_deg": None, "_kN": None, "_lbf": None}


@dataclass(frozen=True)
class ProfileParam:
    """A declared, tunable profile parameter: ``name`` (an identifier), ``unit`` (SI, see
    :func:`check_unit`), ``range`` (lo, hi) and ``default`` within it."""

    name: str
    unit: str
    range: tuple[float, float]
    default: float
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_RE.match(self.name):
            raise ProfileError(f"parameter name {self.name!r} must be an identifier "
                               "(letters, digits, _; starting with a letter)")
        try:
            check_unit(self.unit)
        except ProfileError as e:
            raise ProfileError(f"parameter '{self.name}': {e}") from None
        for suffix, want in _SUFFIX_UNITS.items():
            if self.name.endswith(suffix):
                if want is None:
                    raise ProfileError(f"parameter '{self.name}': the name says "
                                       f"'{suffix[1:]}', which is not SI (exoapp uses N, m, "
                                       "rad, s)")
                if self.unit.split("/")[0].strip() != want:
                    raise ProfileError(f"parameter '{self.name}': the name says '{want}' "
                                       f"but the unit is '{self.unit}'")
        r = self.range
        if not isinstance(r, (tuple, list)) or len(r) != 2:
            raise ProfileError(f"parameter '{self.name}': range must be [low, high], "
                               f"got {r!r}")
        lo = _finite(r[0], f"parameter '{self.name}' range low")
        hi = _finite(r[1], f"parameter '{self.name}' range high")
        if not lo <= hi:
            raise ProfileError(f"parameter '{self.name}': range low {lo:g} above high "
                               f"{hi:g}")
        unit = self.unit.replace(" ", "")
        if unit in _MAX_ANGLE:
            d = _finite(self.default, f"parameter '{self.name}' default")
            worst = max((lo, hi, d), key=abs)
            if abs(worst) > _MAX_ANGLE[unit]:
                deg = unit.replace("rad", "deg")
                raise ProfileError(
                    f"parameter '{self.name}': {worst:g} {self.unit} looks like {deg}: give "
                    f"{unit} ({worst:g} {deg} = {math.radians(worst):.4g} {unit})")
        object.__setattr__(self, "range", (lo, hi))
        object.__setattr__(self, "default", self.validate(self.default, "default"))

    def validate(self, value, what: str = "value") -> float:
        v = _finite(value, f"parameter '{self.name}' {what}")
        lo, hi = self.range
        if not lo <= v <= hi:
            raise ProfileError(f"parameter '{self.name}' {what} {_in_unit(v, self.unit)} is "
                               f"outside its range [{lo:g}, {hi:g}]"
                               + ("" if self.unit == "1" else f" {self.unit}"))
        return v


@dataclass(frozen=True)
class DesiredForce:
    """A profile's answer: the desired force (N) of each target muscle, in declared order."""

    forces_N: tuple[tuple[str, float], ...]

    @property
    def muscles(self) -> tuple[str, ...]:
        return tuple(m for m, _ in self.forces_N)

    @property
    def force_N(self) -> float:
        """The force of a single-muscle profile (raises for a several-muscle one)."""
        if len(self.forces_N) != 1:
            raise ProfileError(f"profile targets {len(self.forces_N)} muscles; use [muscle]")
        return self.forces_N[0][1]

    def __getitem__(self, muscle: str) -> float:
        for m, f in self.forces_N:
            if m == muscle:
                return f
        raise KeyError(muscle)

    def as_dict(self) -> dict[str, float]:
        return dict(self.forces_N)


@dataclass(frozen=True)
class ProfileInfo:
    """What a profile declares (for listing, checking and the session)."""

    name: str
    title: str
    description: str
    muscles: tuple[str, ...]
    params: tuple[ProfileParam, ...]
    rom_rad: tuple[float, float]
    max_velocity_rad_s: float
    repetitions: int
    sets: int
    kind: str                      # "toml" | "python"
    origin: str                    # file path, or "entry point NAME = module:attr"
    uses: frozenset[str] | None = field(default=None, compare=False)


class Profile:
    """Base class of every muscle profile (Python and declarative).

    Class attributes to declare: ``name``, ``muscles`` (tuple of muscle names of the model),
    ``rom_rad`` (knee range of motion (low, high), low = most flexed), optionally ``title``,
    ``description``, ``params`` (tuple of :class:`ProfileParam`), ``max_velocity_rad_s``,
    ``repetitions`` per set and ``sets``. Override ``_force(state, params)`` and return a
    float (one target muscle) or a mapping muscle -> force (N).
    """

    name: str = ""
    title: str = ""
    description: str = ""
    muscles: tuple[str, ...] = ()
    params: tuple[ProfileParam, ...] = ()
    rom_rad: tuple[float, float] = (-math.pi / 2, -math.pi / 4)
    max_velocity_rad_s: float = DEFAULT_MAX_VELOCITY_RAD_S
    repetitions: int = 10
    sets: int = 1
    kind: str = "python"
    origin: str = ""
    #: sha256 (hex) of the source the profile was loaded from: its TOML file, its Python
    #: file, or (an entry point's) the module file of its class; set by the loaders
    #: (:mod:`exoapp.profile.registry`), None if unknown
    source_sha256: str | None = None

    def __init__(self) -> None:
        self._validate_declaration()
        self._defaults = MappingProxyType({p.name: p.default for p in self.params})

    # -- public ------------------------------------------------------------------------
    @property
    def info(self) -> ProfileInfo:
        return ProfileInfo(self.name, self.title or self.name, self.description,
                           tuple(self.muscles), tuple(self.params), tuple(self.rom_rad),
                           self.max_velocity_rad_s, self.repetitions, self.sets, self.kind,
                           self.origin or type(self).__module__, self.uses())

    def uses(self) -> frozenset[str] | None:
        """State variables the force depends on (None = unknown, e.g. Python code)."""
        return None

    def param_values(self, overrides: Mapping[str, float] | None = None) -> Mapping[str, float]:
        """Defaults with ``overrides`` applied, each checked against its range (read-only)."""
        if not overrides:
            return self._defaults
        by_name = {p.name: p for p in self.params}
        values = dict(self._defaults)
        for k, v in overrides.items():
            if k not in by_name:
                known = ", ".join(by_name) or "none"
                raise ProfileError(f"profile '{self.name}': unknown parameter '{k}' "
                                   f"(declared: {known})")
            values[k] = by_name[k].validate(v)
        return MappingProxyType(values)

    def position(self, knee_rad: float) -> float:
        """Normalised position in the range of motion: 0 at ``rom_rad[0]``, 1 at
        ``rom_rad[1]`` (the thesis' s = (knee + pi/2)/(pi/4) for ROM [-pi/2, -pi/4])."""
        lo, hi = self.rom_rad
        return (knee_rad - lo) / (hi - lo)

    def desired(self, state: ProfileState,
                params: Mapping[str, float] | None = None) -> DesiredForce:
        """The desired force of each target muscle at ``state`` (N, finite, >= 0)."""
        if not isinstance(state, ProfileState):
            raise ProfileError(f"profile '{self.name}': state must be a ProfileState")
        p = self._defaults if params is None else (
            params if params is self._defaults else self.param_values(params))
        try:
            out = self._force(state, p)
        except ProfileError:
            raise
        # a Python profile's own bug (or its sys.exit()): name the profile, keep the cause
        except (Exception, SystemExit) as e:
            raise ProfileError(f"profile '{self.name}' failed at knee {state.knee_rad:.4f} "
                               f"rad: {type(e).__name__}: {e}") from e
        return self._result(out, state)

    # -- hook --------------------------------------------------------------------------
    def _force(self, state: ProfileState, params: Mapping[str, float]):
        raise NotImplementedError(f"profile '{self.name}' does not define _force()")

    # -- internals ---------------------------------------------------------------------
    def _result(self, out, state: ProfileState) -> DesiredForce:
        where = f"profile '{self.name}' at knee {state.knee_rad:.4f} rad"
        if isinstance(out, Mapping):
            if set(out) != set(self.muscles):
                raise ProfileError(f"{where}: returned forces for {sorted(out)}, declared "
                                   f"muscles {list(self.muscles)}")
            pairs = [(m, out[m]) for m in self.muscles]
        else:
            if len(self.muscles) != 1:
                raise ProfileError(f"{where}: returned one number for "
                                   f"{len(self.muscles)} muscles; return a mapping")
            pairs = [(self.muscles[0], out)]
        forces = []
        for m, f in pairs:
            if isinstance(f, (bool, str, bytes)) or not hasattr(f, "__float__"):
                raise ProfileError(f"{where}: force of {m} is not a number: {f!r}")
            f = float(f)  # int, float, numpy scalars
            if not math.isfinite(f):
                raise ProfileError(f"{where}: force of {m} is {f}, not a finite number")
            if f < 0.0:
                raise ProfileError(f"{where}: force of {m} is {f:.4g} N: muscles only pull "
                                   "(force must be >= 0)")
            forces.append((m, f))
        return DesiredForce(tuple(forces))

    def _validate_declaration(self) -> None:
        n = self.name
        if not isinstance(n, str) or not _PROFILE_NAME_RE.match(n):
            raise ProfileError(f"profile name {n!r} must start with a letter and contain "
                               "only letters, digits, '_', '-', '.'")
        where = f"profile '{n}'"
        ms = self.muscles
        if isinstance(ms, str):
            ms = (ms,)
        if not isinstance(ms, (tuple, list)) or not ms or \
                not all(isinstance(m, str) and m for m in ms):
            raise ProfileError(f"{where}: muscles must be a non-empty list of muscle names")
        if len(set(ms)) != len(ms):
            raise ProfileError(f"{where}: a muscle is listed twice in {list(ms)}")
        self.muscles = tuple(ms)
        self.rom_rad = _rom(self.rom_rad, where)
        v = _finite(self.max_velocity_rad_s, f"{where}: max_velocity_rad_s")
        if not 0.0 < v <= 2 * math.pi:
            hint = " (looks like deg/s: give rad/s)" if v > 2 * math.pi else ""
            raise ProfileError(f"{where}: max_velocity_rad_s {v:g} must be in (0, 2 pi] "
                               f"rad/s{hint}")
        self.max_velocity_rad_s = v
        for k, hi in COUNT_LIMITS.items():
            c = getattr(self, k)
            if isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= hi:
                raise ProfileError(f"{where}: {k} must be an integer in [1, {hi}], got {c!r}")
        params = tuple(self.params)
        if not all(isinstance(p, ProfileParam) for p in params):
            raise ProfileError(f"{where}: params must be ProfileParam instances")
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise ProfileError(f"{where}: a parameter is declared twice in {names}")
        self.params = params


def _rom(rom, where: str) -> tuple[float, float]:
    if not isinstance(rom, (tuple, list)) or len(rom) != 2:
        raise ProfileError(f"{where}: range of motion must be (low, high) in rad, got {rom!r}")
    lo, hi = (_finite(x, f"{where}: range of motion") for x in rom)
    if not -math.pi <= lo < hi <= 0.0:
        hint = ""
        if min(lo, hi) < -math.pi or max(lo, hi) > 0.0:
            hint = " (looks like degrees: give rad, or rom_deg in a TOML file)" \
                if max(abs(lo), abs(hi)) > 4 else " (knee 0 = straight, flexion negative)"
        raise ProfileError(f"{where}: range of motion [{lo:g}, {hi:g}] rad must satisfy "
                           f"-pi <= low < high <= 0{hint}")
    return lo, hi
