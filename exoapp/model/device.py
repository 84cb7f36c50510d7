"""The actuated device: linkage + cylinder + two valves + supply + friction + sensors + limits.

Two devices ship in ``exoapp/data/devices/`` (see ``docs/devices.md``):

* ``thesis_rig`` -- the prototype of thesis Ch. 8: Bimba 097-DP (1-1/16 in bore, 5/16 in
  rod, 7 in stroke), two Festo MPYE-5-M5-010-B, 6 bar gauge supply, Omega LCM703-50 load
  cell (50 lbf = 222 N, which also caps the usable force). It cannot deliver the Table 4
  knee torques (SEED-NOTES 8): ~20 N m of resistive torque against ~150-240 N m needed.
* ``sim_rig`` (the default) -- a simulated device sized so that Table 4 is attainable with
  >= 1.25x margin over knee in [-pi/2, -pi/4]: 80 mm bore / 25 mm rod, 320 mm stroke,
  attachments 0.4 m from the knee, two Festo MPYE-5-3/8-010-B (2000 l/min) so that the
  ~13x larger chamber volumes still fill as fast as the thesis rig's (tracks ~1 Hz).
* ``sim_rig_pfc`` -- ``sim_rig`` with a position-feedback cylinder: the rod position read at
  1 kHz (0.02 mm) instead of the Polhemus tracker on the knee (thesis_table4 uses it).

Resisting knee extension (the rectus femoris exercise) needs a positive (flexing) actuator
torque ``tau = -B F``, i.e. a *pulling* cylinder: the rod-side annulus Ab is what counts.

TOML schema (SI units in the key names; pressures absolute unless ``_gauge``; keys with a
default in the dataclasses may be omitted; unknown keys are errors)::

    name = "sim_rig"                  # required
    description = "..."               # optional
    [linkage]   l1_m, l2_m, l3_m
    [cylinder]  bore_m, rod_m, stroke_m, dead_volume_a_m3, dead_volume_b_m3,
                temperature_K, polytropic_index, moving_mass_kg,
                end_stop_stiffness_N_m, end_stop_damping_N_s_m
    [valve_a]   model, nominal_flow_l_min, discharge_coefficient, dead_band_V,
    [valve_b]     leak_fraction, time_constant_s       (a = cap side, b = rod side)
    [supply]    pressure_Pa, atmosphere_Pa, line_resistance_Pa_s_kg
    [friction]  model = "karnopp" | "lugre", then that model's fields
                (exoapp.model.friction.KarnoppFriction / LuGreFriction)
    [sensors.load_cell]  model, range_N, noise_N, rate_Hz
    [sensors.pressure]   model, range_Pa_gauge, noise_Pa, rate_Hz
    [sensors.position]   model, noise_m, noise_rad, rate_Hz, latency_s, measures (knee|rod)
    [limits]    max_force_N, max_pressure_Pa, knee_min_rad, knee_max_rad

Every validation failure raises :class:`ConfigError` naming the file, the dotted key and the
value. Cross-checks: supply above atmosphere and at most ``limits.max_pressure_Pa``; the
pressure transmitter reads the supply; ``limits.max_force_N`` within the load-cell range;
over ``[knee_min_rad, knee_max_rad]`` the rod stays within ``[0, stroke]`` (the linkage can
be assembled with this cylinder).

The supply, sensor and limit parts are in :mod:`exoapp.model.device_parts` (re-exported
here); this module assembles them into a :class:`Device` and reads and writes device files.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import tomli_w

from exoapp.errors import ConfigError
from exoapp.model.device_parts import (ActuatorLimits, LoadCellSpec, PositionSensorSpec,
                                       PressureSensorSpec, SensorSpecs, SupplyParams)
from exoapp.model.friction import FRICTION_MODELS, FrictionModel
from exoapp.model.linkage import KneeLinkage
from exoapp.model.pneumatics import CylinderParams, _check_fail
from exoapp.model.valve import ValveParams

__all__ = ["SupplyParams", "LoadCellSpec", "PressureSensorSpec", "PositionSensorSpec",
           "SensorSpecs", "ActuatorLimits", "Device", "DEVICES_DIR", "DEFAULT_DEVICE_NAME",
           "list_devices", "load_device", "save_device", "device_from_dict",
           "device_to_dict", "device_hash"]

#: Directory of the shipped device files.
DEVICES_DIR = Path(__file__).resolve().parent.parent / "data" / "devices"
#: Device used when :func:`load_device` gets no path.
DEFAULT_DEVICE_NAME = "sim_rig"


@dataclass(frozen=True)
class Device:
    """A complete actuated knee device. ``valve_a`` feeds chamber A (cap side), ``valve_b``
    chamber B (rod side). Construction cross-checks the parts (module doc)."""

    name: str
    linkage: KneeLinkage
    cylinder: CylinderParams
    valve_a: ValveParams
    valve_b: ValveParams
    supply: SupplyParams
    friction: FrictionModel
    sensors: SensorSpecs
    limits: ActuatorLimits
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            _check_fail("name", self.name, "must be a non-empty string")
        ps, lim = self.supply.pressure_Pa, self.limits
        if ps > lim.max_pressure_Pa:
            _check_fail("limits.max_pressure_Pa", lim.max_pressure_Pa,
                        f"must be >= the supply pressure {ps!r} Pa")
        span = self.sensors.pressure.range_Pa_gauge
        if span < ps - self.supply.atmosphere_Pa:
            _check_fail("sensors.pressure.range_Pa_gauge", span, f"the transmitter cannot "
                        f"read the supply pressure ({ps - self.supply.atmosphere_Pa!r} Pa "
                        f"gauge)")
        if lim.max_force_N > self.sensors.load_cell.range_N:
            _check_fail("limits.max_force_N", lim.max_force_N, f"exceeds the load cell "
                        f"range {self.sensors.load_cell.range_N!r} N")
        x_lo = self.linkage.rod_length(lim.knee_min_rad)
        if x_lo < 0.0:
            _check_fail("limits.knee_min_rad", lim.knee_min_rad,
                        f"cannot be reached: the rod would need X = {x_lo:.4g} m < 0 "
                        f"(retracted cylinder linkage.l3_m too long)")
        x_hi = self.linkage.rod_length(lim.knee_max_rad)
        if x_hi > self.cylinder.stroke_m:
            _check_fail("limits.knee_max_rad", lim.knee_max_rad,
                        f"cannot be reached: the rod would need X = {x_hi:.4g} m > "
                        f"cylinder.stroke_m = {self.cylinder.stroke_m!r}")

    @property
    def supply_pressure_Pa(self) -> float:
        """Absolute supply pressure (Pa)."""
        return self.supply.pressure_Pa

    def rod_range_m(self) -> tuple[float, float]:
        """Rod extension (m) at the knee range-of-motion limits (min, max)."""
        return (self.linkage.rod_length(self.limits.knee_min_rad),
                self.linkage.rod_length(self.limits.knee_max_rad))

    def max_push_force_N(self) -> float:
        """Largest pneumatic push (N): A at supply, B vented: ``(Ps - Patm) Aa``."""
        c, s = self.cylinder, self.supply
        return s.pressure_Pa * c.area_a_m2 - s.atmosphere_Pa * (c.area_b_m2 + c.area_rod_m2)

    def max_pull_force_N(self) -> float:
        """Largest pneumatic pull, as a positive magnitude (N): B at supply, A vented:
        ``(Ps - Patm) Ab``."""
        c, s = self.cylinder, self.supply
        return -(s.atmosphere_Pa * c.area_a_m2 - s.pressure_Pa * c.area_b_m2
                 - s.atmosphere_Pa * c.area_rod_m2)

    def force_range_N(self) -> tuple[float, float]:
        """Usable cylinder force range (lo < 0 pull, hi > 0 push), N: the pneumatic
        capacity at supply pressure clipped to ``limits.max_force_N``."""
        f = self.limits.max_force_N
        return -min(self.max_pull_force_N(), f), min(self.max_push_force_N(), f)

    def knee_torque_capacity(self, knee_rad: float) -> tuple[float, float]:
        """Attainable actuator knee torque (lo, hi) in N m at ``knee_rad`` (+ = flexing,
        ``tau = -B F``): lo from the largest push, hi (resisting extension) from the
        largest pull. Static capacity: friction and valve dynamics not included."""
        f_lo, f_hi = self.force_range_N()
        b = self.linkage.moment_arm(knee_rad)
        return -b * f_hi, -b * f_lo


# ------------------------------------------------------------------------ TOML I/O
_TOP_KEYS = ("name", "description", "linkage", "cylinder", "valve_a", "valve_b", "supply",
             "friction", "sensors", "limits")
_SIMPLE_SECTIONS = {"linkage": KneeLinkage, "cylinder": CylinderParams,
                    "valve_a": ValveParams, "valve_b": ValveParams, "supply": SupplyParams,
                    "limits": ActuatorLimits}
_SENSOR_SECTIONS = {"load_cell": LoadCellSpec, "pressure": PressureSensorSpec,
                    "position": PositionSensorSpec}


def _rewrap(e: ConfigError, source: str, prefix: str) -> ConfigError:
    detail = getattr(e, "detail", None) or str(e)
    key = prefix + e.key if e.key else prefix.rstrip(".") or None
    err = ConfigError(detail, file=source, key=key, value=e.value)
    err.detail = detail  # type: ignore[attr-defined]
    return err


def _fail(source: str, key: str | None, message: str, value: object = None) -> ConfigError:
    return ConfigError(message, file=source, key=key, value=value)


def _no_unknown(table: dict, allowed: tuple[str, ...], prefix: str, source: str) -> None:
    for k, v in table.items():
        if k not in allowed:
            raise _fail(source, prefix + k, f"unknown key (value {v!r}); allowed: "
                        f"{', '.join(allowed)}", v)


def _table(data: dict, key: str, source: str, prefix: str = "") -> dict:
    if key not in data:
        raise _fail(source, prefix + key, "missing table")
    t = data[key]
    if not isinstance(t, dict):
        raise _fail(source, prefix + key, f"must be a table, got {t!r}", t)
    return t


def _build(cls: type, table: dict, prefix: str, source: str, skip: tuple[str, ...] = ()):
    """Build dataclass ``cls`` from a TOML table: no unknown keys, typed values."""
    init = {f.name: f for f in fields(cls) if f.init}
    _no_unknown(table, tuple(init) + skip, prefix, source)
    kwargs: dict[str, Any] = {}
    for name, f in init.items():
        key = prefix + name
        if name not in table:
            if f.default is MISSING and f.default_factory is MISSING:
                raise _fail(source, key, "missing key")
            continue
        v = table[name]
        if f.type in ("float", float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise _fail(source, key, f"must be a number, got {v!r}", v)
            v = float(v)
        elif f.type in ("str", str) and not isinstance(v, str):
            raise _fail(source, key, f"must be a string, got {v!r}", v)
        kwargs[name] = v
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise _rewrap(e, source, prefix) from e


def device_from_dict(data: dict[str, Any], source: str = "<device>") -> Device:
    """Build and validate a :class:`Device` from a TOML-shaped dict (module doc schema).

    ``source`` names the origin (file path) in error messages.
    """
    if not isinstance(data, dict):
        raise _fail(source, None, f"a device must be a table, got {data!r}", data)
    _no_unknown(data, _TOP_KEYS, "", source)
    for k in ("name", "description"):
        if k in data and not isinstance(data[k], str):
            raise _fail(source, k, f"must be a string, got {data[k]!r}", data[k])
    if "name" not in data:
        raise _fail(source, "name", "missing key")
    parts = {k: _build(cls, _table(data, k, source), k + ".", source)
             for k, cls in _SIMPLE_SECTIONS.items()}
    ft = _table(data, "friction", source)
    kind = ft.get("model")
    if not isinstance(kind, str) or kind not in FRICTION_MODELS:
        raise _fail(source, "friction.model", f"must be one of "
                    f"{', '.join(map(repr, FRICTION_MODELS))}, got {kind!r}", kind)
    friction = _build(FRICTION_MODELS[kind], {k: v for k, v in ft.items() if k != "model"},
                      "friction.", source, skip=("model",))
    st = _table(data, "sensors", source)
    _no_unknown(st, tuple(_SENSOR_SECTIONS), "sensors.", source)
    sensors = SensorSpecs(**{k: _build(cls, _table(st, k, source, "sensors."), f"sensors.{k}.",
                                       source)
                             for k, cls in _SENSOR_SECTIONS.items()})
    try:
        return Device(name=data["name"], description=data.get("description", ""),
                      friction=friction, sensors=sensors, **parts)
    except ConfigError as e:
        raise _rewrap(e, source, "") from e


def _plain(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj) if f.init}


def device_to_dict(device: Device) -> dict[str, Any]:
    """The TOML-shaped dict of ``device`` (inverse of :func:`device_from_dict`)."""
    d: dict[str, Any] = {"name": device.name}
    if device.description:
        d["description"] = device.description
    for k in _SIMPLE_SECTIONS:
        d[k] = _plain(getattr(device, k))
    d["friction"] = {"model": device.friction.kind, **_plain(device.friction)}
    d["sensors"] = {k: _plain(getattr(device.sensors, k)) for k in _SENSOR_SECTIONS}
    return d


def list_devices() -> list[str]:
    """Names of the shipped device files."""
    return sorted(p.stem for p in DEVICES_DIR.glob("*.toml"))


def _resolve(path: str | Path | None) -> Path:
    if path is None:
        return DEVICES_DIR / f"{DEFAULT_DEVICE_NAME}.toml"
    p = Path(path)
    if not p.exists() and p.suffix == "" and p.parent == Path("."):
        shipped = DEVICES_DIR / f"{p.name}.toml"
        if shipped.exists():
            return shipped
    return p


def load_device(path: str | Path | None = None) -> Device:
    """Read and validate a device TOML file.

    ``None`` loads the default shipped device (:data:`DEFAULT_DEVICE_NAME`); a bare name
    without suffix that is not an existing file (``"thesis_rig"``) loads that shipped device.
    """
    p = _resolve(path)
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as e:
        raise ConfigError(f"device file not found (shipped devices: "
                          f"{', '.join(list_devices())})", file=str(p)) from e
    except OSError as e:
        raise ConfigError(f"cannot read device file: {e.strerror or e}", file=str(p)) from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"not a text (UTF-8) file: {e.reason} at byte {e.start}",
                          file=str(p)) from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"invalid TOML: {e}", file=str(p)) from e
    return device_from_dict(data, source=str(p))


def save_device(device: Device, path: str | Path) -> None:
    """Write ``device`` as TOML that :func:`load_device` reads back equal (comments are
    not preserved)."""
    p = Path(path)
    try:
        with open(p, "wb") as fh:
            tomli_w.dump(device_to_dict(device), fh)
    except OSError as e:
        raise ConfigError(f"cannot write device file: {e.strerror or e}", file=str(p)) from e


def device_hash(device: Device) -> str:
    """SHA-256 (hex) of the device's canonical parameters (all TOML fields, including
    name and description). Equal devices hash equal across runs and platforms."""
    blob = json.dumps(device_to_dict(device), sort_keys=True, separators=(",", ":"),
                      allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()
