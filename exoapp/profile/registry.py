"""Finding profiles: profile directories, Python modules in them, installed entry points.

Where profiles come from, in this order (the first profile of a name wins; later ones of the
same name are reported as shadowed):

1. directories given by the caller (``--profile-dir``);
2. the directories in the environment variable ``EXOAPP_PROFILE_PATH`` (``os.pathsep``
   separated);
3. the shipped ``profiles/`` directory: at the top of the exoapp checkout (found relative to
   the package, so it works from any working directory), or a wheel's installed copy
   (:mod:`exoapp.shipped`);
4. installed packages exposing the entry-point group ``exoapp.profiles``: each entry point
   names a :class:`~exoapp.profile.api.Profile` subclass (or instance, or a module holding
   them), e.g. in the package's ``pyproject.toml``::

       [project.entry-points."exoapp.profiles"]
       my_profile = "my_package.profiles:MyProfile"

In a directory, ``*.toml`` files are declarative profiles (never executed) and ``*.py``
files (not starting with ``_``) are Python modules: every :class:`Profile` subclass defined
in the module (or those listed in its ``PROFILES``) is a profile. A Python profile is code,
trusted like any installed package; a declarative profile is data. A file that fails to
load or import is reported as a :class:`LoadProblem` and skipped; discovery never fails.
A ``--profile-dir`` or ``EXOAPP_PROFILE_PATH`` entry that is not a directory is a problem
of :func:`discover` too (``exoapp profile list`` shows it), but looking a profile up by
name (:func:`load_profile`, the protocol) refuses it: :func:`check_profile_dirs`.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import warnings
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Iterable

from exoapp.errors import ExoError, InputError, ProfileError
from exoapp.profile.api import Profile
from exoapp.shipped import shipped_dir

__all__ = ["ENV_VAR", "ENTRY_POINT_GROUP", "ProfileEntry", "LoadProblem", "Discovery",
           "shipped_profile_dir", "shipped_profiles", "profile_dirs", "check_profile_dirs",
           "discover", "load_profile", "NOT_FOUND_HINT",
           "load_profile_file", "default_muscle_names"]

ENV_VAR = "EXOAPP_PROFILE_PATH"
ENTRY_POINT_GROUP = "exoapp.profiles"
#: what an "unknown profile" error adds: where a name is looked up
NOT_FOUND_HINT = (f"by name, profiles are found in exoapp's shipped profiles/, in "
                  f"the directories of --profile-dir, {ENV_VAR} or a protocol's "
                  f"profile_dirs (else give the file's path)")
_SHADOWED = "profile '{}' ignored: the name is taken by "


@dataclass(frozen=True)
class ProfileEntry:
    """One discovered profile: ``origin`` is its file or entry point, ``found_by`` how its
    location was found (``--profile-dir``, ``EXOAPP_PROFILE_PATH``, ``shipped``,
    ``entry point``)."""

    name: str
    kind: str
    origin: str
    found_by: str
    profile: Profile


@dataclass(frozen=True)
class LoadProblem:
    """A profile source that could not be loaded (or was shadowed), with the reason."""

    origin: str
    message: str

    def __str__(self) -> str:
        return self.message if self.message.startswith(self.origin) else \
            f"{self.origin}: {self.message}"


@dataclass(frozen=True)
class Discovery:
    entries: tuple[ProfileEntry, ...]
    problems: tuple[LoadProblem, ...]

    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def shadowed(self, name: str) -> tuple[str, ...]:
        """Where other profiles named ``name`` were found and ignored (the first one found
        took the name): files or entry points, in search order."""
        tag = _SHADOWED.format(name)
        return tuple(p.origin for p in self.problems if p.message.startswith(tag))

    def get(self, name: str) -> Profile:
        for e in self.entries:
            if e.name == name:
                return e.profile
        for p in self.problems:
            if Path(p.origin.split(":")[0]).stem == name or p.origin.endswith(f" {name}"):
                raise ProfileError(f"profile '{name}' could not be loaded: {p.message}",
                                   file=p.origin)
        import difflib
        close = difflib.get_close_matches(name, self.names(), 1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ProfileError(f"unknown profile '{name}' ({hint}known: "
                           f"{', '.join(self.names()) or 'none'}); {NOT_FOUND_HINT}")


@lru_cache(maxsize=1)
def default_muscle_names() -> tuple[str, ...]:
    """Muscle names of the default model (what a profile may target)."""
    from exoapp.model.muscles import ModelWarning, load_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        return load_model().names


def shipped_profile_dir() -> Path | None:
    """The shipped ``profiles/`` directory (the checkout's, or a wheel's installed copy:
    :mod:`exoapp.shipped`), if there is one."""
    d = shipped_dir("profiles")
    return d if d.is_dir() else None


def shipped_profiles() -> dict[str, str]:
    """Name -> file of every profile in the checkout's ``profiles/`` (the shipped ones; a
    file that does not load is left out)."""
    d = shipped_profile_dir()
    out: dict[str, str] = {}
    if d is None:
        return out
    for f in sorted(d.iterdir()):
        if f.suffix in (".toml", ".py") and not f.name.startswith(("_", ".")) and f.is_file():
            try:
                for prof in load_profile_file(f):
                    out.setdefault(prof.name, str(f))
            except ExoError:
                continue
    return out


def profile_dirs(extra: Iterable[str | Path] = ()) -> list[tuple[Path, str]]:
    """The directories searched, in order, each with how it was found."""
    out: list[tuple[Path, str]] = []
    seen: set[Path] = set()

    def add(p, how):
        p = Path(p).expanduser()
        key = p.resolve() if p.exists() else p
        if key not in seen:
            seen.add(key)
            out.append((p, how))

    for d in extra:
        add(d, "--profile-dir")
    for d in os.environ.get(ENV_VAR, "").split(os.pathsep):
        if d.strip():
            add(d.strip(), ENV_VAR)
    shipped = shipped_profile_dir()
    if shipped is not None:
        add(shipped, "shipped")
    return out


def check_profile_dirs(extra: Iterable[str | Path] = (), *, env: bool = True) -> None:
    """Refuse (:class:`InputError`, one line naming the option or variable and the path) a
    ``--profile-dir`` or, with ``env``, an ``EXOAPP_PROFILE_PATH`` entry that does not
    exist or is not a directory: a typo there would otherwise only show as "unknown
    profile" (or a shipped profile of the same name silently used instead)."""
    for d, how in profile_dirs(extra):
        if how == "shipped" or (how == ENV_VAR and not env) or d.is_dir():
            continue
        what = "not a directory" if d.exists() else "no such directory"
        if how == ENV_VAR:
            raise InputError(f"{ENV_VAR} entry '{d}': {what} ({ENV_VAR} lists profile "
                             f"directories separated by '{os.pathsep}')")
        raise InputError(f"--profile-dir {d}: {what}")


