"""Channel map of the ``nidaq`` backend: the hardware file (``exoapp/data/hardware/``).

Schema (SI; ``docs/hardware.md`` has the thesis rig's wiring table)::

    name = "thesis_rig_nidaq"
    device = "thesis_rig"                # device file the rig drives (optional)
    [daq]
    device = "Dev1"                      # NI MAX name
    product_type = "USB-6229"            # expected product: configure refuses another
    sample_rate_Hz = 1000.0              # AI sample clock (device clock, continuous)
    buffer_s = 1.0                       # AI buffer length
    read_timeout_s = 0.1                 # a read waits this long for one new sample
    write_timeout_s = 0.05
    [watchdog]
    mode = "auto"                        # auto | hardware | host
    timeout_s = 0.05                     # hardware expiry / host heartbeat timeout
    idle_output = "zero_volts"           # AO idle behaviour to request: zero_volts | off
    [inputs.<channel>]                   # pressure_a_Pa, pressure_b_Pa, force_N,
    physical_channel = "Dev1/ai0"        # rod_position_m (required), knee_angle_rad,
    terminal_config = "RSE"              # emg_<muscle>_V (optional)
    min_V = 0.0                          # RSE | NRSE | DIFF | PSEUDO_DIFF | DEFAULT
    max_V = 10.0
    scale = { slope = 1.0e5, offset = 101325.0 }   # V -> channel unit (hwfile.LinearScale)
    [outputs.valve_a_V]                  # valve_a_V, valve_b_V (required)
    physical_channel = "Dev1/ao0"
    min_V = 0.0
    max_V = 10.0
    scale = { slope = 1.0, offset = 0.0 }          # command V -> AO V (optional)

Checks: required channels present, unknown channels/keys refused, a physical channel used
once (and, on an M Series, ``DIFF`` on ``aiN`` also takes ``ai(N+8)``), ``min_V < max_V``
within +-10 V, every valve command 0..10 V (and the safe 0 V) inside the AO range.
Opening the backend (before any task exists) checks that DAQmx knows ``[daq] device`` and,
if ``product_type`` is given, that DAQmx reports that product for it (case and spacing
aside; ``nidaqmx.system.Device(device).product_type``, the name NI MAX shows).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from exoapp.errors import ConfigError
from exoapp.io.channels import VALVE_MAX_V, VALVE_MIN_V, VENT_VOLTAGE_V
from exoapp.io.hwfile import LinearScale, Table, load_hardware

__all__ = ["AIChannel", "AOChannel", "NidaqRig", "load_nidaq_rig", "TERMINAL_CONFIGS",
           "WATCHDOG_MODES", "REQUIRED_INPUTS", "VALVES"]

TERMINAL_CONFIGS = ("RSE", "NRSE", "DIFF", "PSEUDO_DIFF", "DEFAULT")
WATCHDOG_MODES = ("auto", "hardware", "host")
REQUIRED_INPUTS = ("pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m")
OPTIONAL_INPUTS = ("knee_angle_rad",)
VALVES = ("valve_a_V", "valve_b_V")
_AI = re.compile(r"^(?P<dev>[^/]+)/ai(?P<n>\d+)$", re.IGNORECASE)
_DAQ_LIMIT_V = 10.0


@dataclass(frozen=True)
class AIChannel:
    name: str
    physical_channel: str
    terminal_config: str
    min_V: float
    max_V: float
    scale: LinearScale

    def eng_range(self) -> tuple[float, float]:
        a, b = self.scale(self.min_V), self.scale(self.max_V)
        return (min(a, b), max(a, b))


@dataclass(frozen=True)
class AOChannel:
    name: str
    physical_channel: str
    min_V: float
    max_V: float
    scale: LinearScale


@dataclass(frozen=True)
class NidaqRig:
    file: str
    name: str
    device_file: str | None
    device: str
    product_type: str | None
    sample_rate_Hz: float
    buffer_s: float
    read_timeout_s: float
    write_timeout_s: float
    watchdog_mode: str
    watchdog_timeout_s: float
    idle_output: str
    inputs: tuple[AIChannel, ...]
    outputs: tuple[AOChannel, ...]

    @property
    def buffer_samples(self) -> int:
        return max(2, int(round(self.sample_rate_Hz * self.buffer_s)))

    @property
    def emg_muscles(self) -> tuple[str, ...]:
        return tuple(c.name[4:-2] for c in self.inputs if c.name.startswith("emg_"))

    def output(self, name: str) -> AOChannel:
        return next(c for c in self.outputs if c.name == name)


def _volts(t: Table) -> tuple[float, float]:
    lo = t.float("min_V", hi=_DAQ_LIMIT_V)
    hi = t.float("max_V", hi=_DAQ_LIMIT_V)
    if lo < -_DAQ_LIMIT_V:
        raise t.fail("min_V", f"must be >= {-_DAQ_LIMIT_V} V", lo)
    if not lo < hi:
        raise t.fail("max_V", f"must exceed min_V = {lo}", hi)
    return lo, hi


def _scale(t: Table) -> LinearScale:
    if "scale" not in t:
        return LinearScale()
    return LinearScale.from_table(t.table("scale"))


def load_nidaq_rig(path, overrides: dict[str, Any] | None = None) -> NidaqRig:
    """Read and validate a nidaq hardware file; ``overrides`` = ``{"daq": {...},
    "watchdog": {...}}`` replaces keys of those tables (backend options)."""
    root = load_hardware(path)
    root.only(("name", "description", "device", "daq", "watchdog", "inputs", "outputs"))
    over = overrides or {}
    daq = root.table("daq")
    daq = Table({**daq.data, **(over.get("daq") or {})}, daq.file, daq.prefix)
    daq.only(("device", "product_type", "sample_rate_Hz", "buffer_s", "read_timeout_s",
              "write_timeout_s"))
    wd = root.table("watchdog", required=False)
    wd = Table({**wd.data, **(over.get("watchdog") or {})}, wd.file, wd.prefix)
    wd.only(("mode", "timeout_s", "idle_output"))
    inputs_t, outputs_t = root.table("inputs"), root.table("outputs")
    used: dict[str, str] = {}
    dev_name = daq.str("device")

    def claim(t: Table, phys: str, name: str) -> None:
        key = phys.lower()
        if key in used:
            raise t.fail("physical_channel", f"already used by '{used[key]}'", phys)
        # a channel of another device than [daq] device (its watchdog, its clock) failed
        # late, at the watchdog, as DAQmx -200220 naming neither (a cDAQ module's
        # "cDAQ1Mod1/ai0" is on the chassis "cDAQ1")
        if not key.split("/", 1)[0].startswith(dev_name.lower()):
            raise t.fail("physical_channel", f"is not on the [daq] device '{dev_name}' "
                         f"(daq.device)", phys)
        used[key] = name

    inputs = []
    for name in inputs_t.keys():
        if name not in REQUIRED_INPUTS + OPTIONAL_INPUTS and not (
                name.startswith("emg_") and name.endswith("_V") and len(name) > 6):
            raise inputs_t.fail(name, "is not an input channel (pressure_a_Pa, "
                                "pressure_b_Pa, force_N, rod_position_m, knee_angle_rad, "
                                "emg_<muscle>_V)", name)
        t = inputs_t.table(name)
        t.only(("physical_channel", "terminal_config", "min_V", "max_V", "scale"))
        phys = t.str("physical_channel")
        term = t.str("terminal_config", "DEFAULT", choices=TERMINAL_CONFIGS)
        claim(t, phys, name)
        m = _AI.match(phys)
        if term == "DIFF" and m and int(m["n"]) % 16 < 8:
            claim(t, f"{m['dev']}/ai{int(m['n']) + 8}", f"{name} (negative input of DIFF)")
        lo, hi = _volts(t)
        inputs.append(AIChannel(name, phys, term, lo, hi, _scale(t)))
    for name in REQUIRED_INPUTS:
        if name not in inputs_t:
            raise ConfigError("missing required input channel", file=root.file,
                              key=inputs_t.key(name))
    outputs = []
    for name in outputs_t.keys():
        if name not in VALVES:
            raise outputs_t.fail(name, f"is not an output channel ({', '.join(VALVES)})",
                                 name)
        t = outputs_t.table(name)
        t.only(("physical_channel", "min_V", "max_V", "scale"))
        phys = t.str("physical_channel")
        claim(t, phys, name)
        lo, hi = _volts(t)
        sc = _scale(t)
        for v in (VALVE_MIN_V, VALVE_MAX_V, VENT_VOLTAGE_V):
            if not lo - 1e-9 <= sc(v) <= hi + 1e-9:
                raise t.fail("max_V" if sc(v) > hi else "min_V",
                             f"the AO range [{lo}, {hi}] V must hold the valve command "
                             f"{v} V (-> {sc(v)} V at the pin)", hi if sc(v) > hi else lo)
        outputs.append(AOChannel(name, phys, lo, hi, sc))
    for name in VALVES:
        if name not in outputs_t:
            raise ConfigError("missing required output channel", file=root.file,
                              key=outputs_t.key(name))
    outputs.sort(key=lambda c: VALVES.index(c.name))
    rate = daq.float("sample_rate_Hz", 1000.0, lo=0.0, lo_open=True)
    if rate * len(inputs) > 250_000:
        raise daq.fail("sample_rate_Hz", f"{len(inputs)} channels at this rate exceed the "
                       f"USB-6229's 250 kS/s aggregate", rate)
    dev_file = root.get("device", None)
    if dev_file is not None and not isinstance(dev_file, str):
        raise root.fail("device", "must be a device file or shipped name", dev_file)
    return NidaqRig(
        file=root.file, name=root.str("name"), device_file=dev_file,
        device=daq.str("device"),
        product_type=daq.str("product_type") if "product_type" in daq else None,
        sample_rate_Hz=rate, buffer_s=daq.float("buffer_s", 1.0, lo=0.0, lo_open=True),
        read_timeout_s=daq.float("read_timeout_s", 0.1, lo=0.0),
        write_timeout_s=daq.float("write_timeout_s", 0.05, lo=0.0),
        watchdog_mode=wd.str("mode", "auto", choices=WATCHDOG_MODES),
        watchdog_timeout_s=wd.float("timeout_s", 0.05, lo=0.0, lo_open=True, hi=10.0,
                                    hint_hi="the dead-man vents after this long: seconds, "
                                            "not ms? (50 ms = 0.05 s)"),
        idle_output=wd.str("idle_output", "zero_volts", choices=("zero_volts", "off")),
        inputs=tuple(inputs), outputs=tuple(outputs))


def check_keys(config: dict[str, Any], keys) -> None:
    """Refuse a ``nidaq`` backend option that is not one of ``keys``."""
    for k in config:
        if k not in keys:
            raise ConfigError(f"unknown nidaq backend option (known: {', '.join(keys)})",
                              key=f"backend.{k}", value=config[k])


def check_config(config: dict[str, Any], keys) -> dict[str, Any]:
    """The ``nidaq`` backend's configure checks without the DAQ (``Backend.check_config``):
    its options ``keys`` and hardware file, with the ``daq``/``watchdog`` overrides."""
    check_keys(config, keys)
    rig = load_nidaq_rig(config.get("hardware", "thesis_rig_nidaq"),
                         {k: config.get(k) for k in ("daq", "watchdog")})
    return {"emg_muscles": tuple(rig.emg_muscles), "device_file": rig.device_file,
            "hardware_file": str(rig.file),
            "checked": f"options, hardware file {rig.file}",
            "not_checked": "the DAQ device and its channels (no task is created)"}
