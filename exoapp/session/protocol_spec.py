"""The validated protocol: what one session runs, every default and override resolved.

:func:`exoapp.session.protocol.load_protocol` makes these from a protocol file (its module
doc is the file's schema); :func:`protocol_to_dict` is the protocol as run, for the
session manifest.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping

from exoapp.session.codes import Mode
from exoapp.session.states import SessionContext

__all__ = ["SetSpec", "EmgSpec", "ControllerSpec", "LimitsSpec", "RecordingSpec", "Protocol",
           "protocol_to_dict", "default_label", "custom_label"]

#: a default label in a manifest written before ``label_given`` was
_DEFAULT_LABEL = re.compile(r"set \d+: .+ \((direct|indirect)\)")


def default_label(index: int, profile: str, mode: str) -> str:
    """A set's label when the protocol gives none (``index`` from 1)."""
    return f"set {index}: {profile} ({mode})"


def custom_label(label, given: bool | None = None) -> str:
    """``label`` if the protocol gave it (``given``), "" if not: the default says nothing
    the set's number, profile and mode do not. ``given`` None (a manifest from before it
    was recorded): a label of the default's form counts as the default."""
    label = "" if label is None else str(label).strip()
    if given is None:
        return "" if _DEFAULT_LABEL.fullmatch(label) else label
    return label if given else ""


@dataclass(frozen=True)
class SetSpec:
    """One set, every override resolved. ``parameters`` are the profile's full parameter
    values (defaults with the protocol's overrides); ``profile_impl`` the loaded plugin."""

    index: int
    profile: str
    profile_origin: str
    profile_sha256: str | None     # of the profile's file (a built-in's module file)
    label: str
    mode: Mode
    repetitions: int
    parameters: Mapping[str, float]
    rest_s: float
    knee_velocity_rad_s: float
    range_rad: tuple[float, float]
    threshold_frac_mvc: float
    indirect_reference_rad: float | None
    label_given: bool = False      # the protocol gave ``label`` (else it is the default)
    profile_impl: Any = field(default=None, compare=False, repr=False,
                              metadata={"manifest": False})


@dataclass(frozen=True)
class EmgSpec:
    threshold_frac_mvc: float
    hold_s: float


@dataclass(frozen=True)
class ControllerSpec:
    """``gains`` as written in the file; ``params`` the plugin's resolved Params fields."""

    name: str
    gains: Mapping[str, Any]
    params: Mapping[str, Any]


@dataclass(frozen=True)
class LimitsSpec:
    max_force_N: float
    max_pressure_Pa: float
    max_knee_velocity_rad_s: float
    #: how long the sensors may go without a new sample before ``sensor_stale`` (a CAN
    #: box's frames jitter against the loop's ticks; at least one tick)
    sensor_stale_s: float = 0.005
    #: the load cell against the chamber pressures (``force_mismatch``): the difference
    #: allowed beyond a quarter of the force (None: the device's) and for how long
    force_mismatch_N: float | None = None
    force_mismatch_s: float = 0.01


@dataclass(frozen=True)
class RecordingSpec:
    enabled: bool
    directory: str
    flush_interval_s: float
    emg_muscles: tuple[str, ...]


@dataclass(frozen=True)
class Protocol:
    """A validated protocol (see the module doc); paths are absolute."""

    source: str
    digest: str
    name: str
    description: str
    subject: str
    model: str
    device: str
    device_name: str
    calibration: str | None
    calibration_stiction_N: float | None
    backend: str
    backend_options: Mapping[str, Any]
    target_muscle: str
    constrained_joints: tuple[str, ...]
    range_rad: tuple[float, float]
    knee_velocity_rad_s: float
    loop_rate_Hz: float
    inverse_method: str
    profile_dirs: tuple[str, ...]
    controller: ControllerSpec
    emg: EmgSpec
    dither_s: float
    rest_s: float
    rest_action: str
    limits: LimitsSpec
    recording: RecordingSpec
    sets: tuple[SetSpec, ...]
    notes: tuple[str, ...] = ()
    bank: Any = None           # session._bank.BankSpec with inverse_method = "bank"

    @property
    def total_repetitions(self) -> int:
        return sum(s.repetitions for s in self.sets)

    def session_context(self) -> SessionContext:
        """A fresh :class:`SessionContext` sized by this protocol (calibrated if the
        calibration file holds a valid stiction)."""
        return SessionContext(
            reps_per_set=tuple(s.repetitions for s in self.sets),
            rest_s=tuple(s.rest_s for s in self.sets), dither_s=self.dither_s,
            hold_s=self.emg.hold_s, max_stiction_N=self.limits.max_force_N,
            stiction_N=self.calibration_stiction_N)


def _plain(v: Any) -> Any:
    if isinstance(v, Mode):
        return v.name.lower()
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)
                if f.metadata.get("manifest", True)}
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def protocol_to_dict(p: Protocol) -> dict[str, Any]:
    """JSON-ready dict of ``p`` as it will run (resolved paths, defaults, per-set values)
    for the session manifest. Loaded plugin objects are left out."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _plain(p)
