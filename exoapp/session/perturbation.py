"""How model error degrades a batch's results: perturbed vs nominal virtual subjects.

A batch run with ``--perturb SD`` gives each virtual subject a true muscle model that
differs from the controller's (log-normal f_max and moment-arm factors per muscle,
:class:`exoapp.sim.subject.Perturbations`); with ``--with-nominal`` each perturbed subject
``Pnn`` runs next to its nominal twin ``Snn`` (same body, motor system, intended speed and
noise seeds; only the muscle model differs). :func:`compare` pools each group's sets and
returns what the report prints: per set the RMS error of the true target force, its mean
curve's and its median, nominal vs perturbed, and the direct/indirect spread ratio of
both, with the factors the perturbed subjects' true models carry.

A session counts as perturbed when its manifest says so (``subject.perturbed``);
sessions without a virtual subject (hardware) are left out.
"""

from __future__ import annotations

import json
import math

__all__ = ["compare", "fmt_factors", "fmt_value", "is_perturbed", "markdown"]

_MEASURES = ("rms_error_pct", "curve_rms_error_pct", "abs_error_median_pct")


def is_perturbed(manifest: dict) -> bool | None:
    """True/False from a session manifest's virtual subject; None: no virtual subject."""
    subj = manifest.get("subject")
    if not isinstance(subj, dict) or "perturbed" not in subj:
        return None
    return bool(subj["perturbed"])


def _factor_range(manifests, key: str, muscle: str | None):
    vals = []
    for m in manifests:
        scales = (m.get("subject") or {}).get(key)
        if not isinstance(scales, dict):
            continue
        for name, v in scales.items():
            if (muscle is None or name.split(".")[0] == muscle) and isinstance(v, (int, float)):
                vals.append(float(v))
    return [min(vals), max(vals)] if vals else None


def compare(groups: dict, analyze, target: str | None) -> dict | None:
    """``groups``: {"nominal": [(manifest, sets)], "perturbed": [(manifest, sets)]};
    ``analyze``: :func:`exoapp.session.analysis.analyze`. None when nothing is perturbed."""
    from exoapp.session.extract import SetData

    pert = groups.get("perturbed") or []
    if not pert:
        return None
    nom = groups.get("nominal") or []

    def pooled(members):
        return analyze(SetData.pool_sessions(sets for _m, sets in members)) if members \
            else None

    res_p, res_n = pooled(pert), pooled(nom)
    pm = [m for m, _ in pert]
    out = {"n_perturbed": len(pert), "n_nominal": len(nom),
           "perturbed_sessions": [m.get("subject", {}).get("name") for m in pm],
           "f_max_factors": _factor_range(pm, "f_max_scale", None),
           "moment_arm_factors": _factor_range(pm, "moment_arm_scale", None),
           "target_f_max_factors": _factor_range(pm, "f_max_scale", target),
           "target_moment_arm_factors": _factor_range(pm, "moment_arm_scale", target),
           "sets": [], "direct_indirect": []}
    nsets = {_same(e): e for e in (res_n or {}).get("sets", [])}
    for e in res_p["sets"]:
        row = {"index": e["index"], "profile": e["profile"], "mode": e["mode"]}
        n = nsets.get(_same(e))
        for k in _MEASURES:
            row[f"{k}_perturbed"] = e.get(k)
            row[f"{k}_nominal"] = n.get(k) if n else None
        out["sets"].append(row)
    ndi = {_same(d): d for d in (res_n or {}).get("direct_indirect", [])}
    for d in res_p["direct_indirect"]:
        n = ndi.get(_same(d))
        out["direct_indirect"].append({
            "profile": d["profile"], "force_spread_ratio_perturbed": d["force_spread_ratio"],
            "force_spread_ratio_nominal": n["force_spread_ratio"] if n else None})
    return out


def _same(e: dict) -> tuple:
    """What pairs a perturbed set (or direct/indirect entry) with its nominal one."""
    return (e.get("index"), e.get("profile"), e.get("mode"),
            json.dumps(e.get("parameters") or {}, sort_keys=True, default=str),
            json.dumps(e.get("range_rad")))


def fmt_value(v, nd=1, unit=" %"):
    """``v`` with ``nd`` decimals and ``unit``; n/a for None or NaN."""
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
        else f"{v:.{nd}f}{unit}"


def fmt_factors(r):
    """A [low, high] factor range as ``x0.82-1.27`` (one value if they agree)."""
    if not r:
        return "n/a"
    return f"x{r[0]:.2f}" if abs(r[1] - r[0]) < 5e-3 else f"x{r[0]:.2f}-{r[1]:.2f}"


def markdown(cmp: dict, target: str | None) -> list[str]:
    """The report's section (lines)."""
    L = ["## Model perturbations: how accuracy and spread degrade", ""]
    L.append(f"{cmp['n_perturbed']} perturbed session(s) (true muscle model differs from "
             f"the controller's: f_max {fmt_factors(cmp['f_max_factors'])}, moment arms "
             f"{fmt_factors(cmp['moment_arm_factors'])} over all muscles; the target muscle"
             f"{' ' + target if target else ''}: f_max {fmt_factors(cmp['target_f_max_factors'])},"
             f" moment arms {fmt_factors(cmp['target_moment_arm_factors'])}), "
             f"{cmp['n_nominal']} nominal (true model = the controller's).")
    if not cmp["n_nominal"]:
        L += ["", "No nominal session to compare with: run the same protocol with "
              "`--perturb SD --with-nominal` (each perturbed subject next to its nominal "
              "twin)."]
    L += ["", "Nominal / perturbed, % of the mean desired force:", "",
          "| set | profile | mode | RMS error (%) | curve RMS error (%) | "
          "abs. error median (%) |", "|---|---|---|---|---|---|"]
    for r in cmp["sets"]:
        cells = [f"{fmt_value(r[k + '_nominal'])} / {fmt_value(r[k + '_perturbed'])}"
                 for k in _MEASURES]
        L.append(f"| {r['index']} | {r['profile'] or ''} | {r['mode']} | "
                 + " | ".join(cells) + " |")
    if not cmp["direct_indirect"]:
        L += ["", "Spread: no profile was run in both direct and indirect mode, so there is "
              "no direct/indirect spread ratio to compare (thesis_table4's set 10 gives one)."]
    for d in cmp["direct_indirect"]:
        L += ["", f"Direct/indirect force spread ratio ({d['profile']}): nominal "
              f"{fmt_value(d['force_spread_ratio_nominal'], 3, '')}, perturbed "
              f"{fmt_value(d['force_spread_ratio_perturbed'], 3, '')}."]
    L += ["", "Errors are the subjects' true target-muscle force against the desired "
          "profile: under a perturbed model the controller's inverse is computed with the "
          "wrong muscles, so the error includes the model's.", ""]
    return L