def discover(extra_dirs: Iterable[str | Path] = (), *, entry_points: bool = True,
             muscle_names: Iterable[str] | None = None) -> Discovery:
    """Every loadable profile, with the problems met on the way (never raises)."""
    known = tuple(muscle_names) if muscle_names is not None else default_muscle_names()
    entries: list[ProfileEntry] = []
    problems: list[LoadProblem] = []
    taken: dict[str, str] = {}

    def accept(profiles: list[Profile], found_by: str):
        for prof in profiles:
            bad = [m for m in prof.muscles if m not in known]
            if bad:
                problems.append(LoadProblem(prof.origin, f"profile '{prof.name}': unknown "
                                            f"muscle '{bad[0]}' (known: {', '.join(known)})"))
                continue
            if prof.name in taken:
                problems.append(LoadProblem(prof.origin, _SHADOWED.format(prof.name)
                                            + taken[prof.name]))
                continue
            taken[prof.name] = prof.origin
            entries.append(ProfileEntry(prof.name, prof.kind, prof.origin, found_by, prof))

    for d, how in profile_dirs(extra_dirs):
        if not d.is_dir():
            problems.append(LoadProblem(str(d), f"profile directory not found ({how})"))
            continue
        files = sorted(p for p in d.iterdir() if p.suffix in (".toml", ".py")
                       and not p.name.startswith(("_", ".")) and p.is_file())
        for f in files:
            try:
                accept(load_profile_file(f, known), how)
            except ExoError as e:
                problems.append(LoadProblem(str(f), str(e)))
    if entry_points:
        for ep in _entry_points():
            origin = f"entry point {ep.name} = {ep.value}"
            try:
                obj = ep.load()
                accept(_profiles_of(obj, origin), "entry point")
            # a broken plugin (even one calling sys.exit()) must not stop discovery
            except (Exception, SystemExit) as e:  # noqa: BLE001
                problems.append(LoadProblem(origin, f"{type(e).__name__}: {e}"))
    return Discovery(tuple(entries), tuple(problems))


def _entry_points():
    try:
        return list(metadata.entry_points(group=ENTRY_POINT_GROUP))
    except Exception:  # noqa: BLE001 - broken metadata of some other distribution
        return []


def load_profile_file(path: str | Path, muscle_names: Iterable[str] | None = None
                      ) -> list[Profile]:
    """The profiles of one file: a ``.toml`` declarative profile or a ``.py`` module."""
    p = Path(path)
    if p.suffix == ".toml":
        from exoapp.profile.declarative import load_toml_profile

        return [load_toml_profile(p, muscle_names)]
    if p.suffix == ".py":
        return _profiles_of(_import_file(p), str(p))
    raise ProfileError("not a profile file: use .toml (declarative) or .py (Python)",
                       file=str(p))


