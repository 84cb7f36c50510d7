"""Stability of the PI force loop (thesis Sec. 5.2.1) and its root locus.

Plant at a fixed rod position: ``G(s) = k / (s (tau s + 1))`` (valve lag ``tau`` - the
spool's, :mod:`exoapp.control.plant` - and the integration of the force rate; ``k`` in
N/(V s)). PI: ``C(s) = Kp + Ki/s``. Open loop
``L = k (Kp s + Ki) / (s^2 (tau s + 1))``: poles at 0, 0, -1/tau; zero at -Ki/Kp (erratum 5:
the zero is at -7.5 for the thesis' Ki/Kp = 7.5, not at +7.5).

Characteristic polynomial ``tau s^3 + s^2 + k Kp s + k Ki``. Routh-Hurwitz (third order):
all coefficients positive and ``1 * k Kp > tau * k Ki``, i.e. for ``k Kp > 0``::

    stable  <=>  0 < Ki/Kp < 1/tau

The condition does not depend on the loop gain: scaling Kp and Ki together never
destabilizes (infinite gain margin: the phase of L stays above -180 deg iff Kp/Ki > tau).
The margin reported is therefore the ratio's distance from the bound (absolute and
relative), the factor by which Ki alone could grow, the phase margin at the crossover for
the given ``k``, and the closed-loop poles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exoapp.errors import ConfigError

__all__ = ["StabilityReport", "analyze", "check_gains", "root_locus", "plot_root_locus",
           "DEFAULT_PLANT_GAIN_N_Vs", "DEFAULT_TAU_S"]

#: the thesis' plant time constant (s), the default without a device: its apparent pressure
#: step time, which is the chamber filling - a device's design lag is its spool's
#: (:attr:`exoapp.control.plant.PlantEstimate.design_tau_s`)
DEFAULT_TAU_S = 0.1
#: order-of-magnitude force-rate gain of the thesis cylinder at 6 bar (N/(V s)); only the
#: poles and the phase margin depend on it, not the stability verdict
DEFAULT_PLANT_GAIN_N_Vs = 1000.0


@dataclass(frozen=True)
class StabilityReport:
    kp: float
    ki: float
    tau_s: float
    plant_gain: float
    stable: bool
    ratio: float                    # Ki/Kp (1/s)
    bound: float                    # 1/tau (1/s)
    ratio_margin: float             # 1/tau - Ki/Kp (1/s); > 0 when stable
    relative_margin: float          # ratio_margin / (1/tau)
    ki_growth_factor: float         # Ki may be multiplied by this before instability
    gain_margin: float              # inf when stable (loop gain scaling never destabilizes)
    phase_margin_deg: float         # at the crossover for plant_gain
    crossover_rad_s: float
    poles: tuple[complex, ...]      # closed-loop poles
    open_loop_poles: tuple[float, ...]
    zero: float                     # -Ki/Kp
    reason: str

    def lines(self) -> list[str]:
        verdict = "STABLE" if self.stable else "UNSTABLE"
        out = [
            f"PI force loop: Kp = {self.kp:g} V/N, Ki = {self.ki:g} V/(N s), "
            f"tau = {self.tau_s:g} s, k = {self.plant_gain:g} N/(V s)",
            f"verdict: {verdict} ({self.reason})",
            f"Ki/Kp = {self.ratio:g} 1/s, bound 1/tau = {self.bound:g} 1/s, "
            f"margin {self.ratio_margin:+g} 1/s ({100 * self.relative_margin:+.1f}% of bound)",
            (f"Ki may grow x{self.ki_growth_factor:.3g} before instability"
             if self.ki_growth_factor >= 1 else
             f"Ki must fall to x{self.ki_growth_factor:.3g} of its value for stability")
            + "; gain margin "
            + ("inf" if math.isinf(self.gain_margin) else f"{self.gain_margin:.3g}"),
            f"phase margin {self.phase_margin_deg:.1f} deg at {self.crossover_rad_s:.3g} rad/s",
            "open-loop poles: " + ", ".join(f"{p:g}" for p in self.open_loop_poles)
            + f"; zero: {self.zero:g}",
            "closed-loop poles: " + ", ".join(_fmt_complex(p) for p in self.poles),
        ]
        return out


def _fmt_complex(z: complex) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z.real)):
        return f"{z.real:.4g}"
    return f"{z.real:.4g}{z.imag:+.4g}j"


def _finite(name: str, v: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"must be a finite number, got {v!r}", key=name, value=v)
    return float(v)


def closed_loop_poles(kp: float, ki: float, tau_s: float, k: float) -> tuple[complex, ...]:
    roots = np.roots([tau_s, 1.0, k * kp, k * ki])
    return tuple(sorted((complex(r) for r in roots), key=lambda z: (z.real, z.imag)))


def _phase_margin(kp: float, ki: float, tau_s: float, k: float) -> tuple[float, float]:
    """(phase margin deg, crossover rad/s) of L(jw) = k (Kp jw + Ki) / ((jw)^2 (tau jw + 1))."""
    def mag(w: float) -> float:
        return k * math.hypot(kp * w, ki) / (w * w * math.hypot(tau_s * w, 1.0))
    if k * kp <= 0 and k * ki <= 0:
        return math.nan, math.nan
    lo, hi = 1e-6, 1e9
    if mag(lo) < 1.0:
        return math.nan, math.nan
    for _ in range(200):  # |L| decreases monotonically in w for positive gains
        mid = math.sqrt(lo * hi)
        if mag(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    w = math.sqrt(lo * hi)
    phase = -180.0 - math.degrees(math.atan(tau_s * w)) + math.degrees(math.atan2(kp * w, ki))
    return 180.0 + phase, w


def analyze(kp: float, ki: float, tau_s: float = DEFAULT_TAU_S,
            plant_gain: float = DEFAULT_PLANT_GAIN_N_Vs) -> StabilityReport:
    """Stability verdict and margins of the PI loop (see the module doc)."""
    kp, ki = _finite("kp", kp), _finite("ki", ki)
    tau_s, plant_gain = _finite("tau", tau_s), _finite("k", plant_gain)
    if tau_s <= 0:
        raise ConfigError(f"must be > 0 s, got {tau_s!r}", key="tau", value=tau_s)
    if plant_gain <= 0:
        raise ConfigError(f"must be > 0, got {plant_gain!r}", key="k", value=plant_gain)
    bound = 1.0 / tau_s
    ratio = ki / kp if kp != 0 else math.inf
    if kp <= 0:
        stable, reason = False, "Kp must be > 0 (k Kp > 0)"
    elif ki <= 0:
        stable, reason = False, ("Ki must be > 0 (Ki = 0 leaves a double pole at 0)"
                                 if ki == 0 else "Ki must be > 0")
    elif ratio >= bound:
        stable, reason = False, f"Ki/Kp = {ratio:g} >= 1/tau = {bound:g}"
    else:
        stable, reason = True, f"0 < Ki/Kp = {ratio:g} < 1/tau = {bound:g}"
    margin = bound - ratio
    growth = (bound / ratio) if (kp > 0 and ki > 0) else math.nan
    pm, wc = _phase_margin(kp, ki, tau_s, plant_gain) if kp > 0 and ki >= 0 else (math.nan,
                                                                                 math.nan)
    return StabilityReport(
        kp=kp, ki=ki, tau_s=tau_s, plant_gain=plant_gain, stable=stable, ratio=ratio,
        bound=bound, ratio_margin=margin, relative_margin=margin / bound,
        ki_growth_factor=growth, gain_margin=math.inf if stable else 0.0,
        phase_margin_deg=pm, crossover_rad_s=wc,
        poles=closed_loop_poles(kp, ki, tau_s, plant_gain),
        open_loop_poles=(0.0, 0.0, -bound), zero=-ratio if math.isfinite(ratio) else math.nan,
        reason=reason)


def check_gains(kp: float, ki: float, tau_s: float = DEFAULT_TAU_S,
                plant_gain: float = DEFAULT_PLANT_GAIN_N_Vs) -> StabilityReport:
    """Refuse unstable gains: raise :class:`ConfigError` naming the gains, else return the
    report."""
    rep = analyze(kp, ki, tau_s, plant_gain)
    if not rep.stable:
        bad_kp = not kp > 0
        raise ConfigError(f"unstable PI gains Kp={kp!r}, Ki={ki!r} (tau={tau_s!r} s): "
                          f"{rep.reason}; need 0 < Ki/Kp < 1/tau",
                          key="kp" if bad_kp else "ki", value=kp if bad_kp else ki)
    return rep


def root_locus(kp: float, ki: float, tau_s: float = DEFAULT_TAU_S,
               gains: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop roots for loop gains K = k Kp' along the ray with fixed Ki/Kp.

    Returns (gains (n,), roots (n, 3) complex, each row sorted by real part).
    """
    ratio = ki / kp
    if gains is None:
        gains = np.concatenate([[0.0], np.logspace(-3, 4, 600)])
    rows = []
    for g in gains:
        r = np.roots([tau_s, 1.0, g, g * ratio]) if g > 0 else np.array([0, 0, -1 / tau_s])
        rows.append(np.sort_complex(r.astype(complex)))
    return np.asarray(gains), np.asarray(rows)


