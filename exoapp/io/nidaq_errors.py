"""DAQmx status codes as typed exoapp errors (the ``nidaq`` backend's error table,
``docs/hardware.md``): :func:`daq_error` maps a ``nidaqmx.errors.DaqError`` to
:class:`DaqmxIOError`, :class:`DaqmxTimeout`, :class:`~exoapp.errors.BackendUnavailable` or
(a bad channel or range while configuring, with a key) :class:`~exoapp.errors.ConfigError`,
keeping the DAQmx code as ``error_code``. Needs no nidaqmx."""

from __future__ import annotations

from exoapp.errors import (BackendIOError, BackendTimeout, BackendUnavailable, ConfigError,
                           ExoError)

__all__ = ["DaqmxIOError", "DaqmxTimeout", "daq_error", "UNKNOWN_DEVICE"]

UNKNOWN_DEVICE = -200220        # "Device identifier is invalid": a name DAQmx does not know
_OVERFLOW = {-200279: "input buffer overwritten: the loop did not read fast enough",
             -200222: "acquisition stopped to prevent an input buffer overwrite",
             -200361: "device FIFO overflow (bus bandwidth)",
             -200613: "acquisition stopped to prevent an input buffer overwrite"}
_TIMEOUT = {-200284: "samples not acquired within the read timeout",
            -200221: "timeout exceeded", -200560: "wait until done timed out"}
_GONE = {-201003: "device cannot be accessed (disconnected?)",
         -200324: "device absent or unavailable", -200045: "device removed"}
_UNAVAILABLE = {-200220: "device identifier invalid (not in NI MAX?)",
                -50103: "resource reserved (another task or program uses the device)"}
_CONFIG = {-200170: "physical channel does not exist", -200086: "invalid channel syntax",
           -200077: "value not supported", -200082: "minimum not less than maximum"}
_WDT_EXPIRED = {-200678: "hardware watchdog expired: outputs held in their expiration "
                         "(safe) state"}
_UNSUPPORTED = (-200662, -200452, -201427, -200635)


class DaqmxIOError(BackendIOError):
    """A DAQmx failure (``error_code``: the DAQmx status code)."""

    def __init__(self, message: str, error_code: int | None = None) -> None:
        self.error_code = error_code
        super().__init__(message)


class DaqmxTimeout(BackendTimeout):
    """A DAQmx timeout (``error_code``: the DAQmx status code)."""

    def __init__(self, message: str, error_code: int | None = None) -> None:
        self.error_code = error_code
        super().__init__(message)


def daq_error(e: BaseException, what: str, *, file: str | None = None,
              key: str | None = None, value: object = None) -> ExoError:
    """The exoapp error for a DAQmx error ``e`` raised while doing ``what``."""
    code = getattr(e, "error_code", None)
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    text = f"backend 'nidaq': {what} failed: DAQmx error {code}: {first}"
    if code in _OVERFLOW:
        err: ExoError = DaqmxIOError(f"{text} ({_OVERFLOW[code]})", code)
    elif code in _TIMEOUT:
        err = DaqmxTimeout(f"{text} ({_TIMEOUT[code]})", code)
    elif code in _GONE:
        err = DaqmxIOError(f"{text} ({_GONE[code]})", code)
    elif code in _WDT_EXPIRED:
        err = DaqmxIOError(f"{text} ({_WDT_EXPIRED[code]})", code)
    elif code in _UNAVAILABLE:
        err = BackendUnavailable(f"{text} ({_UNAVAILABLE[code]})")
    elif code in _CONFIG and key is not None:
        err = ConfigError(f"{text} ({_CONFIG[code]})", file=file, key=key, value=value)
    else:
        err = DaqmxIOError(text, code)
    err.error_code = code  # type: ignore[attr-defined]
    return err
