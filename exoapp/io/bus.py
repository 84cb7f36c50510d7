"""The I/O bus: one abstract backend with a lifecycle, read() -> Sample, write(Command).

Lifecycle (ros2_control style)::

    UNCONFIGURED --configure()--> CONFIGURED --activate()--> ACTIVE
    ACTIVE --deactivate()--> CONFIGURED --close()--> CLOSED   (close() from any state)

* ``read()`` works while CONFIGURED or ACTIVE; ``write()`` only while ACTIVE (commands flow
  only while active; writing otherwise raises :class:`BusStateError`).
* ``activate()`` writes the safe command first; ``deactivate()`` and ``close()`` write the
  safe command (both chambers vented) before leaving ACTIVE, whatever happens.
* ``sync(t_s)`` tells a simulated backend what time it is (the loop's clock; in lockstep a
  virtual clock); hardware backends ignore it (their time passes on its own).

The base class owns the public methods; a backend overrides only the private hooks
``_configure``, ``_activate``, ``_deactivate``, ``_close``, ``_read``, ``_write`` and
``_sync`` (python-can ``recv()`` over ``_recv_internal()``). Vendor exceptions raised by a
hook are wrapped (``raise ... from e``): :class:`TimeoutError` -> :class:`BackendTimeout`,
anything else not already an :class:`~exoapp.errors.ExoError` -> :class:`BackendIOError`.
"""

from __future__ import annotations

import enum
import math
import threading
from collections.abc import Mapping
from typing import Any, ClassVar

from exoapp.errors import BackendIOError, BackendTimeout, ExoError
from exoapp.io.channels import SAFE_COMMAND, Command, Sample

__all__ = ["BusState", "BusStateError", "Backend"]


class BusState(enum.Enum):
    UNCONFIGURED = "unconfigured"
    CONFIGURED = "configured"
    ACTIVE = "active"
    CLOSED = "closed"


class BusStateError(BackendIOError):
    """An operation not allowed in the bus' current lifecycle state."""