def plot_root_locus(report: StabilityReport, path: str) -> None:
    """Draw the root locus with matplotlib's Agg backend to ``path`` (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gains, roots = root_locus(report.kp, report.ki, report.tau_s)
    fig, ax = plt.subplots(figsize=(6, 5))
    for j in range(roots.shape[1]):
        ax.plot(roots[:, j].real, roots[:, j].imag, ".", ms=2, color=f"C{j}")
    ax.plot([0, 0, -report.bound], [0, 0, 0], "kx", ms=10, label="open-loop poles")
    if math.isfinite(report.zero):
        ax.plot([report.zero], [0], "ko", mfc="none", ms=10, label=f"zero {report.zero:g}")
    cl = np.array(report.poles)
    ax.plot(cl.real, cl.imag, "r*", ms=12, label="closed loop (k Kp)")
    ax.axvline(0, color="grey", lw=0.8)
    ax.axhline(0, color="grey", lw=0.8)
    span = 3 * report.bound
    ax.set_xlim(-1.5 * span, 0.5 * span)
    ax.set_ylim(-span, span)
    ax.set_xlabel("Re (1/s)")
    ax.set_ylabel("Im (rad/s)")
    ax.set_title(f"Root locus, Ki/Kp = {report.ratio:g}, tau = {report.tau_s:g} s: "
                 f"{'stable' if report.stable else 'UNSTABLE'}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