def load_profile(name_or_path: str | Path, extra_dirs: Iterable[str | Path] = (),
                 muscle_names: Iterable[str] | None = None) -> Profile:
    """A profile by name (discovery) or by file path (``FILE.toml``, ``FILE.py`` or
    ``FILE.py:NAME`` for a module with several profiles)."""
    text = str(name_or_path)
    path, _, pick = text.partition(".py:")
    if pick:
        path += ".py"
    if pick or text.endswith((".toml", ".py")) or os.sep in text or Path(text).is_file():
        p = Path(path if pick else text)
        if not p.is_file():
            why = ("a directory, not a profile file (.toml or .py)" if p.is_dir() else
                   "not a regular file (a device or a pipe): give a profile file (.toml or "
                   ".py)" if p.exists() else "profile file not found")
            raise ProfileError(why, file=str(p))
        profiles = load_profile_file(p, muscle_names)
        known = tuple(muscle_names) if muscle_names is not None else default_muscle_names()
        for prof in profiles:
            bad = [m for m in prof.muscles if m not in known]
            if bad:
                raise ProfileError(f"profile '{prof.name}': unknown muscle '{bad[0]}' "
                                   f"(known: {', '.join(known)})", file=str(p))
        if pick:
            for prof in profiles:
                if prof.name == pick:
                    return prof
            raise ProfileError(f"no profile '{pick}' in this file (it has: "
                               f"{', '.join(x.name for x in profiles) or 'none'})", file=str(p))
        if len(profiles) != 1:
            raise ProfileError(f"the file defines {len(profiles)} profiles "
                               f"({', '.join(x.name for x in profiles)}): give FILE.py:NAME",
                               file=str(p))
        return profiles[0]
    check_profile_dirs(extra_dirs)
    return discover(extra_dirs, muscle_names=muscle_names).get(text)


_MODULE_CACHE: dict[tuple[str, int, int], object] = {}


def _import_file(path: Path):
    """Import a Python file as a private module (cached by path, size and mtime)."""
    rp = path.resolve()
    st = rp.stat()
    key = (str(rp), st.st_mtime_ns, st.st_size)
    if key in _MODULE_CACHE:
        return _MODULE_CACHE[key]
    digest = hashlib.sha1(str(rp).encode()).hexdigest()[:10]
    mod_name = f"exoapp_profile_plugins.{rp.stem}_{digest}"
    spec = importlib.util.spec_from_file_location(mod_name, rp)
    if spec is None or spec.loader is None:
        raise ProfileError("cannot import this file as a Python module", file=str(path))
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except ProfileError as e:
        sys.modules.pop(mod_name, None)
        raise ProfileError(str(e), file=str(path)) from e
    except (Exception, SystemExit) as e:  # noqa: BLE001 - report, skip, go on
        sys.modules.pop(mod_name, None)
        where = _traceback_line(e, rp)
        raise ProfileError(f"failed to import{where}: {type(e).__name__}: {e}",
                           file=str(path)) from e
    _MODULE_CACHE[key] = module
    return module


def _traceback_line(e: BaseException, path: Path) -> str:
    tb = e.__traceback__
    line = None
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == path:
            line = tb.tb_lineno
        tb = tb.tb_next
    if isinstance(e, SyntaxError) and e.lineno:
        line = e.lineno
    return f" (line {line})" if line else ""


def _profiles_of(obj, origin: str) -> list[Profile]:
    """Instantiate the profiles an imported object stands for."""
    if inspect.ismodule(obj):
        listed = getattr(obj, "PROFILES", None)
        if listed is None:
            listed = [v for v in vars(obj).values() if inspect.isclass(v)
                      and issubclass(v, Profile) and v.__module__ == obj.__name__
                      and not getattr(v, "__abstract__", False) and v.name]
        items = list(listed)
        if not items:
            raise ProfileError("defines no Profile subclass (and no PROFILES list)",
                               file=origin)
    else:
        items = [obj]
    out = []
    for item in items:
        if inspect.isclass(item) and issubclass(item, Profile):
            try:
                prof = item()
            except ProfileError as e:
                raise ProfileError(str(e), file=origin) from e
            except (Exception, SystemExit) as e:  # noqa: BLE001
                raise ProfileError(f"{item.__name__}() failed: {type(e).__name__}: {e}",
                                   file=origin) from e
        elif isinstance(item, Profile):
            prof = item
        else:
            raise ProfileError(f"{item!r} is not a Profile subclass or instance", file=origin)
        if not prof.origin or prof.origin == type(prof).__module__:
            prof.origin = origin
        if prof.source_sha256 is None:
            prof.source_sha256 = _source_sha256(origin, type(prof))
        out.append(prof)
    return out


def _source_sha256(origin: str, cls) -> str | None:
    """sha256 of a Python profile's source: the file it was loaded from (``origin``), else
    (an entry point) the module file its class is defined in; None if there is none."""
    path = Path(origin) if origin and not origin.startswith("entry point ") else None
    if path is None or not path.is_file():
        try:
            src = inspect.getsourcefile(cls)
        except (TypeError, OSError):
            src = None
        path = Path(src) if src else None
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest() if path is not None else None
    except OSError:
        return None