class Backend:
    """Base of every I/O backend. Subclasses set ``name`` and override the hooks."""

    #: registry name of the backend ("sim", "nidaq", "can", ...)
    name: ClassVar[str] = "abstract"
    #: True if the backend is a simulation that can run faster than real time (lockstep)
    supports_lockstep: ClassVar[bool] = False

    def __init__(self) -> None:
        self._state = BusState.UNCONFIGURED
        self._lock = threading.Lock()          # serializes write() (loop vs. watchdog)
        self.config: Mapping[str, Any] = {}
        #: muscles whose EMG the backend delivers, in Sample.emg_V order
        self.emg_muscles: tuple[str, ...] = ()
        #: last command actually handed to the hardware
        self.last_command: Command = SAFE_COMMAND

    # ------------------------------------------------------------------ lifecycle
    @property
    def state(self) -> BusState:
        return self._state

    @property
    def active(self) -> bool:
        return self._state is BusState.ACTIVE

    def configure(self, config: Mapping[str, Any] | None = None) -> "Backend":
        """Apply ``config`` (backend-specific keys) and open the device. Returns self."""
        if self._state not in (BusState.UNCONFIGURED, BusState.CONFIGURED):
            raise BusStateError(f"backend '{self.name}': cannot configure while "
                                f"{self._state.value}")
        cfg = dict(config or {})
        self._call("configure", self._configure, cfg)
        self.config = cfg
        self._state = BusState.CONFIGURED
        return self

    def check_config(self, config: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
        """Validate ``config`` as :meth:`configure` would, opening nothing (no bus, no
        device): what a protocol check can tell before a session. Returns what it found,
        ``{"emg_muscles": (...), "checked": "...", "not_checked": "..."}``, or None if this
        backend cannot tell anything before it opens (the default)."""
        return None

    def activate(self) -> None:
        """Start commanding: the safe command is written first."""
        if self._state is BusState.ACTIVE:
            return
        if self._state is not BusState.CONFIGURED:
            raise BusStateError(f"backend '{self.name}': cannot activate while "
                                f"{self._state.value}")
        self._call("activate", self._activate)
        self._state = BusState.ACTIVE
        self._write_locked(SAFE_COMMAND)

    def deactivate(self) -> None:
        """Stop commanding; the safe command is written on the way out."""
        if self._state is not BusState.ACTIVE:
            return
        try:
            self._write_locked(SAFE_COMMAND)
        finally:
            self._state = BusState.CONFIGURED
            self._call("deactivate", self._deactivate)

    def close(self) -> None:
        """Vent (if active) and release the device. Idempotent."""
        if self._state is BusState.CLOSED:
            return
        try:
            self.deactivate()
        finally:
            self._state = BusState.CLOSED
            self._call("close", self._close)

    def __enter__(self) -> "Backend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ data
    def sync(self, t_s: float) -> None:
        """Tell the backend the loop's time (s since the loop started). Simulators advance
        their plant to ``t_s`` with the last command held; hardware ignores it."""
        if self._state not in (BusState.CONFIGURED, BusState.ACTIVE):
            raise BusStateError(f"backend '{self.name}': cannot sync while "
                                f"{self._state.value}")
        self._call("sync", self._sync, t_s)

    def read(self) -> Sample:
        """One reading of every input channel."""
        if self._state not in (BusState.CONFIGURED, BusState.ACTIVE):
            raise BusStateError(f"backend '{self.name}': cannot read while "
                                f"{self._state.value}")
        sample = self._call("read", self._read)
        if not isinstance(sample, Sample):
            raise BackendIOError(f"backend '{self.name}': read() returned "
                                 f"{type(sample).__name__}, not a Sample")
        return sample

    def write(self, command: Command) -> None:
        """Hand ``command`` to the valves (only while ACTIVE). Non-finite voltages are
        refused (:class:`BackendIOError` naming the channel); values are clipped to
        0-10 V."""
        if self._state is not BusState.ACTIVE:
            raise BusStateError(f"backend '{self.name}': commands flow only while active "
                                f"(state {self._state.value})")
        if not isinstance(command, Command):
            raise BackendIOError(f"backend '{self.name}': write() needs a Command, got "
                                 f"{type(command).__name__}")
        a, b = command.valve_a_V, command.valve_b_V
        if not (type(a) is float and type(b) is float and math.isfinite(a)
                and math.isfinite(b)):               # the per-tick case is the first test
            for ch, v in (("valve_a_V", a), ("valve_b_V", b)):
                try:
                    finite = not isinstance(v, bool) and math.isfinite(v)
                except TypeError:                    # not a number at all
                    finite = False
                if not finite:
                    raise BackendIOError(f"backend '{self.name}': channel '{ch}' value "
                                         f"{v!r} is not a finite number")
        self._write_locked(command.clamped())

    def write_safe(self) -> None:
        """Write the safe command if active (used by the loop's finally path and the
        watchdog thread; never raises on a closed bus)."""
        if self._state is BusState.ACTIVE:
            self._write_locked(SAFE_COMMAND)

    # ------------------------------------------------------------------ internals
    def _write_locked(self, command: Command) -> None:
        with self._lock:
            self._call("write", self._write, command)
            self.last_command = command

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except ExoError:
            raise
        except TimeoutError as e:
            raise BackendTimeout(f"backend '{self.name}': {what} timed out: {e}") from e
        except Exception as e:  # vendor errors
            raise BackendIOError(f"backend '{self.name}': {what} failed: "
                                 f"{type(e).__name__}: {e}") from e

    # ------------------------------------------------------------------ hooks
    def _configure(self, config: dict[str, Any]) -> None:
        """Validate ``config`` and open the device (raise ConfigError naming the key)."""

    def _activate(self) -> None:
        """Prepare to accept commands."""

    def _deactivate(self) -> None:
        """Stop accepting commands (the safe command has been written)."""

    def _close(self) -> None:
        """Release the device."""

    def _sync(self, t_s: float) -> None:
        """Advance a simulated plant to ``t_s``; hardware: nothing."""

    def _read(self) -> Sample:
        raise NotImplementedError

    def _write(self, command: Command) -> None:
        raise NotImplementedError
