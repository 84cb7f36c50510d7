"""Controller plugin base: frozen input -> valve Command, and the plugin registry.

A controller plugin subclasses :class:`Controller`, sets ``name`` and a frozen ``Params``
dataclass (every field documented with its unit), and overrides the private hook
``_step(inp) -> Command`` (and ``_reset()`` if it keeps state). The public :meth:`step` is
owned by the base: it checks the input, calls the hook, checks the output (a
:class:`~exoapp.io.channels.Command` with finite voltages, else :class:`ControllerError`)
and clips it to the valves' 0-10 V range. A plugin never sees the backend: the loop reads
the sample, builds a :class:`ControllerInput`, and the safety supervisor filters whatever
the plugin returns before anything is written.

Registry: built-in names (``pi``, ``feedforward_pi`` in the top-level ``plugins``
package), the entry-point group ``exoapp.controllers``, or a ``"module:Class"`` path.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass
from importlib import metadata
from typing import Any, ClassVar

from exoapp.errors import ConfigError, ExoError
from exoapp.fastinit import fast_constructor
from exoapp.io.channels import Command

__all__ = ["ControllerInput", "ControllerError", "Controller", "ENTRY_POINT_GROUP",
           "BUILTIN_CONTROLLERS", "controller_class", "load_controller",
           "available_controllers"]

ENTRY_POINT_GROUP = "exoapp.controllers"
BUILTIN_CONTROLLERS: dict[str, tuple[str, str]] = {
    "pi": ("plugins.pi", "PIController"),
    "feedforward_pi": ("plugins.feedforward_pi", "FeedforwardPIController"),
}


class ControllerError(ExoError):
    """A controller plugin that cannot be loaded or returned an invalid command."""


@dataclass(frozen=True, slots=True)
class ControllerInput:
    """Everything a force controller may use for one tick (SI units).

    ``force_ref_rate_N_s`` is the reference's time derivative when the reference source
    knows it (NaN otherwise: a controller that needs it differentiates itself).
    """

    t_s: float                       # loop time (s)
    dt_s: float                      # measured time since the previous tick (s)
    force_ref_N: float               # desired actuator force (N, + = push)
    force_N: float                   # measured force (load cell, N)
    pressure_a_Pa: float             # chamber A, absolute (Pa)
    pressure_b_Pa: float             # chamber B, absolute (Pa)
    rod_position_m: float            # rod extension from retracted (m)
    rod_velocity_m_s: float = 0.0    # estimated rod velocity (m/s, + = extending)
    force_ref_rate_N_s: float = math.nan


#: ``ControllerInput(...)`` with all nine fields given positionally, fast (the loop's)
make_input = fast_constructor(ControllerInput)


class Controller:
    """Base of all controller plugins; see the module doc."""

    name: ClassVar[str] = "abstract"
    #: frozen dataclass of the plugin's parameters (defaults = documented defaults)
    Params: ClassVar[type] = type(None)

    def __init__(self, params: Any = None, **overrides: Any) -> None:
        if params is None:
            known = self.parameter_names() if dataclasses.is_dataclass(self.Params) else None
            unknown = sorted(set(overrides) - set(known)) if known is not None else []
            if unknown:
                raise ConfigError(f"controller '{self.name}': unknown parameter "
                                  f"'{unknown[0]}' (known: {', '.join(self.parameter_names())})",
                                  key=unknown[0], value=overrides[unknown[0]])
            try:
                params = self.Params(**overrides)
            except TypeError as e:
                raise ConfigError(f"controller '{self.name}': {e}") from e
        elif overrides:
            params = _replace(self.name, params, overrides)
        self.params = params
        self.reset()

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        """The fields of :attr:`Params` (none if a plugin's ``Params`` is no dataclass)."""
        P = cls.Params
        if not (isinstance(P, type) and dataclasses.is_dataclass(P)):
            return ()
        return tuple(f.name for f in dataclasses.fields(P))

    def reset(self) -> None:
        """Forget all internal state (integrators, filters)."""
        self._reset()

    def step(self, inp: ControllerInput) -> Command:
        """Valve command for this tick."""
        if not (inp.dt_s > 0.0 and math.isfinite(inp.dt_s)):
            raise ControllerError(f"controller '{self.name}': dt_s must be > 0, got "
                                  f"{inp.dt_s!r}")
        cmd = self._step(inp)
        if not isinstance(cmd, Command):
            raise ControllerError(f"controller '{self.name}': _step returned "
                                  f"{type(cmd).__name__}, not a Command")
        try:
            finite = cmd.is_finite()
        except TypeError:                       # e.g. Command("7", "3")
            raise ControllerError(f"controller '{self.name}': non-numeric command "
                                  f"({cmd.valve_a_V!r} V, {cmd.valve_b_V!r} V)") from None
        if not finite:
            raise ControllerError(f"controller '{self.name}': non-finite command "
                                  f"({cmd.valve_a_V!r} V, {cmd.valve_b_V!r} V)")
        return cmd.clamped()

    # ------------------------------------------------------------------ hooks
    def _reset(self) -> None:
        pass

    def _step(self, inp: ControllerInput) -> Command:
        raise NotImplementedError


def _replace(name: str, params: Any, overrides: dict[str, Any]) -> Any:
    try:
        return dataclasses.replace(params, **overrides)
    except TypeError as e:
        raise ConfigError(f"controller '{name}': {e}") from e


def _entry_points() -> dict[str, metadata.EntryPoint]:
    try:
        return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover
        return {}


def available_controllers() -> list[str]:
    return sorted(set(BUILTIN_CONTROLLERS) | set(_entry_points()))


def controller_class(name: str) -> type[Controller]:
    """The plugin class registered as ``name``."""
    eps = _entry_points()
    if name in BUILTIN_CONTROLLERS:
        module, attr = BUILTIN_CONTROLLERS[name]
    elif name in eps:
        module, _, attr = eps[name].value.partition(":")
    elif ":" in name:
        module, _, attr = name.partition(":")
    else:
        raise ControllerError(f"unknown controller {name!r}; known: "
                              f"{', '.join(available_controllers())}")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ControllerError(f"controller '{name}': cannot load {module}:{attr}: {e}") from e
    except (Exception, SystemExit) as e:  # the plugin module's own failure (or sys.exit())
        raise ControllerError(f"controller '{name}': importing {module} failed: "
                              f"{type(e).__name__}: {e}") from e
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ControllerError(f"controller '{name}': {module}:{attr} is not a Controller")
    return cls


def load_controller(name: str, **params: Any) -> Controller:
    """Build controller ``name`` with parameter overrides ``params`` (ConfigError names an
    unknown or invalid parameter)."""
    cls = controller_class(name)
    try:
        return cls(**params)
    except ExoError:
        raise
    except (Exception, SystemExit) as e:  # a plugin's constructor failing is bad input too
        raise ControllerError(f"controller '{name}': {cls.__name__}() failed: "
                              f"{type(e).__name__}: {e}") from e
