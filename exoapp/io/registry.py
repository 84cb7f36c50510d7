"""Backend registry: name -> backend class, found lazily.

Lookup order for a name:

1. backends registered at run time with :func:`register_backend` (tests, embedders);
2. the built-in names (``sim``, ``nidaq``, ``can``) -> (module, class), imported only when
   chosen, so a missing driver fails *when that backend is built* with an install hint,
   never at import and never by silently falling back to ``sim``;
3. the entry-point group ``exoapp.backends`` (third-party packages);
4. a ``"package.module:ClassName"`` path (handy to hand a backend to a child process).

Unknown names raise :class:`~exoapp.errors.BackendUnavailable` listing the known ones.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from importlib import metadata
from typing import Any

from exoapp.errors import BackendUnavailable
from exoapp.io.bus import Backend

__all__ = ["BUILTIN_BACKENDS", "ENTRY_POINT_GROUP", "register_backend", "available_backends",
           "backend_class", "open_backend"]

ENTRY_POINT_GROUP = "exoapp.backends"

#: built-in backends: name -> (module, class); imported on first use
BUILTIN_BACKENDS: dict[str, tuple[str, str]] = {
    "sim": ("exoapp.io.sim_backend", "SimBackend"),
    "nidaq": ("exoapp.io.nidaq_backend", "NidaqBackend"),
    "can": ("exoapp.io.can_backend", "CanBackend"),
}

_RUNTIME: dict[str, Callable[..., Backend]] = {}


def register_backend(name: str, factory: Callable[..., Backend]) -> None:
    """Register ``factory`` (a Backend subclass or callable returning one) as ``name``."""
    _RUNTIME[name] = factory


def _entry_points() -> dict[str, metadata.EntryPoint]:
    try:
        return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata must not break the built-ins
        return {}


def available_backends() -> list[str]:
    """Every name that could be asked for (built, or not yet imported)."""
    return sorted(set(_RUNTIME) | set(BUILTIN_BACKENDS) | set(_entry_points()))


def _import(module: str, attr: str, name: str):
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise BackendUnavailable(
            f"backend '{name}': module {module!r} cannot be imported ({e}); "
            f"is it installed?") from e
    try:
        return getattr(mod, attr)
    except AttributeError as e:
        raise BackendUnavailable(f"backend '{name}': {module!r} has no {attr!r}") from e


def backend_class(name: str) -> Callable[..., Backend]:
    """The factory behind ``name`` (see the module doc for the lookup order)."""
    if name in _RUNTIME:
        return _RUNTIME[name]
    if name in BUILTIN_BACKENDS:
        return _import(*BUILTIN_BACKENDS[name], name)
    eps = _entry_points()
    if name in eps:
        try:
            return eps[name].load()
        except ImportError as e:
            raise BackendUnavailable(f"backend '{name}': entry point {eps[name].value!r} "
                                     f"failed to load: {e}") from e
    if ":" in name:
        module, _, attr = name.partition(":")
        return _import(module, attr, name)
    raise BackendUnavailable(f"unknown backend {name!r}; known: "
                             f"{', '.join(available_backends())}")


def open_backend(name: str, config: Mapping[str, Any] | None = None) -> Backend:
    """Build backend ``name`` and configure it with ``config`` (state CONFIGURED)."""
    backend = backend_class(name)()
    if not isinstance(backend, Backend):
        raise BackendUnavailable(f"backend '{name}' built a {type(backend).__name__}, "
                                 f"not an exoapp.io.bus.Backend")
    return backend.configure(config)
