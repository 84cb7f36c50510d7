"""The report's ``report.md``: see :mod:`exoapp.session.report`."""

from __future__ import annotations

from urllib.parse import quote

from exoapp.session import perturbation
from exoapp.session.outcome import outcome_text

__all__ = ["fmt", "markdown", "pair_label", "SCORED"]

#: what the per-set numbers are of (said above every set table)
SCORED = ("Scored: extension strokes only (state TRACK, knee extending, within the set's "
          "range of motion); the eccentric/flexion phase is not scored.")

_BASIS = {
    "thesis_profiles": "Pairs: the thesis' Table 4 comparisons (its sets 1 vs 5, 1 vs 3, "
                       "3 vs 5), found by profile (table4_set1/3/5, direct mode) wherever "
                       "they are in this protocol.",
    "position": "Pairs: this protocol's sets 1 vs 5, 1 vs 3, 3 vs 5 by position (whatever "
                "their profiles), not the thesis' Table 4 comparisons: no two of "
                "table4_set1/3/5 ran in direct mode. `--pairs` names other sets.",
    "explicit": "Pairs: as asked (`--pairs`), by set number.",
}

#: what a set's result counts as left out of its numbers: (key, what, why)
_LEFT_OUT = (
    ("unfinished_reps_left_out", "unfinished repetition(s)",
     "not finished within the recorded samples: the session stopped, faulted or was killed "
     "during them, or the recording is cut short; what samples they have are in the "
     "recording, not in these numbers"),
    ("turned_back_strokes_left_out", "stroke(s) turned back short",
     "the knee stopped short of the range end and went back, and the repetition was "
     "started again: its stroke to the end is scored"),
)


def _alt(text: str) -> str:
    """``text`` as a markdown image's alt text (its brackets escaped)."""
    return text.replace("\\", "\\\\").replace("[", "\\[").replace("]", "\\]")


