"""Bench calibrations for the console, each in a process of its own (no textual).

The routines of :mod:`exoapp.control.calibration` run a control loop; like the session they
must not share a GIL with the UI, and an emergency stop must be able to end them at once:
:meth:`CalibrationJob.cancel` sends SIGTERM, on which the loop writes the safe command
(both chambers vented) on its way out (docs/realtime.md, "Safety on the way out").

Backends: ``sim`` opens its own simulator with the rod free (stiction, viscous) or clamped
(valve step); other backends are opened with ``backend_options`` as given (the rig must be
set up as the routine needs: rod free, or held).
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import time
from typing import Any

__all__ = ["KINDS", "SHORT", "CalibrationJob", "run_calibration", "fit_curves"]

#: kind -> (label, sim mechanics)
KINDS = {
    "stiction": ("stiction (saw-tooth breakaway)", "free_rod"),
    "viscous": ("viscous C_v (triangle sweeps)", "free_rod"),
    "valve": ("valve tau (pressure steps)", "clamped"),
}
#: short button labels
SHORT = {"stiction": "stiction", "viscous": "viscous C_v", "valve": "valve tau"}


def run_calibration(kind: str, device: str | None = None, backend: str = "sim",
                    options: dict | None = None, seed: int = 0) -> dict[str, Any]:
    """Run one routine in this process; ``{"kind", "result" (dict), "elapsed_s"}``."""
    from exoapp.control import calibration as cal
    from exoapp.io.registry import open_backend

    if kind not in KINDS:
        raise ValueError(f"unknown calibration {kind!r} (known: {', '.join(KINDS)})")
    cfg = dict(options or {})
    if backend == "sim":
        cfg.setdefault("mechanics", KINDS[kind][1])
        cfg.setdefault("seed", seed)
        if device:
            cfg.setdefault("device", device)
    fn = {"stiction": cal.calibrate_stiction, "viscous": cal.calibrate_viscous,
          "valve": cal.calibrate_valve}[kind]
    t0 = time.perf_counter()
    b = open_backend(backend, cfg)
    try:
        res = fn(b, device)
    finally:
        b.close()
    return {"kind": kind, "result": dataclasses.asdict(res),
            "elapsed_s": time.perf_counter() - t0}


def _child(kind, device, backend, options, seed, conn) -> None:
    import warnings

    warnings.simplefilter("ignore")
    try:
        out = run_calibration(kind, device, backend, options, seed)
    except Exception as e:  # shown on the calibration screen as one line
        out = {"kind": kind, "error": f"{type(e).__name__}: {e}"}
    try:
        conn.send(out)
    except Exception:
        pass


def _stopped(kind: str) -> dict:
    return {"kind": kind, "error": "stopped by the operator (valves vented)"}


class CalibrationJob:
    """One calibration routine in a spawned child; poll :meth:`result`."""

    def __init__(self, kind: str, device: str | None = None, backend: str = "sim",
                 options: dict | None = None, seed: int = 0) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown calibration {kind!r}")
        self.kind = kind
        ctx = mp.get_context("spawn")
        self._parent, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, name=f"exoapp-calibrate-{kind}", daemon=True,
                                 args=(kind, device, backend, dict(options or {}), seed,
                                       child))
        self._result: dict | None = None
        self._cancelled = False

    def start(self) -> "CalibrationJob":
        self._proc.start()
        return self

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    def result(self, timeout: float = 0.0) -> dict | None:
        """The outcome once the child has sent it (``error`` key on failure)."""
        if self._result is None and self._parent.poll(timeout):
            try:
                self._result = self._parent.recv()
            except EOFError:
                self._result = _stopped(self.kind) if self._cancelled else {
                    "kind": self.kind, "error": "calibration process ended without a result"}
        if self._result is None and not self._proc.is_alive() and self._proc.exitcode \
                is not None and not self._parent.poll(0):
            self._result = {"kind": self.kind, "error": f"calibration process exited "
                            f"({self._proc.exitcode})"}
        return self._result

    def cancel(self) -> None:
        """E-stop / abort: SIGTERM (the loop vents on its way out). Never waits: call
        :meth:`reap` from a worker to make sure the process is gone."""
        # the result first: a poll between the SIGTERM and it read the child's end as
        # "calibration process ended without a result" (an e-stop not said as one)
        self._cancelled = True
        if self._result is None:
            self._result = _stopped(self.kind)
        if self._proc.is_alive():
            self._proc.terminate()

    def reap(self, timeout: float = 2.0) -> None:
        """Wait for the process to end (kill it after ``timeout``); blocking."""
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)


def fit_curves(kind: str, result: dict, n: int = 120) -> tuple[list, list[str], dict]:
    """Curves that show a fit: ``([(x, y), ...], [label, ...], axes)`` for the chart.

    stiction: the breakaway forces of push and pull as levels over the teeth; viscous: the
    fitted line ``F = C_v v + b`` over the measured speeds (both directions); valve: the
    fitted step responses ``1 - exp(-t / tau)`` per voltage (normalized pressure)."""
    import numpy as np

    if kind == "stiction":
        x = np.array([0.0, 1.0])
        return ([(x, np.full(2, result["push_breakaway_N"])),
                 (x, np.full(2, result["pull_breakaway_N"])),
                 (x, np.full(2, result["external_load_N"]))],
                ["push breakaway", "pull breakaway", "external load"],
                {"x": "tooth", "y": "piston force (N)"})
    if kind == "viscous":
        vmax = max(result.get("speeds_m_s") or [0.1])
        v = np.linspace(-vmax, vmax, n)
        return ([(v, result["viscous_N_s_m"] * v + result["intercept_N"])],
                [f"F = {result['viscous_N_s_m']:.0f} v {result['intercept_N']:+.1f}"],
                {"x": "rod velocity (m/s)", "y": "friction force (N)"})
    taus = result.get("taus_s") or [result["tau_s"]]
    volts = result.get("voltages_V") or [math.nan] * len(taus)
    t = np.linspace(0.0, 5 * max(taus), n)
    return ([(t, 1.0 - np.exp(-t / tau)) for tau in taus],
            [f"{v:g} V: tau {tau * 1e3:.0f} ms" for v, tau in zip(volts, taus)],
            {"x": "time (s)", "y": "pressure step (normalized)"})


def summary_lines(kind: str, result: dict) -> list[str]:
    """The fitted numbers of one routine, for the screen (short lines: 80 columns)."""
    r = result
    if kind == "stiction":
        return [f"stiction {r['stiction_N']:.1f} N",
                f"push/pull {r['push_breakaway_N']:+.0f}/{r['pull_breakaway_N']:+.0f} N",
                f"ext load {r['external_load_N']:+.2f} N",
                f"SD {r['spread_N']:.2f} N, {r['teeth']} teeth"]
    if kind == "viscous":
        sp = r["speeds_m_s"]
        return [f"C_v {r['viscous_N_s_m']:.1f} N s/m",
                f"offset {r['intercept_N']:+.2f} N",
                f"R^2 {r['r2']:.4f}, {r['points']} pts",
                f"v {min(sp):g}..{max(sp):g} m/s"]
    return [f"{v:4.1f}V {tau * 1e3:5.1f}ms R2 {r2:.2f}"
            for v, tau, r2 in zip(r["voltages_V"], r["taus_s"], r["r2s"])]


def result_objects(results: dict[str, dict]) -> dict:
    """The routines' result dataclasses again (for write_calibration)."""
    from exoapp.control import calibration as cal

    cls = {"stiction": cal.StictionResult, "viscous": cal.ViscousResult,
           "valve": cal.ValveResult}
    return {k: cls[k](**{f: tuple(v) if isinstance(v, list) else v for f, v in d.items()})
            for k, d in results.items() if k in cls}
