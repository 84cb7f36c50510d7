"""Calibration routines run through the bus (any backend) and the control loop (so the
safety supervisor guards them): stiction, viscous coefficient, valve time constant.

* :func:`calibrate_stiction` (Sec. 5.4): a slow saw-tooth ramp of the *piston* force
  (from the pressures, ``Pa Aa - Pb Ab - Patm Arod``; a free rod's load cell carries no
  load) alternately pushing and pulling, each tooth ending when the rod moves. The force at
  motion onset is the breakaway force in that direction; their mean magnitude is the
  stiction, half their sum a constant external load (e.g. gravity of an attached leg).
  Needs a rod that can move (sim: ``mechanics = "free_rod"``).
* :func:`calibrate_viscous` (Fig. 10): position control along triangle waves at several
  speeds; in the constant-velocity middle of each stroke the piston force balances
  friction; a linear fit of force versus (measured) velocity gives ``C_v`` (slope) and R^2.
* :func:`calibrate_valve` (Fig. 4, Eq. 11): with the rod held (clamped or at a stop) and
  both chambers vented, one valve (default B) steps to each voltage;
  ``P(t) = P0 + dP (1 - exp(-t/tau))`` is fitted to that chamber's pressure: ``tau`` per
  voltage and R^2.

Results are frozen dataclasses; :func:`write_calibration`
(:mod:`exoapp.control.calibration_file`, re-exported here) merges them into a device
calibration TOML file (``[stiction]``, ``[viscous]``, ``[valve]``) with the date, the device
and the fit quality.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from exoapp.control.controller import Controller, ControllerInput
from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.plant import plant_estimate, resolve_device
from exoapp.control.record import COL
from exoapp.control.calibration_file import write_calibration
from exoapp.control.reference import ConstantReference
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.errors import ConfigError, ExoError
from exoapp.io.bus import Backend
from exoapp.io.channels import Command
from plugins.pi import PIState

__all__ = ["StictionResult", "ViscousResult", "ValveResult", "calibrate_stiction",
           "calibrate_viscous", "calibrate_valve", "write_calibration", "CalibrationError"]

#: rod velocity filter of the calibration loops (s)
CALIBRATION_VELOCITY_FILTER_S = 0.05


class CalibrationError(ExoError):
    """A calibration run that did not produce a usable result."""


class CalibrationInterrupted(CalibrationError):
    """SIGINT/SIGTERM/SIGHUP stopped a calibration run (its loop vented on the way out)."""


@dataclass(frozen=True)
class StictionResult:
    stiction_N: float
    push_breakaway_N: float
    pull_breakaway_N: float
    external_load_N: float
    spread_N: float
    teeth: int


@dataclass(frozen=True)
class ViscousResult:
    viscous_N_s_m: float
    intercept_N: float
    r2: float
    points: int
    speeds_m_s: tuple[float, ...]


@dataclass(frozen=True)
class ValveResult:
    tau_s: float                      # at the largest voltage (the thesis' 10 V curve)
    r2: float
    voltages_V: tuple[float, ...]
    taus_s: tuple[float, ...]
    r2s: tuple[float, ...]


class _PistonForceLoop:
    """PI on the piston force computed from the pressures (two-valve split)."""

    def __init__(self, device, crossover_rad_s: float = 30.0) -> None:
        c = device.cylinder
        self.aa, self.ab, self.ar = c.area_a_m2, c.area_b_m2, c.area_rod_m2
        self.patm = device.supply.atmosphere_Pa
        k = plant_estimate(device).gain_N_Vs
        self.kp = crossover_rad_s / k
        self.ki = 7.5 * self.kp
        self.state = PIState()

    def force(self, inp: ControllerInput) -> float:
        return inp.pressure_a_Pa * self.aa - inp.pressure_b_Pa * self.ab - self.patm * self.ar

    def command(self, ref_N: float, inp: ControllerInput, source: str) -> Command:
        u = self.state.update(ref_N - self.force(inp), inp.dt_s, self.kp, self.ki, 5.0)
        return Command.from_effort(u, source=source)


class _AbortWatch:
    """Tick hook: the reference unchanged, and an external stop request (``abort()``
    returns its reason) latches an ``external`` fault: the safe command, the end. Each
    tick goes to ``on_tick(t, sample, output, timing, fault)`` (a session's recording)."""

    finished = False

    def __init__(self, supervisor: SafetySupervisor, abort: Callable[[], str | None] | None,
                 on_tick=None) -> None:
        self.sup, self.abort, self.on_tick = supervisor, abort, on_tick

    def before(self, t, s, v):
        why = self.abort() if self.abort is not None else None
        if why and not self.sup.latched:
            self.sup.trip("external", str(why), s.t_s, s.seq, loop_t_s=t)
        return 0.0, 0.0, None

    def after(self, t, s, cmd, out, timing, fault) -> None:
        if self.on_tick is not None:
            self.on_tick(t, s, out, timing, fault)


def _run(backend: Backend, controller: Controller, duration_s: float, device,
         realtime: bool, stop=None, abort: Callable[[], str | None] | None = None,
         durations: list[float] | None = None, on_tick=None,
         **limits_overrides) -> np.ndarray:
    cfg = LoopConfig(lockstep=not realtime, stop_on_fault=True,
                     velocity_filter_s=CALIBRATION_VELOCITY_FILTER_S)
    limits = SafetyLimits.for_running(device, cfg.rate_hz, max_rod_velocity_m_s=None,
                                      **limits_overrides)
    sup = SafetySupervisor(limits, time_base="calibration")
    # the sweeps' position loop damps on the rod velocity: filtered over several periods
    # of a 120 Hz tracker (a 10 ms filter passes its quantized steps into the force)
    loop = ControlLoop(backend, controller, ConstantReference(0.0), supervisor=sup,
                       config=cfg, hook=_AbortWatch(sup, abort, on_tick)
                       if abort is not None or on_tick is not None else None)
    if stop is not None:
        controller.loop = loop
    res = loop.run(duration_s=duration_s)
    if durations is not None:            # the loop time the test took (a caller's clock)
        durations.append(res.duration_s)
    if res.fault is not None:
        if res.stopped_by == "signal":
            err = CalibrationInterrupted(f"calibration interrupted: {res.fault}")
            err.signum = res.signum      # the CLI's exit 130 / 128 + N
            raise err
        err = CalibrationError(f"calibration stopped by a safety fault: {res.fault}")
        err.fault = res.fault            # for a session's record of its faults
        raise err
    return res.log.data


# ---------------------------------------------------------------------------- stiction
class _SawTooth(Controller):
    name = "calibration.stiction"

    class Params:
        pass

    def __init__(self, device, rate_N_s: float, max_N: float, rest_s: float,
                 threshold_m: float, teeth: int) -> None:
        self.pf = _PistonForceLoop(device)
        self.rate, self.max_N, self.rest_s = rate_N_s, max_N, rest_s
        self.threshold, self.teeth = threshold_m, teeth
        # (tooth direction, the tooth's (t, x, piston force) samples, its start position):
        # the onset force is fitted after the run, never inside a tick (budget)
        self.events: list[tuple[float, list, float]] = []
        self.loop = None
        super().__init__(params=object())

    def _reset(self) -> None:
        self.sign, self.phase, self.t0, self.x0 = 1.0, "rest", 0.0, math.nan
        self.hist: list[tuple[float, float, float]] = []   # (t, x, piston force)

    def _step(self, inp: ControllerInput) -> Command:
        t = inp.t_s
        if self.phase == "rest":
            ref = 0.0
            if t - self.t0 >= self.rest_s:
                self.phase, self.t0, self.x0, self.hist = "ramp", t, inp.rod_position_m, []
        else:
            ref = self.sign * min(self.rate * (t - self.t0), self.max_N)
            f = self.pf.force(inp)
            x = inp.rod_position_m
            self.hist.append((t, x, f))
            if abs(x - self.x0) > self.threshold:
                self.events.append((self.sign, self.hist, self.x0))
                self.sign, self.phase, self.t0 = -self.sign, "rest", t
                if len(self.events) >= self.teeth and self.loop is not None:
                    self.loop.stop()
            elif self.rate * (t - self.t0) > self.max_N + 2 * self.rest_s * self.rate:
                raise CalibrationError(f"rod did not move up to {self.max_N:.0f} N")
        return self.pf.command(ref, inp, self.name)

    def onset_force(self, hist: list, x0: float) -> float:
        """Piston force at motion onset: the onset is the last sample still within half the
        threshold of the start; the (noisy) measured force is a line in time during the
        ramp, so it is fitted over the ramp up to the onset and evaluated there."""
        h = np.array(hist)
        near = np.flatnonzero(np.abs(h[:, 1] - x0) <= 0.5 * self.threshold)
        i_on = int(near[-1]) if len(near) else len(h) - 1
        t_on = h[i_on, 0]
        sel = (h[:, 0] <= t_on) & (h[:, 0] >= t_on - 1.0) & \
              (np.abs(h[:, 2]) < self.max_N * 0.999)
        if sel.sum() < 10:
            return float(h[i_on, 2])
        a, b = np.polyfit(h[sel, 0], h[sel, 2], 1)
        return float(a * t_on + b)


def calibrate_stiction(backend: Backend, device=None, *, rate_N_s: float | None = None,
                       teeth: int = 6, threshold_m: float = 0.002, rest_s: float = 0.5,
                       max_N: float | None = None, realtime: bool = False,
                       abort: Callable[[], str | None] | None = None,
                       durations: list[float] | None = None,
                       on_tick=None, **limits_overrides) -> StictionResult:
    """Saw-tooth breakaway test (module doc). ``rate_N_s`` default: 2% of the supply force
    per second; ``max_N`` default 30% of it. ``abort()``, asked every tick, returns a
    reason to stop (an operator's emergency stop): the test ends vented with a
    :class:`CalibrationError`. ``durations``, a list, gets the test's loop time (s)
    appended, also when it stops on a fault. ``on_tick(t, sample, output, timing, fault)``
    sees every tick (a session records them). ``limits_overrides`` go to the supervisor's
    :meth:`SafetyLimits.for_running` (a session's protocol limits: ``stale_s``,
    ``force_mismatch_N``, ...)."""
    dev = resolve_device(device)
    fs = dev.max_push_force_N()
    rate = rate_N_s or 0.02 * fs
    fmax = max_N or 0.3 * fs
    ctrl = _SawTooth(dev, rate, fmax, rest_s, threshold_m, teeth)
    per_tooth = fmax / rate + rest_s
    _run(backend, ctrl, teeth * per_tooth * 1.5 + 1.0, dev, realtime, stop=True, abort=abort,
         durations=durations, on_tick=on_tick, **limits_overrides)
    # classify by the tooth's direction, not the force's sign: with an external load (a
    # leg on the rod) a pull tooth can break away at a positive piston force
    ev = np.array([ctrl.onset_force(hist, x0) for _, hist, x0 in ctrl.events])
    dirs = np.array([d for d, _, _ in ctrl.events])
    push, pull = ev[dirs > 0], ev[dirs < 0]
    if len(push) == 0 or len(pull) == 0:
        raise CalibrationError(f"no breakaway seen in both directions ({len(ev)} events)")
    fp, fn = float(np.mean(push)), float(np.mean(pull))
    mags = np.concatenate([push - 0.5 * (fp + fn), -(pull - 0.5 * (fp + fn))])
    return StictionResult(stiction_N=0.5 * (fp - fn), push_breakaway_N=fp,
                          pull_breakaway_N=fn, external_load_N=0.5 * (fp + fn),
                          spread_N=float(np.std(mags)), teeth=len(ev))


# ---------------------------------------------------------------------------- viscous
class _Triangle(Controller):
    name = "calibration.viscous"

    class Params:
        pass

    def __init__(self, device, centre_m: float, amplitude_m: float, speeds, cycles: int,
                 kx_N_m: float, kv_N_s_m: float) -> None:
        self.pf = _PistonForceLoop(device)
        self.centre, self.amp, self.cycles = centre_m, amplitude_m, cycles
        self.kx, self.kv = kx_N_m, kv_N_s_m
        self.schedule = []               # (t_start, t_end, speed)
        t = 0.5
        for v in speeds:
            dur = cycles * 4 * amplitude_m / v
            self.schedule.append((t, t + dur, v))
            t += dur + 0.5
        self.total_s = t
        super().__init__(params=object())

    def reference(self, t: float) -> tuple[float, float]:
        for t0, t1, v in self.schedule:
            if t0 <= t < t1:
                period = 4 * self.amp / v
                ph = ((t - t0) / period) % 1.0   # 0..1: up from centre, down, back
                if ph < 0.25:
                    return self.centre + self.amp * 4 * ph, v
                if ph < 0.75:
                    return self.centre + self.amp * (2 - 4 * ph), -v
                return self.centre + self.amp * (4 * ph - 4), v
        return self.centre, 0.0

    def _step(self, inp: ControllerInput) -> Command:
        x_ref, v_ref = self.reference(inp.t_s)
        f_ref = self.kx * (x_ref - inp.rod_position_m) + self.kv * (v_ref - inp.rod_velocity_m_s)
        return self.pf.command(f_ref, inp, self.name)


def _segments(ctrl: _Triangle) -> list[tuple[float, float, float]]:
    """Constant-velocity parts of the strokes, past the stick/catch-up after each reversal:
    (t_from, t_to, reference speed). Per cycle (q = amplitude / speed): up [0, q], down
    [q, 3q], up [3q, 4q] (continuing into the next cycle)."""
    out = []
    for t0, _t1, v in ctrl.schedule:
        q = ctrl.amp / v
        for c in range(ctrl.cycles):
            base = t0 + c * 4 * q
            out.append((base + 1.5 * q, base + 2.8 * q, -v))
            out.append((base + 3.5 * q, base + 3.95 * q, v))
    return out


def calibrate_viscous(backend: Backend, device=None, *, speeds_m_s=(0.02, 0.04, 0.08, 0.12),
                      amplitude_m: float | None = None, cycles: int = 2,
                      kx_N_m: float | None = None, kv_N_s_m: float | None = None,
                      realtime: bool = False) -> ViscousResult:
    """Triangle-wave position sweeps and a linear fit of force versus velocity (module
    doc). Position gains default from the device file's friction (the prior ``C_v0``):
    ``kx = 15 C_v0`` (N/m), ``kv = 3 C_v0`` (N s/m)."""
    dev = resolve_device(device)
    stroke = dev.cylinder.stroke_m
    amp = amplitude_m or 0.25 * stroke
    cv_guess = getattr(dev.friction, "viscous_N_s_m", 0.0) or 100.0
    kx = kx_N_m or 15.0 * cv_guess
    kv = kv_N_s_m or 3.0 * cv_guess
    ctrl = _Triangle(dev, 0.5 * stroke, amp, tuple(speeds_m_s), cycles, kx, kv)
    d = _run(backend, ctrl, ctrl.total_s, dev, realtime)
    c = dev.cylinder
    t = d[:, COL["t_sample_s"]]
    x = d[:, COL["rod_position_m"]]
    f = (d[:, COL["pressure_a_Pa"]] * c.area_a_m2 - d[:, COL["pressure_b_Pa"]] * c.area_b_m2
         - dev.supply.atmosphere_Pa * c.area_rod_m2)
    vel, force = [], []
    for ta, tb, v_ref in _segments(ctrl):
        sel = (t >= ta) & (t < tb)
        if sel.sum() < 20:
            continue
        slope = np.polyfit(t[sel], x[sel], 1)[0]
        if abs(slope - v_ref) > 0.15 * abs(v_ref):
            continue                # not yet a clean constant-velocity stroke (catch-up)
        vel.append(slope)
        force.append(float(np.mean(f[sel])))
    if len(vel) < 4:
        raise CalibrationError(f"only {len(vel)} usable constant-velocity strokes")
    v, fz = np.array(vel), np.array(force)
    cv, b = np.polyfit(v, fz, 1)
    resid = fz - (cv * v + b)
    r2 = 1.0 - float(np.sum(resid ** 2)) / float(np.sum((fz - fz.mean()) ** 2))
    return ViscousResult(viscous_N_s_m=float(cv), intercept_N=float(b), r2=r2,
                         points=len(v), speeds_m_s=tuple(float(s) for s in speeds_m_s))


# ---------------------------------------------------------------------------- valve
class _Steps(Controller):
    name = "calibration.valve"

    class Params:
        pass

    def __init__(self, voltages, vent_s: float, hold_s: float, chamber: str) -> None:
        self.voltages, self.vent_s, self.hold_s = tuple(voltages), vent_s, hold_s
        self.chamber = chamber
        self.period = vent_s + hold_s
        super().__init__(params=object())

    def _step(self, inp: ControllerInput) -> Command:
        i = int(inp.t_s // self.period)
        if i >= len(self.voltages) or (inp.t_s - i * self.period) < self.vent_s:
            return Command(0.0, 0.0, source=self.name)
        v = self.voltages[i]
        return Command(v, 0.0, self.name) if self.chamber == "a" else Command(0.0, v, self.name)


def _fit_step(t: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    from scipy.optimize import curve_fit

    p0, dp0 = float(p[0]), float(p[-1] - p[0])

    def model(tt, dp, tau):
        return p0 + dp * (1.0 - np.exp(-tt / tau))
    try:
        (dp, tau), _ = curve_fit(model, t, p, p0=(dp0, max(0.01, t[-1] / 5)),
                                 bounds=([0.0, 1e-4], [np.inf, 100.0]))
    except (RuntimeError, ValueError) as e:
        raise CalibrationError(f"valve step fit failed: {e}") from e
    resid = p - model(t, dp, tau)
    r2 = 1.0 - float(np.sum(resid ** 2)) / float(np.sum((p - p.mean()) ** 2))
    return float(tau), float(dp), r2


def calibrate_valve(backend: Backend, device=None, *, voltages=(7.0, 8.5, 10.0),
                    vent_s: float = 1.0, hold_s: float = 1.5, chamber: str = "b",
                    realtime: bool = False) -> ValveResult:
    """Pressure step into one chamber at each voltage, the other vented (module doc); the
    rod must be held. Default chamber B (rod side): its full pull stays below a device's
    force limit, where a full push of A may not."""
    if chamber not in ("a", "b"):
        raise ConfigError(f"must be 'a' or 'b', got {chamber!r}", key="chamber", value=chamber)
    dev = resolve_device(device)
    ctrl = _Steps(voltages, vent_s, hold_s, chamber)
    # the rod held: a clamp between the cylinder and the load cell takes the chambers'
    # force, so the load cell may read nothing of it (no force_mismatch check here)
    d = _run(backend, ctrl, len(ctrl.voltages) * ctrl.period, dev, realtime,
             force_mismatch_s=0.0)
    t = d[:, COL["t_sample_s"]]
    tl = d[:, COL["deadline_s"]]
    p = d[:, COL[f"pressure_{chamber}_Pa"]]
    taus, r2s = [], []
    for i, _v in enumerate(ctrl.voltages):
        t_step = i * ctrl.period + vent_s
        sel = (tl >= t_step) & (tl < t_step + hold_s)
        # time from the first tick that wrote the step (sample time base)
        taus_i, _, r2 = _fit_step(t[sel] - t[sel][0], p[sel])
        taus.append(taus_i)
        r2s.append(r2)
    return ValveResult(tau_s=taus[-1], r2=r2s[-1], voltages_V=tuple(ctrl.voltages),
                       taus_s=tuple(taus), r2s=tuple(r2s))
