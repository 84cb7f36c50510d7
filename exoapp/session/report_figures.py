"""The report's PNG figures (matplotlib, Agg): see :mod:`exoapp.session.report`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from exoapp.session.extract import SetData
from exoapp.session.report_md import fmt as _fmt

__all__ = ["figures"]


def figures(sets: list[SetData], res: dict, fdir: Path, suffix: str, root: Path):
    if not sets:
        return []
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fdir.mkdir(parents=True, exist_ok=True)
    stats = {e["index"]: e for e in res["sets"]}    # of one protocol: numbers unique
    written = []

    def save(fig, name):
        p = fdir / f"{name}{suffix}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(str(p.relative_to(root)))

    n = len(sets)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    for kind in ("force", "emg"):
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False,
                                 sharex=True)
        for ax, d, st in zip(axes.flat, sets, res["sets"]):
            c = st["curve"]
            x = np.asarray(c["angle_rad"], float) + math.pi / 2
            if kind == "force":
                ax.plot(d.angle + math.pi / 2, d.achieved, ".", ms=1, alpha=0.15,
                        color="tab:blue")
                _band(ax, x, c["achieved_mean_N"], c["achieved_sd_N"], "tab:blue",
                      f"achieved ({d.achieved_source})")
                ax.plot(x, _arr(c["desired_N"]), "k--", lw=1.5, label="desired")
                ax.set_ylabel("target muscle force (N)")
            else:
                _band(ax, x, c["emg_mean"], c["emg_sd"], "tab:red", "EMG (mean ± SD)")
                ax.set_ylabel("EMG (normalized to MVC)")
            ax.set_title(_set_title(st), fontsize=9)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        for ax in axes[-1]:
            ax.set_xlabel("knee angle + pi/2 (rad): 0 = bent 90°, as thesis Fig. 31")
        axes.flat[0].legend(fontsize=7)
        fig.tight_layout()
        save(fig, "force_by_set" if kind == "force" else "emg_by_angle")

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    idx = [e["index"] for e in res["sets"]]
    lab = [str(i) for i in idx]
    a1.bar(lab, _arr([e["emg_mean"] for e in res["sets"]]), color="tab:red", alpha=0.7,
           yerr=_arr([e["emg_sd"] for e in res["sets"]]), ecolor="black", capsize=4)
    a1.set_ylabel("EMG (normalized to MVC)")
    a2.bar(lab, _arr([e["force_achieved_mean_N"] for e in res["sets"]]), alpha=0.7,
           yerr=_arr([e["force_achieved_sd_N"] for e in res["sets"]]), ecolor="black",
           capsize=4, label="achieved")
    a2.plot(lab, _arr([e["force_desired_mean_N"] for e in res["sets"]]), "k_", ms=20,
            mew=2, label="desired mean")
    a2.set_ylabel("target muscle force (N)")
    a2.legend(fontsize=7)
    for a in (a1, a2):
        a.set_xlabel("set")
        a.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save(fig, "emg_by_set")

    for k, di in enumerate(res["direct_indirect"]):
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
        a1.bar(["EMG\ndirect", "EMG\nindirect"],
               _arr([di["emg_sd_direct"], di["emg_sd_indirect"]]), color="tab:red")
        a1b = a1.twinx()
        a1b.bar(["force\ndirect", "force\nindirect"],
                _arr([di["force_sd_direct_N"], di["force_sd_indirect_N"]]))
        a1.set_ylabel("EMG SD")
        a1b.set_ylabel("force SD (N)")
        a1.set_title(f"profile {di['profile']}: spread ratio direct/indirect "
                     f"force {_fmt(di['force_spread_ratio'])}, "
                     f"EMG {_fmt(di['emg_spread_ratio'])}", fontsize=8)
        for mode, color in (("direct", "tab:green"), ("indirect", "tab:purple")):
            for i in di[f"{mode}_sets"]:
                c = stats[i]["curve"]
                x = np.asarray(c["angle_rad"], float) + math.pi / 2
                _band(a2, x, c["achieved_mean_N"], c["achieved_sd_N"], color,
                      f"{mode} (set {i})")
        a2.set_xlabel("knee angle + pi/2 (rad): 0 = bent 90°, as thesis Fig. 31")
        a2.set_ylabel("target muscle force (N)")
        a2.legend(fontsize=7)
        a2.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "direct_indirect" + (f"_{k + 1}" if k else ""))
    return written


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], float)


def _band(ax, x, mean, sd, color, label):
    m, s = _arr(mean), _arr(sd)
    ax.plot(x, m, "-", color=color, lw=1.8, label=label)
    s = np.nan_to_num(s)
    ax.fill_between(x, m - s, m + s, color=color, alpha=0.2)


def _set_title(e: dict) -> str:
    prof = f" {e['profile']}" if e.get("profile") else ""
    return f"set {e['index']}{prof} ({e['mode']}), RMS error {_fmt(e['rms_error_pct'])}%"
