"""Declarative muscle profiles: a TOML file with metadata and the force as a formula or table.

Schema (unknown keys are errors; docs/profiles.md is the guide)::

    [profile]
    name = "my_profile"           # optional: defaults to the file name without .toml
    title = "..."                 # optional one-liner; description, author optional
    muscle = "rectus_femoris"     # or  muscles = ["rectus_femoris", ...]
    rom_deg = [-90, -45]          # knee range of motion, or rom_rad = [-1.5708, -0.7854]
    max_velocity_deg_s = 45       # optional (default 45 deg/s), or max_velocity_rad_s
    repetitions = 10              # optional, per set (default 10)
    sets = 1                      # optional (default 1)

    [parameters.base_N]           # optional, one table per tunable parameter
    unit = "N"                    # SI: N, m, rad, s, kg, Pa, 1, rep, set, and / * ^
    range = [0, 1000]
    default = 200
    description = "..."

    [define]                      # optional named sub-formulas, evaluated in order
    ramp = "smoothstep(t, 0, 1)"

    [force]                       # one target muscle: formula and/or table here
    formula = "base_N + 300 * s"
    # knee_deg = [-90, -60, -45]  # a table of points interpolated over the knee angle
    # force_N  = [200, 350, 500]  #   (or knee_rad); interpolation = "linear" | "pchip";
    #                             #   with a formula too, the formula may use `table`

    # several target muscles: one sub-table per muscle instead
    # [force.rectus_femoris]
    # formula = "..."

Formula variables (:data:`STATE_VARIABLES`): ``knee`` (rad), ``knee_deg``, ``knee_vel``
(rad/s, > 0 extending), ``speed`` (|knee_vel|), ``direction`` (+1/-1/0), ``t`` (s in the
repetition), ``rep`` and ``set`` (from 0), ``s`` (0..1 over the range of motion), plus
``pi``, the parameters and the definitions. Formulas go through :mod:`exoapp.profile.expr`
(no eval). Every error names the file, the line, the key and the offending token.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
import tomllib
from pathlib import Path
from typing import Iterable, Mapping

from exoapp.errors import ProfileError
from exoapp.profile.api import (
    COUNT_LIMITS,
    NAME_RE,
    Profile,
    ProfileParam,
    ProfileState,
)
from exoapp.profile.expr import CONSTANTS, FUNCTIONS, ExprError, compile_expr
from exoapp.profile.tomlsupport import Ctx, PointTable, toml_error

__all__ = ["DeclarativeProfile", "load_toml_profile", "parse_toml_profile",
           "STATE_VARIABLES"]

#: name -> (unit, meaning), for the guide and `exoapp profile show`
STATE_VARIABLES: dict[str, tuple[str, str]] = {
    "knee": ("rad", "knee angle: 0 straight, -pi/2 bent 90 degrees"),
    "knee_deg": ("deg", "the same in degrees"),
    "knee_vel": ("rad/s", "knee velocity, > 0 while the knee extends"),
    "speed": ("rad/s", "abs(knee_vel)"),
    "direction": ("1", "+1 extending, -1 flexing, 0 still"),
    "t": ("s", "time since the start of this repetition"),
    "rep": ("1", "repetition index in the set, from 0"),
    "set": ("1", "set index, from 0"),
    "s": ("1", "position in the range of motion: 0 at its low end, 1 at its high end"),
}
_PROFILE_KEYS = ("name", "title", "description", "author", "muscle", "muscles", "rom_deg",
                 "rom_rad", "max_velocity_deg_s", "max_velocity_rad_s", "repetitions", "sets")
_PARAM_KEYS = ("unit", "range", "default", "description")
_FORCE_KEYS = ("formula", "knee_deg", "knee_rad", "force_N", "interpolation", "unit")
_TOP_KEYS = ("profile", "parameters", "define", "force")


class DeclarativeProfile(Profile):
    """A profile read from a TOML file (see the module docstring for the schema)."""

    kind = "toml"

    def __init__(self, *, name, title, description, muscles, params, rom_rad,
                 max_velocity_rad_s, repetitions, sets, origin, defines, forces, author="",
                 lines=None):
        self.name, self.title, self.description = name, title, description
        self.muscles, self.params, self.rom_rad = muscles, params, rom_rad
        self.max_velocity_rad_s, self.repetitions, self.sets = (max_velocity_rad_s,
                                                                repetitions, sets)
        self.origin, self.author = origin, author
        self._lines = dict(lines or {})      # formula key -> line in the file
        self.defines = tuple(defines)      # ((name, Expression), ...)
        self.forces = tuple(forces)        # ((muscle, Expression | None, PointTable | None, key))
        super().__init__()
        used: set[str] = set()
        for _, e in self.defines:
            used |= e.names
        for _, e, tab, _k in self.forces:
            used |= e.names if e else set()
            if tab:
                used.add("knee")
        self._uses = frozenset(used & set(STATE_VARIABLES))

    def uses(self) -> frozenset[str]:
        return self._uses

    def _force(self, state: ProfileState, params: Mapping[str, float]):
        v = state.knee_velocity_rad_s
        env = {"knee": state.knee_rad, "knee_deg": math.degrees(state.knee_rad),
               "knee_vel": v, "speed": abs(v), "direction": float(state.direction),
               "t": state.time_s, "rep": float(state.repetition),
               "set": float(state.set_index), "s": self.position(state.knee_rad)}
        env.update(params)
        for name, e in self.defines:
            env[name] = self._eval(e, env, f"define.{name}", state)
        out = {}
        for muscle, e, tab, key in self.forces:
            if tab is not None:
                env["table"] = tab(state.knee_rad)
            out[muscle] = env["table"] if e is None else self._eval(e, env, key, state)
        return out if len(self.muscles) > 1 else out[self.muscles[0]]

    def _eval(self, e, env, key: str, state: ProfileState) -> float:
        try:
            return e(env)
        except ExprError as x:
            line = self._lines.get(key)
            raise ProfileError(f"{x} at knee {state.knee_rad:.4f} rad "
                               f"({math.degrees(state.knee_rad):.1f} deg)",
                               file=f"{self.origin}:{line}" if line else self.origin,
                               key=key) from None


def load_toml_profile(path: str | Path, muscle_names: Iterable[str] | None = None
                      ) -> DeclarativeProfile:
    """Read, validate and compile a TOML profile. ``muscle_names`` are the muscles a target
    may name (default: the default muscle model's)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ProfileError(f"cannot read profile file: {e.strerror or e}", file=str(p)) from e
    if len(raw) > 1_000_000:
        raise ProfileError("profile file is larger than 1 MB", file=str(p))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ProfileError(f"not UTF-8 text (byte {e.start})", file=str(p)) from None
    prof = parse_toml_profile(text, str(p), muscle_names, default_name=p.stem)
    prof.source_sha256 = hashlib.sha256(raw).hexdigest()   # the bytes parsed
    return prof


def parse_toml_profile(text: str, source: str = "<profile>",
                       muscle_names: Iterable[str] | None = None,
                       default_name: str | None = None) -> DeclarativeProfile:
    """Like :func:`load_toml_profile` for TOML text; ``source`` names it in messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise toml_error(e, text, source) from None
    except (RecursionError, MemoryError):
        raise ProfileError("not valid TOML: nested too deeply", file=source) from None
    cx = Ctx(source, text)
    if not data:
        raise cx.fail(None, "empty profile: the file defines nothing (only blank lines or "
                      "comments); a profile needs a [profile] table (muscle, rom_deg) and "
                      "a [force] table (formula); `exoapp profile new NAME` writes a "
                      "template")
    cx.unknown(data, _TOP_KEYS, "")
    if muscle_names is None:
        from exoapp.profile.registry import default_muscle_names
        muscle_names = default_muscle_names()
    meta = _table(cx, data, "profile", required=True)
    cx.unknown(meta, _PROFILE_KEYS, "profile.")
    name = meta.get("name", default_name or Path(source).stem)
    if not isinstance(name, str) or not re.match(r"^[A-Za-z][A-Za-z0-9_.-]*$", name):
        raise cx.fail("profile.name", f"name must start with a letter and contain only "
                      f"letters, digits, '_', '-', '.'; got {name!r}", name)
    strings = {}
    for k in ("title", "description", "author"):
        v = meta.get(k, "")
        if not isinstance(v, str):
            raise cx.fail(f"profile.{k}", f"must be a string, got {v!r}", v)
        strings[k] = v
    muscles = _muscles(cx, meta, tuple(muscle_names))
    rom = _rom(cx, meta)
    vmax = _velocity(cx, meta)
    reps = cx.number(meta.get("repetitions", 10), "profile.repetitions", integer=True,
                     lo=1, hi=COUNT_LIMITS["repetitions"])
    sets = cx.number(meta.get("sets", 1), "profile.sets", integer=True, lo=1,
                     hi=COUNT_LIMITS["sets"])
    params = _params(cx, data)
    names = set(STATE_VARIABLES) | {p.name for p in params}
    defines = []
    dtab = _table(cx, data, "define")
    for dname, dsrc in dtab.items():
        key = f"define.{dname}"
        _check_new_name(cx, dname, key, names)
        defines.append((dname, _compile(cx, dsrc, key, names)))
        names.add(dname)
    forces = _forces(cx, data, muscles, names, rom)
    try:
        return DeclarativeProfile(
            name=name, title=strings["title"], description=strings["description"],
            author=strings["author"], muscles=muscles, params=tuple(params), rom_rad=rom,
            max_velocity_rad_s=vmax, repetitions=reps, sets=sets, origin=source,
            defines=defines, forces=forces,
            lines={k: cx.loc.line(k) for k in [f"define.{d}" for d, _ in defines]
                   + [f[3] for f in forces]})
    except ProfileError as e:
        raise cx.fail("profile", str(e)) from None


def _table(cx: Ctx, data: dict, key: str, required: bool = False) -> dict:
    if key not in data:
        if required:
            raise cx.fail(None, f"missing [{key}] table")
        return {}
    t = data[key]
    if not isinstance(t, dict):
        raise cx.fail(key, f"must be a table [{key}], got {t!r}", t)
    return t


def _muscles(cx: Ctx, meta: dict, known: tuple[str, ...]) -> tuple[str, ...]:
    if ("muscle" in meta) == ("muscles" in meta):
        raise cx.fail("profile", "give exactly one of 'muscle = \"name\"' or "
                      "'muscles = [\"name\", ...]'")
    key = "profile.muscle" if "muscle" in meta else "profile.muscles"
    v = meta.get("muscle", meta.get("muscles"))
    ms = [v] if isinstance(v, str) else v
    if not isinstance(ms, list) or not ms or not all(isinstance(m, str) for m in ms):
        raise cx.fail(key, f"must name muscles of the model, got {v!r}", v)
    for m in ms:
        if m not in known:
            close = difflib.get_close_matches(m, known, 1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise cx.fail(key, f"unknown muscle '{m}' ({hint}known: {', '.join(known)})", m)
    if len(set(ms)) != len(ms):
        raise cx.fail(key, f"a muscle is listed twice: {ms}", ms)
    return tuple(ms)


def _rom(cx: Ctx, meta: dict) -> tuple[float, float]:
    if ("rom_deg" in meta) == ("rom_rad" in meta):
        raise cx.fail("profile", "give exactly one of rom_deg = [low, high] or "
                      "rom_rad = [low, high] (the knee range of motion)")
    key = "profile.rom_deg" if "rom_deg" in meta else "profile.rom_rad"
    lo, hi = cx.numbers(meta[key.split(".")[1]], key, 2)
    if key.endswith("_deg"):
        if -3.2 < lo < hi <= 0 and hi - lo < 3.2 and (lo, hi) != (0, 0):
            raise cx.fail(key, f"[{lo:g}, {hi:g}] looks like radians: write rom_rad, or "
                          "give degrees", [lo, hi])
        lo, hi = math.radians(lo), math.radians(hi)
    elif min(lo, hi) < -math.pi - 1e-9 or max(lo, hi) > 0.0:
        hint = " (looks like degrees: write rom_deg)" if max(abs(lo), abs(hi)) > 4 else ""
        raise cx.fail(key, f"[{lo:g}, {hi:g}] rad must lie in [-pi, 0] (0 = straight, "
                      f"flexion negative){hint}", [lo, hi])
    if not -math.pi - 1e-9 <= lo < hi <= 0.0:
        raise cx.fail(key, f"range of motion must have -180 deg <= low < high <= 0 "
                      f"(0 = straight leg, flexion negative), got "
                      f"[{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg", meta[key[8:]])
    return max(lo, -math.pi), hi


def _velocity(cx: Ctx, meta: dict) -> float:
    if "max_velocity_deg_s" in meta and "max_velocity_rad_s" in meta:
        raise cx.fail("profile.max_velocity_rad_s", "give only one of max_velocity_deg_s "
                      "and max_velocity_rad_s")
    if "max_velocity_rad_s" in meta:
        key, v = "profile.max_velocity_rad_s", meta["max_velocity_rad_s"]
        v = cx.number(v, key)
        if v > 2 * math.pi:
            raise cx.fail(key, f"{v:g} rad/s is above one turn per second: looks like deg/s "
                          "(write max_velocity_deg_s)", v)
    else:
        key = "profile.max_velocity_deg_s"
        v = math.radians(cx.number(meta.get("max_velocity_deg_s", 45.0), key))
    if not 0.0 < v <= 2 * math.pi:
        raise cx.fail(key, "must be above 0 and at most 360 deg/s (2 pi rad/s)", v)
    return v


def _check_new_name(cx: Ctx, name: str, key: str, taken: set[str]) -> None:
    if not NAME_RE.match(name):
        raise cx.fail(key, f"'{name}' is not a valid name (letters, digits, _; starting "
                      "with a letter)", name)
    if name in taken or name in CONSTANTS or name in FUNCTIONS or name == "table":
        raise cx.fail(key, f"name '{name}' is already taken by a state variable, parameter, "
                      "constant, function or definition", name)


def _params(cx: Ctx, data: dict) -> list[ProfileParam]:
    out = []
    for pname, pt in _table(cx, data, "parameters").items():
        key = f"parameters.{pname}"
        if not isinstance(pt, dict):
            raise cx.fail(key, "must be a table with unit, range and default", pt)
        _check_new_name(cx, pname, key, set(STATE_VARIABLES))
        cx.unknown(pt, _PARAM_KEYS, key + ".")
        for k in ("unit", "range", "default"):
            if k not in pt:
                raise cx.fail(key, f"missing '{k}'")
        rng = cx.numbers(pt["range"], key + ".range", 2)
        default = cx.number(pt["default"], key + ".default")
        desc = pt.get("description", "")
        if not isinstance(desc, str):
            raise cx.fail(key + ".description", f"must be a string, got {desc!r}", desc)
        try:
            out.append(ProfileParam(pname, pt["unit"], (rng[0], rng[1]), default, desc))
        except ProfileError as e:
            sub = "unit" if "unit" in str(e) else ("default" if "default" in str(e)
                                                     else "range")
            raise cx.fail(f"{key}.{sub}", str(e), pt.get(sub)) from None
    return out


def _compile(cx: Ctx, src, key: str, names: set[str]):
    if not isinstance(src, str):
        raise cx.fail(key, f"must be a formula in quotes, got {src!r}", src)
    try:
        return compile_expr(src, names)
    except ExprError as e:
        raise cx.fail(key, str(e), src, inner_line=e.line) from None


def _forces(cx: Ctx, data: dict, muscles: tuple[str, ...], names: set[str],
            rom: tuple[float, float]) -> list:
    ft = _table(cx, data, "force", required=True)
    if not any(isinstance(v, dict) for v in ft.values()):
        if len(muscles) > 1:
            raise cx.fail("force", f"{len(muscles)} target muscles: give one "
                          f"[force.<muscle>] table for each of {', '.join(muscles)}")
        tables = {muscles[0]: (ft, "force")}
    else:
        for m, v in ft.items():
            if m not in muscles:
                close = difflib.get_close_matches(m, _FORCE_KEYS + muscles, 1)
                hint = f"did you mean '{close[0]}'? " if close else ""
                raise cx.fail(f"force.{m}", f"'{m}' is not a target muscle of this profile "
                              f"({hint}muscles: {', '.join(muscles)})", v)
        missing = [m for m in muscles if m not in ft]
        if missing:
            raise cx.fail("force", f"no [force.{missing[0]}] table for target muscle "
                          f"'{missing[0]}'")
        tables = {m: (ft[m], f"force.{m}") for m in muscles}
    out = []
    for muscle, (t, key) in tables.items():
        if not isinstance(t, dict):
            raise cx.fail(key, "must be a table with formula and/or a knee/force table", t)
        cx.unknown(t, _FORCE_KEYS, key + ".")
        if "unit" in t and t["unit"] != "N":
            raise cx.fail(key + ".unit", f"the desired force is in N, got unit {t['unit']!r}",
                          t["unit"])
        tab = _points(cx, t, key, rom)
        if "formula" not in t and tab is None:
            raise cx.fail(key, "give a formula, or a table (knee_deg/knee_rad and force_N)")
        expr = None
        if "formula" in t:
            expr = _compile(cx, t["formula"], key + ".formula",
                            names | ({"table"} if tab else set()))
        out.append((muscle, expr, tab, key + ".formula"))
    return out


def _points(cx: Ctx, t: dict, key: str, rom: tuple[float, float]) -> PointTable | None:
    has = [k for k in ("knee_deg", "knee_rad", "force_N") if k in t]
    if not has:
        if "interpolation" in t:
            raise cx.fail(key + ".interpolation", "interpolation without a table")
        return None
    if "knee_deg" in t and "knee_rad" in t:
        raise cx.fail(key + ".knee_rad", "give only one of knee_deg and knee_rad")
    if "force_N" not in t or len(has) < 2:
        raise cx.fail(key, "a table needs knee_deg (or knee_rad) and force_N lists")
    kkey = key + (".knee_deg" if "knee_deg" in t else ".knee_rad")
    knee = cx.numbers(t.get("knee_deg", t.get("knee_rad")), kkey)
    force = cx.numbers(t["force_N"], key + ".force_N")
    if len(knee) != len(force) or len(knee) < 2:
        raise cx.fail(key + ".force_N", f"needs as many points as the knee list (at least 2): "
                      f"{len(knee)} knee, {len(force)} force")
    if kkey.endswith("_deg"):
        knee = [math.radians(k) for k in knee]
    elif min(knee) < -math.pi - 1e-9 or max(knee) > 1e-9:
        raise cx.fail(kkey, "knee angles must lie in [-pi, 0] rad (looks like degrees? "
                      "write knee_deg)", t["knee_rad"])
    if any(b <= a for a, b in zip(knee, knee[1:])):
        raise cx.fail(kkey, "knee angles must be strictly increasing")
    for f in force:
        if f < 0:
            raise cx.fail(key + ".force_N", f"force {f:g} N is negative: muscles only pull",
                          f)
    if knee[0] > rom[0] + 1e-9 or knee[-1] < rom[1] - 1e-9:
        raise cx.fail(kkey, f"the table covers [{math.degrees(knee[0]):.4g}, "
                      f"{math.degrees(knee[-1]):.4g}] deg but the range of motion is "
                      f"[{math.degrees(rom[0]):.4g}, {math.degrees(rom[1]):.4g}] deg")
    method = t.get("interpolation", "linear")
    if method not in ("linear", "pchip"):
        raise cx.fail(key + ".interpolation", f"must be 'linear' or 'pchip', got {method!r}",
                      method)
    return PointTable(knee, force, method)
