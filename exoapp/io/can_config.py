"""Configuration of the ``can`` backend: its option keys, the link timing and the bus.

The timing is the hardware file's ``[timing]`` table under the backend's ``timing``
overrides (:func:`load_timing`); the bus is opened from the hardware file's ``[bus]`` table
under the backend's ``bus`` options over python-can's own configuration (:func:`open_bus`),
their keys checked against python-can's (:mod:`exoapp.io.can_bus_keys`). The options
themselves are listed in :mod:`exoapp.io.can_backend`, the hardware-file keys in
``docs/hardware.md``. python-can is imported only when a bus is opened or checked.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from exoapp.errors import BackendUnavailable, ConfigError
from exoapp.io.can_bus_keys import check_common, check_interface_keys, check_typos, failer
from exoapp.io.hwfile import Table

__all__ = ["INSTALL_HINT", "BACKEND_KEYS", "TIMING_KEYS", "CanTiming", "check_options",
           "install_hint", "load_timing", "bus_config", "bus_label", "check_config",
           "open_bus"]

INSTALL_HINT = ("install python-can (pip install 'exoapp[can]', or 'python-can>=4.4') and "
                "the driver of your CAN adapter")
# Python modules a python-can interface needs beyond python-can itself: module ->
# (interface, the pip requirement that brings it; exoapp's 'can' extra includes it)
_INTERFACE_MODULES = {"msgpack": ("udp_multicast", "python-can[multicast]>=4.4,<5")}
BACKEND_KEYS = ("hardware", "bus", "python_can_config", "python_can_context", "timing",
                "lockstep_box")
TIMING_KEYS = ("heartbeat_period_s", "heartbeat_timeout_s", "connect_timeout_s",
               "sample_period_s", "read_wait_s", "send_timeout_s", "on_error_passive")


@dataclass(frozen=True)
class CanTiming:
    """The link timing (s; defaults in :func:`load_timing`) and what an error-passive
    controller does to the link (``on_error_passive``: ``"warn"`` or ``"fault"``)."""

    heartbeat_period_s: float
    heartbeat_timeout_s: float
    connect_timeout_s: float
    sample_period_s: float
    read_wait_s: float
    send_timeout_s: float
    on_error_passive: str


def install_hint(error: BaseException | None = None) -> str:
    """What to install for ``error`` (an exception opening a bus, or None for python-can
    itself missing): the Python module it names as missing and the command that brings it,
    else the driver of the CAN adapter (python-can imported, so it is not the one missing)."""
    if error is None:
        return INSTALL_HINT
    text = str(error)
    for module, (iface, req) in _INTERFACE_MODULES.items():
        if (isinstance(error, ImportError) and (error.name or "").split(".")[0] == module
                or re.search(rf"\b{module}\b.*not installed|no module named '{module}",
                             text, re.I)):
            return (f"interface '{iface}' needs the Python module {module!r}: pip install "
                    f"'exoapp[can]' (or '{req}')")
    if isinstance(error, ImportError) and error.name and error.name.split(".")[0] != "can":
        return (f"the Python module {error.name.split('.')[0]!r} is missing: install the "
                f"package that provides it")
    return ("python-can is installed: check the interface and channel, and install the "
            "driver of your CAN adapter")


def check_options(config: Mapping[str, Any]) -> None:
    """Refuse a backend option that is not one of :data:`BACKEND_KEYS`."""
    for k in config:
        if k not in BACKEND_KEYS:
            raise ConfigError(f"unknown can backend option (known: {', '.join(BACKEND_KEYS)})",
                              key=f"backend.{k}", value=config[k])


def load_timing(root: Table, overrides: Any) -> CanTiming:
    """The ``[timing]`` table of hardware file ``root`` with the backend's ``timing``
    option (a mapping or None) over it, validated."""
    tt = root.table("timing", required=False)
    over = overrides or {}
    if not isinstance(over, Mapping):
        raise ConfigError("must be a mapping", key="backend.timing", value=over)
    tt = Table({**tt.data, **over}, tt.file, tt.prefix)
    tt.only(TIMING_KEYS)
    # upper bounds: a value in ms read as s (heartbeat_timeout_s = 50) would let a dead
    # link go unseen for a minute
    ms = "seconds, not ms? (50 ms = 0.05 s)"
    t = CanTiming(
        heartbeat_period_s=tt.float("heartbeat_period_s", 0.01, lo=0.0, lo_open=True,
                                    hi=0.5, hint_hi=ms),
        heartbeat_timeout_s=tt.float("heartbeat_timeout_s", 0.05, lo=0.0, lo_open=True,
                                     hi=1.0, hint_hi=ms),
        connect_timeout_s=tt.float("connect_timeout_s", 0.25, lo=0.0, lo_open=True, hi=30.0,
                                   hint_hi=ms),
        sample_period_s=tt.float("sample_period_s", 0.001, lo=0.0, lo_open=True, hi=0.1,
                                 hint_hi=ms),
        read_wait_s=tt.float("read_wait_s", 0.0005, lo=0.0, hi=0.01, hint_hi=ms),
        send_timeout_s=tt.float("send_timeout_s", 0.0, lo=0.0, hi=0.1, hint_hi=ms),
        on_error_passive=tt.str("on_error_passive", "warn", choices=("warn", "fault")))
    if t.heartbeat_period_s >= t.heartbeat_timeout_s:
        raise tt.fail("heartbeat_period_s", f"must be shorter than heartbeat_timeout_s "
                      f"= {t.heartbeat_timeout_s}", t.heartbeat_period_s)
    return t


def bus_config(bt: Table, config: Mapping[str, Any]) -> dict[str, Any] | None:
    """The python-can configuration the bus would be opened with: the hardware file's
    ``[bus]`` table ``bt`` under the backend's ``bus`` option over python-can's own
    configuration; None for a ready ``can.BusABC``. Opens nothing. The keys given here are
    checked against python-can's (:mod:`exoapp.io.can_bus_keys`: an unknown key or
    interface, a wrong type is a ConfigError naming the file or option, key and value); a
    configuration that names no interface at all is :class:`BackendUnavailable`."""
    import can

    given = config.get("bus")
    if isinstance(given, can.BusABC):
        return None
    if given is not None and not isinstance(given, Mapping):
        raise ConfigError("must be a mapping of python-can options or a can.BusABC",
                          key="backend.bus", value=given)
    merged = {**bt.data, **(given or {})}
    # python-can passes every key on unchecked, and its BusABC drops the ones the interface
    # does not take: a typo (chanel = "can0") was lost and the bus opened on defaults
    fail = failer(bt, given or {})
    check_common(merged, fail)
    try:
        cfg = can.util.load_config(path=config.get("python_can_config"), config=merged,
                                   context=config.get("python_can_context"))
    except can.CanInterfaceNotImplementedError as e:
        check_typos(merged, fail)
        raise BackendUnavailable(
            f"backend 'can': no usable CAN interface configured"
            f"{'' if 'None' in str(e) else f' ({e})'}; set "
            f"bus.interface and bus.channel in {bt.file} or in the backend options, or "
            f"python-can's configuration (~/.canrc, CAN_INTERFACE/CAN_CHANNEL); "
            f"{install_hint(e)}") from e
    check_interface_keys(merged, cfg.get("interface"), fail)
    return cfg


def check_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The ``can`` backend's configure checks without the bus (``Backend.check_config``):
    the options, the hardware file (protocol, EMG channels, timing) and the python-can
    configuration the bus would be opened with (its interface must exist; nothing opens)."""
    from exoapp.io.can_protocol import load_protocol

    check_options(config)
    protocol, root = load_protocol(config.get("hardware", "exo_box_can"))
    root.only(("name", "description", "bus", "timing", "protocol"))
    load_timing(root, config.get("timing"))
    if config.get("lockstep_box") is not None:
        where = "the in-process box given as lockstep_box"
    else:
        cfg = bus_config(root.table("bus", required=False), config)
        where = "the given bus" if cfg is None else bus_label(cfg)
    return {"emg_muscles": tuple(protocol.emg_muscles),
            "checked": f"options, hardware file {root.file}, bus {where}",
            "not_checked": "the adapter and the actuator box (the bus is not opened)"}


def bus_label(cfg: Mapping[str, Any]) -> str:
    ch = cfg.get("channel")
    return f"interface {cfg.get('interface')!r} " + (
        f"channel {ch!r}" if ch is not None else "(its default channel)")


def open_bus(bt: Table, config: Mapping[str, Any]):
    """(bus, owned, label) for the hardware file's ``[bus]`` table ``bt`` and the backend
    options ``config``: a ready ``can.BusABC`` given as ``bus`` is used as is (not owned:
    the backend does not shut it down), otherwise a new bus is opened (owned)."""
    import can

    cfg = bus_config(bt, config)
    if cfg is None:
        given = config["bus"]
        return given, False, f"bus {given.channel_info!r}"
    label = bus_label(cfg)
    try:
        # the configuration as loaded and checked (bus_config): can.Bus(**cfg) read
        # python-can's default files and section again and added what they had
        bus = can.Bus(**{**cfg, "ignore_config": True})
    except (can.CanError, OSError, ImportError, ValueError, TypeError) as e:
        raise BackendUnavailable(f"backend 'can': cannot open {label}: "
                                 f"{type(e).__name__}: {e}; {install_hint(e)}") from e
    return bus, True, label
