"""What ``exoapp run`` needs from a protocol's backend, checked before a session without
opening any hardware (``exoapp protocol check``).

A session on hardware (any backend but the simulator and the emulated CAN box) opens the
backend with the protocol's ``[backend_options]``, needs an EMG channel for the target
muscle among the backend's and an MVC level from the calibration file (``[emg] mvc_V``):
:func:`backend_preflight` checks the options the way the backend's ``configure`` does
(:meth:`exoapp.io.bus.Backend.check_config`: for ``can`` the hardware file and the
python-can configuration the bus would be opened with; for ``nidaq`` the hardware file),
then the EMG channel and the MVC level, raising the error ``run`` would raise. What only
opening the backend can tell (the adapter, the box or the DAQ being there) is said, not
checked.
"""

from __future__ import annotations

from exoapp.errors import ConfigError

__all__ = ["backend_preflight"]


def backend_preflight(p) -> list[str]:
    """Check what a session of protocol ``p`` needs from its backend (module doc); returns
    the lines saying what was checked and what was not. Raises what ``exoapp run`` would:
    :class:`~exoapp.errors.BackendUnavailable` (no driver, no usable interface) or
    :class:`~exoapp.errors.ConfigError` (a bad option, no EMG channel, no MVC level)."""
    from exoapp.io.registry import backend_class
    from exoapp.session.protocol import backend_option_error

    if p.backend == "sim":
        return []
    options = dict(p.backend_options)
    if p.backend == "can" and options.get("emulator"):
        return ["backend can: the in-process emulated actuator box (no hardware opened)"]
    backend = backend_class(p.backend)()        # its driver is there (nothing is opened)
    check = getattr(backend, "check_config", None)
    try:
        found = check(options) if callable(check) else None
    except ConfigError as e:
        raise backend_option_error(e, p) from e
    if found is None:
        return [f"backend {p.backend}: driver found; its options are not checked before it "
                f"opens (at the session's start)"]
    from exoapp.model.device import load_device
    from exoapp.session.assemble import (calibration_values, check_hardware_device,
                                         check_target_emg, no_mvc_error)

    check_hardware_device(p, load_device(p.device), found.get("device_file"),
                          found.get("hardware_file"))
    emg = tuple(found.get("emg_muscles", ()))
    check_target_emg(p, emg)
    if not calibration_values(p).get("mvc_V"):
        raise no_mvc_error(p)
    return [f"backend {p.backend}: checked {found.get('checked', 'its options')}; "
            f"EMG {', '.join(emg)}; MVC level from the calibration file",
            f"backend {p.backend}: not checked: {found.get('not_checked', 'the hardware')}; "
            f"`exoapp hw check --backend {p.backend}` reads the hardware"]
