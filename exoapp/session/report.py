"""``exoapp report``: figures and a summary of one session or a batch (thesis Ch. 9).

Input: one session directory, or a directory of session directories (a batch: one
session per (virtual) subject, each with all the sets). Output directory (default
``<input>/report``):

- ``report.md``: per set the mean and SD of the achieved target-muscle force and of the
  normalized EMG, the RMS force error (N and % of the mean desired force), the one-tailed
  t-tests between sets and the direct-vs-indirect spread; per session and, for a batch,
  pooled over all sessions ("all subjects", Fig. 30).
- ``summary.json``: the same numbers, machine-readable: ``{"format": "exoapp-report",
  "version": 1, "sessions": [{"name", "directory", "complete", "problems", "target_muscle",
  "perturbed", "sets", "ttests", "direct_indirect"}], "combined": {...same keys...},
  "figures": [...]}``;
  ``combined`` equals the only session's numbers for a single session. Keys of a set,
  t-test and direct/indirect entry: see :mod:`exoapp.session.analysis`. ``perturbation``
  (None unless a virtual subject's true model was perturbed): nominal vs perturbed
  sessions' errors and spread, :mod:`exoapp.session.perturbation`; report.md then has a
  "Model perturbations" section.
- PNG figures (matplotlib, Agg), per session (in ``<out>/<session>/`` for a batch) and
  pooled (``*_all.png``, batch only):
  ``force_by_set``: desired vs achieved target force over the knee angle, one panel a set;
  ``emg_by_angle``: normalized EMG over the range of motion per set (Fig. 31);
  ``emg_by_set``: mean EMG and achieved force per set, SD error bars (Fig. 27-30);
  ``direct_indirect``: spread of EMG and force, and force over angle, direct vs indirect
  (Fig. 33-34), when a profile was run in both modes.
  Knee angles are plotted as in the thesis: 0 rad = knee bent 90 degrees (knee + pi/2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from exoapp.errors import InputError
from exoapp.session import perturbation
from exoapp.session.analysis import SetData, analyze, extract_sets, target_muscle
from exoapp.session.manifest import jsonable
from exoapp.session.samples import is_session_dir, read_session

__all__ = ["find_sessions", "write_report"]


def find_sessions(path) -> list[Path]:
    """``path`` itself if it is a session directory, else its session subdirectories."""
    p = Path(path)
    if not p.is_dir():
        raise InputError(f"'{p}': " + ("a file, not a session directory or a directory of "
                                       "sessions" if p.exists() else "no such directory"))
    if is_session_dir(p):
        return [p]
    found = sorted(c for c in p.iterdir() if c.is_dir() and is_session_dir(c))
    if not found:
        raise InputError(f"'{p}' is neither a session directory nor a directory of "
                         "sessions (no manifest.json found)")
    return found


def write_report(path, out_dir=None, *, pairs=None, bins: int = 15,
                 equal_var: bool = True, figures: bool = True,
                 pairs_label: str = "pairs") -> dict:
    """Write the report of the session(s) at ``path`` into ``out_dir``; returns the
    summary (also written as ``summary.json``). Explicit ``pairs`` must name two different
    sets that ran in at least one session (:class:`InputError` naming ``pairs_label``
    otherwise, before any output)."""
    dirs = find_sessions(path)
    sessions = [read_session(d) for d in dirs]   # a damaged one fails before any output
    extracted = [extract_sets(s) for s in sessions]
    if pairs is not None:
        _check_pairs(pairs, {d.index for sets in extracted for d in sets}, path, pairs_label)
    out = Path(out_dir) if out_dir is not None else Path(path) / "report"
    out.mkdir(parents=True, exist_ok=True)
    batch = len(dirs) > 1 or Path(path).resolve() != dirs[0].resolve()
    per_session, all_sets = [], []
    groups: dict[str, list] = {"nominal": [], "perturbed": []}
    fig_files: list[str] = []
    for s, sets in zip(sessions, extracted):
        flag = perturbation.is_perturbed(s.manifest)
        if flag is not None:
            groups["perturbed" if flag else "nominal"].append((s.manifest, sets))
        all_sets.append(sets)
        res = analyze(sets, pairs, bins, equal_var)
        res.update(name=s.name, directory=str(s.directory), complete=s.complete,
                   target_muscle=target_muscle(s), n_rows=len(s), perturbed=flag,
                   problems=list(s.problems))
        per_session.append(res)
        if figures:
            fdir = out / s.name if batch else out
            fig_files += _figures(sets, res, fdir, "", out)
    pooled = SetData.pool_sessions(all_sets)
    combined = analyze(pooled, pairs, bins, equal_var)
    combined["n_sessions"] = len(sessions)
    if figures and batch:
        fig_files += _figures(pooled, combined, out, "_all", out)
    target = per_session[0]["target_muscle"] if per_session else None
    cmp = perturbation.compare(groups, lambda sets: analyze(sets, pairs, bins, equal_var),
                               target)
    summary = {"format": "exoapp-report", "version": 1, "input": str(path),
               "sessions": per_session, "combined": combined, "figures": fig_files,
               "perturbation": cmp}
    summary = jsonable(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False)
                                      + "\n", encoding="utf-8")
    (out / "report.md").write_text(_markdown(summary, batch), encoding="utf-8")
    return summary


def _check_pairs(pairs, ran: set[int], path, label: str) -> None:
    for a, b in pairs:
        if a == b:
            raise InputError(f"{label} {a}-{b}: a set compared with itself; give two "
                             f"different sets")
        missing = [i for i in (a, b) if i not in ran]
        if missing:
            have = ", ".join(str(i) for i in sorted(ran)) or "none with tracking samples"
            raise InputError(f"{label} {a}-{b}: set {missing[0]} did not run in {path} "
                             f"(its sets: {have})")


# ---------------------------------------------------------------------------- figures
def _figures(sets: list[SetData], res: dict, fdir: Path, suffix: str, root: Path):
    if not sets:
        return []
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fdir.mkdir(parents=True, exist_ok=True)
    stats = {e["index"]: e for e in res["sets"]}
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
        for ax, d in zip(axes.flat, sets):
            c = stats[d.index]["curve"]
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
            ax.set_title(_set_title(stats[d.index]), fontsize=9)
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


# ---------------------------------------------------------------------------- markdown
def _fmt(v, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _pct(v) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def _section(res: dict, title: str) -> list[str]:
    L = [f"## {title}", ""]
    L += ["| set | profile | mode | reps | desired mean (N) | achieved mean (N) | "
          "achieved SD (N) | RMS error (N) | RMS error (%) | curve RMS error (%) | "
          "abs. error median / p90 (%) | EMG mean | EMG SD |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in res["sets"]:
        L.append(f"| {e['index']} | {e['profile'] or ''} | {e['mode']} | {e['n_reps']} | "
                 f"{_fmt(e['force_desired_mean_N'], 4)} | "
                 f"{_fmt(e['force_achieved_mean_N'], 4)} | "
                 f"{_fmt(e['force_achieved_sd_N'])} | {_fmt(e['rms_error_N'])} | "
                 f"{_fmt(e['rms_error_pct'])} | {_fmt(e.get('curve_rms_error_pct'))} | "
                 f"{_pct(e.get('abs_error_median_pct'))} / {_pct(e.get('abs_error_p90_pct'))} | "
                 f"{_fmt(e['emg_mean'])} | "
                 f"{_fmt(e['emg_sd'])} |")
    if not res["sets"]:
        L.append("| (no tracking samples) |||||||||||||")
    else:
        L += ["", "Achieved SD: of all samples about the set's mean (for a sloped profile it "
              "includes the profile's own rise or fall). Errors: achieved minus desired at "
              "each sample. An indirect set holds the muscle torque, not the force: its "
              "error against the profile is what the direct/indirect comparison measures."]
        cut = [(st["index"], st.get("unfinished_reps_left_out") or 0) for st in res["sets"]]
        cut = [(i, n) for i, n in cut if n]
        if cut:
            L += ["", "Left out: " + ", ".join(f"set {i}: {n} unfinished repetition(s)"
                                               for i, n in cut)
                  + " (no 'rep_done' on record: the session stopped, faulted or was killed "
                    "during them; their samples are in the recording, not in these numbers)."]
    L += ["", "One-tailed t-tests on per-repetition means (H1: the set with the lower "
          "desired force has the lower mean):", "",
          "| sets | measure | H1 | n | means | t | p | confidence |",
          "|---|---|---|---|---|---|---|---|"]
    if not res["ttests"]:
        L.append("| (none: no pair of the thesis' sets 1, 3, 5 ran; `--pairs` names others) "
                 "|||||||")
    for t in res["ttests"]:
        if t.get("p") is None and "n_a" not in t:
            L.append(f"| {t['a']} vs {t['b']} | | | | | | n/a | {t.get('note', '')} |")
            continue
        h1 = {"less": f"{t['a']} < {t['b']}", "greater": f"{t['a']} > {t['b']}"}.get(
            t["alternative"], "differ")
        conf = "n/a" if t["confidence"] is None else f"{100 * t['confidence']:.1f}%"
        L.append(f"| {t['a']} vs {t['b']} | {t['measure']} | {h1} | "
                 f"{t['n_a']}/{t['n_b']} | {_fmt(t['mean_a'])}/{_fmt(t['mean_b'])} | "
                 f"{_fmt(t['t'])} | {_fmt(t['p'])} | {conf} |")
    L.append("")
    if res["direct_indirect"]:
        L += ["Direct vs indirect control (spread = SD over the range of motion; "
              "ratio = direct / indirect):", "",
              "| profile | sets (direct / indirect) | force SD (N) | force ratio | "
              "curve SD ratio | EMG SD | EMG ratio | EMG SD reduction |",
              "|---|---|---|---|---|---|---|---|"]
        for d in res["direct_indirect"]:
            red = d["emg_sd_reduction_pct"]
            L.append(f"| {d['profile']} | {d['direct_sets']} / {d['indirect_sets']} | "
                     f"{_fmt(d['force_sd_direct_N'])} / {_fmt(d['force_sd_indirect_N'])} | "
                     f"{_fmt(d['force_spread_ratio'])} | "
                     f"{_fmt(d['force_curve_spread_ratio'])} | "
                     f"{_fmt(d['emg_sd_direct'])} / {_fmt(d['emg_sd_indirect'])} | "
                     f"{_fmt(d['emg_spread_ratio'])} | "
                     f"{'n/a' if red is None else f'{red:.1f}%'} |")
    else:
        L.append("Direct vs indirect: no profile was run in both modes.")
    L.append("")
    return L


def _markdown(summary: dict, batch: bool) -> str:
    L = ["# exoapp session report", "", f"Input: `{summary['input']}`", ""]
    for s in summary["sessions"]:
        flag = "" if s["complete"] else " (did not end cleanly or data missing)"
        if s.get("problems"):
            flag += ": " + "; ".join(s["problems"])
        L.append(f"- `{s['name']}`: target muscle {s['target_muscle']}, "
                 f"{s['n_rows']} samples{flag}")
    srcs = {e["achieved_source"] for s in summary["sessions"] for e in s["sets"]}
    L += ["", "Achieved force: " + ", ".join(sorted(srcs) or ["n/a"]) + " ('true' = the "
          "virtual subject's force, 'predicted' = the controller model's prediction). "
          "Tracking samples only (state TRACK, knee extending).", ""]
    if batch and len(summary["sessions"]) > 1:     # one session: its own section says it
        pert = summary.get("perturbation") or {}
        mixed = ", perturbed and nominal subjects pooled: see Model perturbations" \
            if pert.get("n_nominal") else ""
        L += _section(summary["combined"], f"All sessions ({len(summary['sessions'])}{mixed})")
    if summary.get("perturbation"):
        L += perturbation.markdown(summary["perturbation"],
                                   summary["sessions"][0]["target_muscle"])
    for s in summary["sessions"]:
        tag = {True: " (perturbed model)", False: " (nominal model)"}.get(
            s.get("perturbed")) if summary.get("perturbation") else ""
        L += _section(s, f"Session {s['name']}{tag or ''}")
    if summary["figures"]:
        L += ["## Figures", ""] + [f"![{f}]({f})" for f in summary["figures"]] + [""]
    return "\n".join(L)
