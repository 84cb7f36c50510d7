"""Force tracking at a fixed rod position (thesis Fig. 9) and its metrics.

:func:`run_tracking` clamps the simulated rod (``mechanics = "clamped"``) or uses any
backend given, tracks a sinusoid between ``low`` and ``high`` fractions of the supply force
(the force of chamber A at supply pressure with B vented; default 0.2 .. 0.8, the high end
lowered to 90 % of the device's force limit where 0.8 x supply exceeds it, and a given end
beyond the limit refused before anything moves) and returns amplitude ratio,
phase lag and RMS error over whole periods after a settling time. Amplitude and phase come
from a least-squares fit of ``a sin + b cos + c`` at the reference frequency to reference
and measurement alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exoapp.control.controller import controller_class, load_controller
from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.plant import resolve_device, supply_force_N
from exoapp.control.record import COL
from exoapp.control.reference import SineReference
from exoapp.control.signals import raise_for_signal
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.errors import ConfigError, InputError, SafetyFault
from exoapp.io.registry import open_backend

__all__ = ["TrackingResult", "reference_range", "sine_metrics", "run_tracking"]

#: the default reference, fractions of the supply force (thesis Fig. 9), and the share of
#: the device's force limit the default high end keeps to (the PI loop overshoots ~10 %)
DEFAULT_LOW, DEFAULT_HIGH = 0.2, 0.8
_LIMIT_SHARE = 0.9


@dataclass(frozen=True)
class TrackingResult:
    controller: str
    freq_Hz: float
    low_N: float
    high_N: float
    amplitude_ratio: float
    gain_dB: float
    phase_lag_deg: float          # > 0: the measurement lags the reference
    rms_error_N: float
    rms_error_pct: float          # of the reference's peak-to-peak span
    ticks: int
    fault: str | None
    low: float = DEFAULT_LOW      # the reference's ends, fractions of the supply force
    high: float = DEFAULT_HIGH
    note: str | None = None       # the default high end lowered to the force limit

    def row(self) -> str:
        return (f"{self.controller:15s} {self.freq_Hz:6.2f} {self.amplitude_ratio:8.3f} "
                f"{self.gain_dB:+7.2f} {self.phase_lag_deg:8.1f} {self.rms_error_N:9.1f} "
                f"{self.rms_error_pct:6.1f}%")


def _fit(t: np.ndarray, y: np.ndarray, w: float) -> tuple[float, float]:
    m = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    a, b, _ = np.linalg.lstsq(m, y, rcond=None)[0]
    return math.hypot(a, b), math.atan2(b, a)


def sine_metrics(t: np.ndarray, ref: np.ndarray, meas: np.ndarray,
                 freq_Hz: float) -> tuple[float, float, float]:
    """(amplitude ratio, phase lag deg, RMS error) of ``meas`` against ``ref``."""
    w = 2 * math.pi * freq_Hz
    ar, pr = _fit(t, ref, w)
    am, pm = _fit(t, meas, w)
    lag = math.degrees((pr - pm + math.pi) % (2 * math.pi) - math.pi)
    return am / ar, lag, float(np.sqrt(np.mean((ref - meas) ** 2)))


def reference_range(dev, low: float | None = None,
                    high: float | None = None) -> tuple[float, float, str | None]:
    """(low, high, note): the reference's ends as fractions of ``dev``'s supply force.

    None takes the default (:data:`DEFAULT_LOW`, :data:`DEFAULT_HIGH`); the default high end
    is lowered to 90 % of the device's force limit where it would exceed it (``note`` says
    so); an end given beyond the limit is refused (:class:`InputError`)."""
    fs = supply_force_N(dev)
    lim = dev.limits.max_force_N
    lo = DEFAULT_LOW if low is None else low
    hi, note = (DEFAULT_HIGH if high is None else high), None
    if high is None and hi * fs > _LIMIT_SHARE * lim:
        hi = _LIMIT_SHARE * lim / fs
        note = (f"reference high end lowered from {DEFAULT_HIGH:g} ({DEFAULT_HIGH * fs:.1f} N) "
                f"to {hi:.3f} x supply ({hi * fs:.1f} N, 90 % of device '{dev.name}' force "
                f"limit {lim:g} N)")
    if not 0.0 <= lo < hi <= 1.0:
        raise ConfigError(f"need 0 <= low < high <= 1 (fractions of the supply force), got "
                          f"low={lo:g}, high={hi:.3g}" + (f" ({note})" if note else ""),
                          key="low", value=lo)
    for name, frac in (("high", hi), ("low", lo)):
        if frac * fs > lim:
            raise InputError(
                f"reference {name} end {frac:g} x supply {fs:.1f} N = {frac * fs:.1f} N is "
                f"beyond device '{dev.name}' force limit {lim:g} N (limits.max_force_N): "
                f"use {name} <= {lim / fs:.3f} (--{name})")
    return lo, hi, note


def run_tracking(freq_Hz: float = 1.0, low: float | None = None,
                 high: float | None = None, *,
                 controller: str = "pi", controller_params: dict[str, Any] | None = None,
                 backend: str = "sim", backend_config: dict[str, Any] | None = None,
                 device: str | None = None, duration_s: float | None = None,
                 settle_s: float = 2.0, realtime: bool = False,
                 rate_hz: float = 1000.0) -> TrackingResult:
    """Track ``low..high`` x supply force at ``freq_Hz`` (see the module doc; None ends:
    :func:`reference_range`).

    ``duration_s`` None = settling plus 4 periods (at least 4 s of analysis at low
    frequency). Safety limits come from the device.
    """
    dev = resolve_device(device)
    low, high, note = reference_range(dev, low, high)
    fs = supply_force_N(dev)
    cfg = dict(backend_config or {})
    if backend == "sim":
        cfg.setdefault("device", dev)
        cfg.setdefault("mechanics", "clamped")
    params = dict(controller_params or {})
    if "device" in controller_class(controller).parameter_names():
        params.setdefault("device", device)      # model-based gains for this device
    ctrl = load_controller(controller, **params)
    periods = max(4, math.ceil(4.0 * freq_Hz))
    if duration_s is None:
        duration_s = settle_s + periods / freq_Hz
    elif duration_s <= settle_s:
        settle_s = 0.25 * duration_s
    ref = SineReference(low * fs, high * fs, freq_Hz)
    b = open_backend(backend, cfg)
    try:
        limits = SafetyLimits.for_running(dev, rate_hz)
        loop = ControlLoop(b, ctrl, ref, supervisor=SafetySupervisor(limits),
            config=LoopConfig(rate_hz=rate_hz, lockstep=not realtime, stop_on_fault=True))
        res = loop.run(duration_s=duration_s)
    finally:
        b.close()
    if res.stopped_by == "signal":      # vented; the signal goes on (exit 130 / 128 + N)
        raise_for_signal(res.signum)
    d = res.log.data
    t = d[:, COL["start_s"]]
    # analyse whole periods after settling
    n_per = math.floor((t[-1] - settle_s) * freq_Hz) if len(t) else 0
    if n_per < 1 and res.fault is not None:   # it stopped on the fault, vented
        where = str(res.fault).removeprefix(f"{res.fault.cause}: ")
        err = SafetyFault(res.fault.cause, f"{where}; the run stopped on it (valves vented) "
                                           f"before a whole period to analyse")
        err.exit_code = 3
        raise err
    if n_per < 1:
        raise ConfigError(f"run too short to analyse a whole period at {freq_Hz} Hz",
                          key="duration", value=duration_s)
    t_end = t[-1]
    sel = t >= t_end - n_per / freq_Hz
    ratio, lag, rms = sine_metrics(t[sel], d[sel, COL["force_ref_N"]], d[sel, COL["force_N"]],
                                   freq_Hz)
    span = (high - low) * fs
    return TrackingResult(controller=controller, freq_Hz=freq_Hz, low_N=low * fs,
                          high_N=high * fs, amplitude_ratio=ratio,
                          gain_dB=20 * math.log10(ratio) if ratio > 0 else -math.inf,
                          phase_lag_deg=lag, rms_error_N=rms, rms_error_pct=100 * rms / span,
                          ticks=res.ticks, fault=str(res.fault) if res.fault else None,
                          low=low, high=high, note=note)
