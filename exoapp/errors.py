"""The exception hierarchy of exoapp.

One root (:class:`ExoError`) with typed children. Every error a user can cause carries a
one-line message naming the file, key/field, value or channel at fault; the command line
prints ``exoapp: error: <message>`` and exits non-zero, never a traceback. Vendor errors are
wrapped with ``raise ... from e`` so the cause stays available to developers.
"""

from __future__ import annotations


class ExoError(Exception):
    """Root of all exoapp errors. ``exit_code`` is what the CLI returns for it."""

    exit_code = 2


class InputError(ExoError, ValueError):
    """A bad argument or value given directly (CLI option, API argument)."""


class ConfigError(ExoError):
    """A malformed or invalid configuration file (model, subject, device, protocol, ...).

    The message names the file, the key (dotted path) and the offending value.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None,
                 value: object = None):
        self.file = file
        self.key = key
        self.value = value
        parts = []
        if file:
            parts.append(str(file))
        if key:
            parts.append(f"key '{key}'")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class ModelError(ConfigError):
    """A musculoskeletal model file that fails validation."""


class ProfileError(ConfigError):
    """A muscle-profile plugin or file that cannot be loaded, evaluated or checked."""


class InfeasibleTarget(ExoError):
    """A requested torque or force the muscles (or the device) cannot produce.

    ``attainable`` is the attainable (low, high) range in the same unit as the request.
    """

    def __init__(self, message: str, *, attainable: tuple[float, float] | None = None):
        self.attainable = attainable
        super().__init__(message)


class SolverError(ExoError):
    """A numerical solver failed where it should not have (a bug or a degenerate model)."""


class BackendUnavailable(ExoError):
    """A backend's driver or adapter is missing; the message carries an install hint."""


class BackendIOError(ExoError):
    """An I/O backend failed to read or write (wrapped vendor error)."""


class BackendTimeout(BackendIOError):
    """An I/O backend did not answer in time."""


class SafetyFault(ExoError):
    """The safety supervisor latched a fault; the actuator has been vented."""

    def __init__(self, cause: str, message: str):
        self.cause = cause
        super().__init__(f"{cause}: {message}")