def fmt(v, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _pct(v) -> str:
    return "n/a" if v is None else f"{v:.1f}"


def _cell(text: str) -> str:
    """Free text (a protocol's label) as one markdown table cell."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _profile(e: dict) -> str:
    params = e.get("parameters") or {}
    extra = ", ".join(f"{k}={fmt(v)}" for k, v in sorted(params.items()))
    return (e.get("profile") or "") + (f" ({extra})" if extra else "")


def pair_label(t: dict) -> str:
    """``set 1 (table4_set1) vs set 3 (table4_set5) = Table 4 1 vs 5``."""
    def one(k):
        prof = t.get(f"profile_{k}")
        return f"set {t[k]}" + (f" ({prof})" if prof else "")
    th = t.get("thesis_pair")
    return f"{one('a')} vs {one('b')}" + (f" = Table 4 {th[0]} vs {th[1]}" if th else "")


def _section(res: dict, title: str, outcome: str | None = None) -> list[str]:
    pooled = (res.get("n_sessions") or 1) > 1
    L = [f"## {title}", ""]
    if outcome:
        L += [outcome[0].upper() + outcome[1:] + ".", ""]
    L += [SCORED, ""]
    L += ["| set | profile | mode | reps | desired mean (N) | achieved mean (N) | "
          "achieved SD (N) | RMS error (N) | RMS error (%) | curve RMS error (%) | "
          "abs. error median / p90 (%) | EMG mean | EMG SD |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in res["sets"]:
        name = f"{e['index']}: {_cell(e['label'])}" if e.get("label") else e["index"]
        L.append(f"| {name} | {_profile(e)} | {e['mode']} | {e['n_reps']} | "
                 f"{fmt(e['force_desired_mean_N'], 4)} | "
                 f"{fmt(e['force_achieved_mean_N'], 4)} | "
                 f"{fmt(e['force_achieved_sd_N'])} | {fmt(e['rms_error_N'])} | "
                 f"{fmt(e['rms_error_pct'])} | {fmt(e.get('curve_rms_error_pct'))} | "
                 f"{_pct(e.get('abs_error_median_pct'))} / {_pct(e.get('abs_error_p90_pct'))} | "
                 f"{fmt(e['emg_mean'])} | "
                 f"{fmt(e['emg_sd'])} |")
    if not res["sets"]:
        L.append("| (no tracking samples) |||||||||||||")
    else:
        L += ["", "Achieved SD: of all samples about the set's mean (for a sloped profile it "
              "includes the profile's own rise or fall). Errors: achieved minus desired at "
              "each sample. An indirect set holds the muscle torque, not the force: its "
              "error against the profile is what the direct/indirect comparison measures."]
        if pooled:
            L += ["", "Pooled over sessions: the means, SDs, RMS and median errors take every "
                  "sample of every session; the curve RMS error is each session's own mean "
                  "curve's, combined as their quadratic mean (averaged over subjects, "
                  "opposite biases would cancel)."]
        for key, what, why in _LEFT_OUT:
            cut = [(st["index"], st.get(key) or 0) for st in res["sets"]]
            cut = [(i, n) for i, n in cut if n]
            if cut:
                L += ["", "Left out: " + ", ".join(f"set {i}: {n} {what}" for i, n in cut)
                      + f" ({why})."]
    L += ["", "One-tailed t-tests on per-repetition means (H1: the set with the lower "
          "desired force has the lower mean). " + _BASIS.get(res.get("pairs_basis"), "")
          + (" Pooled: the repetitions of different subjects count as independent "
             "samples." if pooled else ""),
          "",
          "| sets | measure | H1 | n | means | t | p | confidence |",
          "|---|---|---|---|---|---|---|---|"]
    if not res["ttests"]:
        L.append("| (none: no pair of the thesis' sets ran: neither table4_set1/3/5 nor this "
                 "protocol's sets 1, 3, 5; `--pairs` names others) |||||||")
    for t in res["ttests"]:
        if t.get("p") is None and "n_a" not in t:
            L.append(f"| {pair_label(t)} | | | | | | n/a | {t.get('note', '')} |")
            continue
        h1 = {"less": f"{t['a']} < {t['b']}", "greater": f"{t['a']} > {t['b']}"}.get(
            t["alternative"], "differ")
        c = t["confidence"]
        # 1 - p: "100.0%" for p = 9e-5 claimed certainty
        conf = "n/a" if c is None else (">99.9%" if c > 0.999 else f"{100 * c:.1f}%")
        L.append(f"| {pair_label(t)} | {t['measure']} | {h1} | "
                 f"{t['n_a']}/{t['n_b']} | {fmt(t['mean_a'])}/{fmt(t['mean_b'])} | "
                 f"{fmt(t['t'])} | {fmt(t['p'])} | {conf} |")
    L.append("")
    if res["direct_indirect"]:
        L += ["Direct vs indirect control (spread = SD over the range of motion"
              + (", within each session, about its own mean" if pooled else "")
              + "; ratio = direct / indirect):", "",
              "| profile | sets (direct / indirect) | force SD (N) | force ratio | "
              "curve SD ratio | EMG SD | EMG ratio | EMG SD reduction |",
              "|---|---|---|---|---|---|---|---|"]
        for d in res["direct_indirect"]:
            red = d["emg_sd_reduction_pct"]
            L.append(f"| {_profile(d)} | {d['direct_sets']} / {d['indirect_sets']} | "
                     f"{fmt(d['force_sd_direct_N'])} / {fmt(d['force_sd_indirect_N'])} | "
                     f"{fmt(d['force_spread_ratio'])} | "
                     f"{fmt(d['force_curve_spread_ratio'])} | "
                     f"{fmt(d['emg_sd_direct'])} / {fmt(d['emg_sd_indirect'])} | "
                     f"{fmt(d['emg_spread_ratio'])} | "
                     f"{'n/a' if red is None else f'{red:.1f}%'} |")
    else:
        L.append("Direct vs indirect: no profile was run in both modes.")
    L.append("")
    return L


def _ended(s: dict) -> str | None:
    """The session's outcome line, or None for a completed session with every set run."""
    if "outcome" not in s:
        return None
    plain = s["outcome"] == "completed" and not s["faults"] and not s["sets_not_run"] \
        and not s.get("sets_without_samples") \
        and not s["sets_incomplete"] and not s.get("alarm")
    return None if plain else outcome_text(s)


def markdown(summary: dict, batch: bool) -> str:
    L = ["# exoapp session report", "", f"Input: `{summary['input']}`", ""]
    for s in summary["sessions"]:
        flag = "" if s["complete"] else " (did not end cleanly or data missing)"
        if s.get("problems"):
            flag += ": " + "; ".join(s["problems"])
        ended = _ended(s)
        flag += f"; {ended}" if ended else ", outcome completed"
        L.append(f"- `{s['name']}` ({s.get('protocol') or 'protocol n/a'}): target muscle "
                 f"{s['target_muscle']}, {s['n_rows']} samples{flag}")
    srcs = {e["achieved_source"] for s in summary["sessions"] for e in s["sets"]}
    L += ["", "Achieved force: " + ", ".join(sorted(srcs) or ["n/a"]) + " ('true' = the "
          "virtual subject's force, 'predicted' = the controller model's prediction). "
          + SCORED, ""]
    groups = summary.get("groups") or []
    if len(groups) > 1:
        L += [f"The {len(summary['sessions'])} sessions are of {len(groups)} different "
              "protocols (their sets differ): each protocol's sessions are pooled on their "
              "own, in a section of their own; a set is pooled only with the same set "
              "(number, profile, mode, profile parameters, range of motion) of other "
              "sessions. " + "; ".join(f"{g['protocol']}: {len(g['sessions'])} session(s)"
                                        for g in groups) + ".", ""]
    pert = summary.get("perturbation") or {}
    mixed = ", perturbed and nominal subjects pooled: see Model perturbations" \
        if pert.get("n_nominal") else ""
    for g in groups:
        n = len(g["sessions"])
        if batch and n > 1:                 # one session: its own section says it
            what = f"of {g['protocol']} " if len(groups) > 1 else ""
            L += _section(g["combined"], f"All sessions {what}({n}{mixed})")
    if summary.get("perturbation"):
        L += perturbation.markdown(summary["perturbation"],
                                   summary["sessions"][0]["target_muscle"])
    for s in summary["sessions"]:
        tag = {True: " (perturbed model)", False: " (nominal model)"}.get(
            s.get("perturbed")) if summary.get("perturbation") else ""
        L += _section(s, f"Session {s['name']}{tag or ''}", _ended(s))
    if summary["figures"]:
        # the path percent-encoded: a session folder's space or ')' ends a markdown link
        L += ["## Figures", ""] + [f"![{_alt(f)}]({quote(f)})" for f in summary["figures"]] \
            + [""]
    return "\n".join(L)
