"""Statistics of recorded sessions, as in thesis Sec. 9.1 (the numbers behind the report).

Which samples and signals, and which sets of different sessions are pooled:
:mod:`exoapp.session.extract` (the extension strokes of the tracking phase only; the
eccentric/flexion phase is not scored).

Per set: mean and SD (ddof=1) of the achieved force and of the EMG over all its samples,
the RMS error of achieved vs desired force over every sample (``rms_error_pct``, in % of
the mean desired force) and of the binned mean curve (``curve_rms_error_pct``: the mean
over all repetitions in each knee-angle bin vs the desired force there, what Fig. 27-31
plot; it leaves out the repetition-to-repetition scatter, not a bias), the median and
90th percentile of the absolute error (``abs_error_median_pct``, ``abs_error_p90_pct``:
the error's distribution is heavy-tailed -- a few samples at stroke starts and at stuck
dwells can set the RMS -- and these say what a typical sample sees), and curves over the
range of motion (means and SDs in knee-angle bins).

t-tests (one-tailed, ``scipy.stats.ttest_ind``, Student's by default as in the thesis):
the unit is one repetition (its mean EMG, or mean achieved force), because samples within
a repetition are strongly autocorrelated and would give meaningless p-values. The
alternative follows the desired forces: H1 is that the set with the lower mean desired
force has the lower mean ("less" for a vs b when a's desired force is lower), two-sided
if they are equal. ``confidence = 1 - p`` (the thesis reports 99%, 86%, 94%). Which
pairs (``pairs=None``, ``pairs_basis`` in the result): the thesis' Table 4 comparisons
1 vs 5, 1 vs 3 and 3 vs 5 are between the *profiles* ``table4_set1``/``3``/``5`` (direct
mode), so they are found by profile wherever those sets sit in the protocol
("thesis_profiles"); only when no such pair ran, the protocol's own sets 1 vs 5, 1 vs 3,
3 vs 5 by position ("position", whatever their profiles). Explicit ``pairs`` are set
numbers ("explicit"). Every test names both sets' number and profile.

Direct vs indirect (Fig. 33-34): for each profile run in both modes, the spread (SD of
the samples about the set mean, over the range of motion) of the achieved force and of
the EMG in direct and in indirect mode, and the ratio direct / indirect (the thesis:
EMG spread 18% lower, ratio 0.82; a perfect model: force ratio 0). Also the SD of the
binned mean curve (``force_curve_sd``), which leaves out the repetition-to-repetition
noise. The spread is about the mean, so it is meant for constant profiles (as Fig. 33-34).

Pooled sessions (a batch's "All sessions", :meth:`SetData.pool`): the per-sample numbers
(RMS, median, mean, SD, t-tests) take every sample or repetition of every session. The
spread is *within* sessions: each sample about its own session's mean (a pooled SD about
one grand mean would count the subjects' different biases -- large when their true models
differ, ``--perturb`` -- as unsteadiness). The mean-curve error and the curve's SD are each
session's own, combined as their quadratic mean (a curve averaged over subjects would let
opposite biases cancel). The t-tests count the repetitions of different subjects as
independent samples (each session's own tests are in its section).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats

from exoapp.session.extract import KNEE_RANGE_RAD, SetData, extract_sets, target_muscle

__all__ = ["SetData", "target_muscle", "extract_sets", "set_stats", "ttest",
           "direct_indirect", "analyze", "DEFAULT_PAIRS", "KNEE_RANGE_RAD",
           "THESIS_PROFILES", "profile_name"]

DEFAULT_PAIRS = ((1, 5), (1, 3), (3, 5))
#: Table 4's set number -> the shipped profile of it (the thesis' t-tests compare these)
THESIS_PROFILES = {k: f"table4_set{k}" for k in range(1, 10)}


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if x.size > 1 else math.nan


def _rep_means(values: np.ndarray, rep: np.ndarray) -> np.ndarray:
    ok = np.isfinite(values)
    v, r = values[ok], rep[ok]
    return np.array([v[r == k].mean() for k in np.unique(r)])


def _curve(x: np.ndarray, y: np.ndarray, edges: np.ndarray):
    means, sds = [], []
    ok = np.isfinite(x) & np.isfinite(y)
    which = np.digitize(x[ok], edges[1:-1])
    for b in range(len(edges) - 1):
        v = y[ok][which == b]
        means.append(_f(v.mean()) if v.size else None)
        sds.append(_f(_sd(v)) if v.size > 1 else None)
    return means, sds


def _qmean(values: list[float]) -> float:
    """The quadratic mean of per-session values (the value itself for one session)."""
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return math.nan
    return v[0] if len(v) == 1 else float(np.sqrt(np.mean(np.square(v))))


def _session_curves(d: SetData, edges: np.ndarray) -> tuple[float, float]:
    """The RMS error (N) of the binned mean curve vs the desired one, and the SD of that
    curve: each session's own, then their quadratic mean (module doc: pooled sessions)."""
    errs, sds = [], []
    for ix in d.session_slices():
        ach_m, _ = _curve(d.angle[ix], d.achieved[ix], edges)
        des_m, _ = _curve(d.angle[ix], d.desired[ix], edges)
        vals = np.array([v for v in ach_m if v is not None])
        err = np.array([a - b for a, b in zip(ach_m, des_m) if a is not None and b is not None])
        errs.append(float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan)
        sds.append(_sd(vals))
    return _qmean(errs), _qmean(sds)


def set_stats(d: SetData, bins: int = 15, knee_range=None) -> dict:
    """The per-set numbers of the summary (JSON-ready; None where undefined)."""
    knee_range = d.range_rad if knee_range is None else knee_range
    fok = np.isfinite(d.desired) & np.isfinite(d.achieved)
    des, ach = d.desired[fok], d.achieved[fok]
    emg = d.emg[np.isfinite(d.emg)]
    err = ach - des
    rms = float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan
    med, p90 = (np.percentile(np.abs(err), [50, 90]).tolist() if err.size
                else (math.nan, math.nan))
    mean_des = float(des.mean()) if des.size else math.nan
    edges = np.linspace(knee_range[0], knee_range[1], bins + 1)
    ach_m, ach_sd = _curve(d.angle, d.achieved, edges)
    des_m, _ = _curve(d.angle, d.desired, edges)
    emg_m, emg_sd = _curve(d.angle, d.emg, edges)
    curve_rms, curve_sd = _session_curves(d, edges)
    return {
        "index": d.index, "label": d.label or None, "profile": d.profile, "mode": d.mode,
        "parameters": dict(d.parameters), "range_rad": [float(v) for v in d.range_rad],
        "achieved_source": d.achieved_source,
        "n_samples": int(d.angle.size), "n_reps": int(np.unique(d.rep).size),
        "unfinished_reps_left_out": int(d.unfinished_reps),
        "turned_back_strokes_left_out": int(d.turned_back_strokes),
        "force_desired_mean_N": _f(mean_des),
        "force_achieved_mean_N": _f(ach.mean()) if ach.size else None,
        "force_achieved_sd_N": _f(_sd(ach)),
        "force_curve_sd_N": _f(curve_sd),
        "rms_error_N": _f(rms),
        "rms_error_pct": _f(100 * rms / mean_des) if mean_des else None,
        "curve_rms_error_pct": _f(100 * curve_rms / mean_des) if mean_des else None,
        "abs_error_median_pct": _f(100 * med / mean_des) if mean_des else None,
        "abs_error_p90_pct": _f(100 * p90 / mean_des) if mean_des else None,
        "emg_mean": _f(emg.mean()) if emg.size else None,
        "emg_sd": _f(_sd(emg)),
        "emg_rep_sd": _f(_sd(_rep_means(d.emg, d.rep))) if emg.size else None,
        "curve": {"angle_rad": [_f(v) for v in 0.5 * (edges[1:] + edges[:-1])],
                  "desired_N": des_m, "achieved_mean_N": ach_m, "achieved_sd_N": ach_sd,
                  "emg_mean": emg_m, "emg_sd": emg_sd},
    }


def ttest(a: SetData, b: SetData, measure: str = "emg", equal_var: bool = True) -> dict:
    """One-tailed t-test of set a vs set b on per-repetition means (see module doc)."""
    va = _rep_means(a.emg if measure == "emg" else a.achieved, a.rep)
    vb = _rep_means(b.emg if measure == "emg" else b.achieved, b.rep)
    da, db = np.nanmean(a.desired), np.nanmean(b.desired)
    alt = "less" if da < db else "greater" if da > db else "two-sided"
    out = {"a": a.index, "b": b.index, "profile_a": a.profile, "profile_b": b.profile,
           "measure": measure, "unit": "repetition",
           "alternative": alt, "equal_var": equal_var, "n_a": int(va.size),
           "n_b": int(vb.size), "mean_a": _f(va.mean()) if va.size else None,
           "mean_b": _f(vb.mean()) if vb.size else None,
           "t": None, "df": None, "p": None, "confidence": None}
    if va.size < 2 or vb.size < 2:
        out["note"] = "fewer than 2 repetitions with data in a set"
        return out
    with warnings.catch_warnings():   # identical values (a perfect simulation): p 0/nan
        warnings.simplefilter("ignore", RuntimeWarning)
        r = stats.ttest_ind(va, vb, equal_var=equal_var, alternative=alt)
    out.update(t=_f(r.statistic), df=_f(r.df), p=_f(r.pvalue),
               confidence=_f(1 - r.pvalue))
    return out


def _spread(parts: list[SetData], attr: str) -> float:
    """SD of the samples about their own session's mean (ddof: one per session), over
    every session in ``parts`` (module doc): the parts' samples of one session (two
    direct sets of the profile in one protocol, say) share that session's mean."""
    by: dict[str, list[np.ndarray]] = {}
    for p in parts:
        x = getattr(p, attr)
        for origin, ix in p.by_session():
            v = x[ix]
            by.setdefault(origin, []).append(v[np.isfinite(v)])
    dev, n = [], 0
    for chunks in by.values():
        v = np.concatenate(chunks)
        if v.size > 1:
            dev.append(v - v.mean())
            n += 1
    if not dev:
        return math.nan
    r = np.concatenate(dev)
    return float(np.sqrt(np.sum(r ** 2) / (r.size - n))) if r.size > n else math.nan


def _ratio(a: float, b: float) -> float | None:
    return _f(a / b) if b and math.isfinite(a) and math.isfinite(b) else None


def direct_indirect(sets: list[SetData], set_summaries: list[dict]) -> list[dict]:
    """Spread of force and EMG in direct vs indirect mode, per profile run in both (the
    same profile: its parameters and range of motion agree too). ``set_summaries``: the
    :func:`set_stats` of each of ``sets``, in the same order."""
    out = []
    groups: dict[tuple, list] = {}
    for d, st in zip(sets, set_summaries):
        if d.profile is not None:
            k = d.key
            groups.setdefault((k[1], k[3], k[4]), []).append((d, st))
    for (prof, _params, _rng), members in sorted(groups.items()):
        dirs = [(d, st) for d, st in members if d.mode == "direct"]
        inds = [(d, st) for d, st in members if d.mode == "indirect"]
        if not dirs or not inds:
            continue
        fd, fi = _spread([d for d, _ in dirs], "achieved"), \
            _spread([d for d, _ in inds], "achieved")
        ed, ei = _spread([d for d, _ in dirs], "emg"), _spread([d for d, _ in inds], "emg")
        cd = [st["force_curve_sd_N"] for _, st in dirs]
        ci = [st["force_curve_sd_N"] for _, st in inds]
        cd_m = float(np.mean([c for c in cd if c is not None] or [math.nan]))
        ci_m = float(np.mean([c for c in ci if c is not None] or [math.nan]))
        er = _ratio(ed, ei)
        out.append({
            "profile": prof, "parameters": dict(dirs[0][0].parameters),
            "direct_sets": [d.index for d, _ in dirs],
            "indirect_sets": [d.index for d, _ in inds],
            "force_sd_direct_N": _f(fd), "force_sd_indirect_N": _f(fi),
            "force_spread_ratio": _ratio(fd, fi),
            "force_curve_sd_direct_N": _f(cd_m), "force_curve_sd_indirect_N": _f(ci_m),
            "force_curve_spread_ratio": _ratio(cd_m, ci_m),
            "emg_sd_direct": _f(ed), "emg_sd_indirect": _f(ei), "emg_spread_ratio": er,
            "emg_sd_reduction_pct": _f(100 * (1 - er)) if er is not None else None,
        })
    return out


def profile_name(profile) -> str | None:
    """A set's profile as a name: a file given in the protocol (``profiles/x.toml``) as its
    stem (``x``)."""
    if profile is None:
        return None
    name = str(profile).replace("\\", "/").rsplit("/", 1)[-1]
    for ext in (".toml", ".py"):
        name = name.removesuffix(ext)
    return name


def _thesis_sets(sets: list[SetData]) -> dict[int, SetData]:
    """Table 4's set number -> the (first) direct set of its profile that ran."""
    out: dict[int, SetData] = {}
    for d in sorted(sets, key=lambda d: d.index):
        if d.mode != "direct":
            continue
        for k, name in THESIS_PROFILES.items():
            if profile_name(d.profile) == name and k not in out:
                out[k] = d
    return out


def choose_pairs(sets: list[SetData], pairs=None):
    """The t-test pairs: ``(basis, [(a, b, thesis_pair or None) | (a_index, b_index,
    note)])``, see the module doc. A pair whose set did not run, or whose number names two
    different sets (sessions of different protocols pooled), comes back with a note."""
    by_index: dict[int, list[SetData]] = {}
    for d in sets:
        by_index.setdefault(d.index, []).append(d)
    if pairs is None:
        th = _thesis_sets(sets)
        chosen = [(th[a], th[b], (a, b)) for a, b in DEFAULT_PAIRS if a in th and b in th]
        if chosen:
            return "thesis_profiles", chosen
        return "position", [(by_index[a][0], by_index[b][0], None) for a, b in DEFAULT_PAIRS
                            if len(by_index.get(a, ())) == 1 and len(by_index.get(b, ())) == 1]
    out = []
    for a, b in pairs:
        missing = [i for i in (a, b) if i not in by_index]
        two = [i for i in (a, b) if len(by_index.get(i, ())) > 1]
        if missing:
            out.append((a, b, f"set {missing[0]} was not run"))
        elif two:
            out.append((a, b, f"set {two[0]} is not one set here (sessions of different "
                              f"protocols)"))
        else:
            out.append((by_index[a][0], by_index[b][0], None))
    return "explicit", out


def analyze(sets: list[SetData], pairs=None, bins: int = 15,
            equal_var: bool = True) -> dict:
    """Per-set statistics, t-tests for ``pairs`` (EMG and force) and direct/indirect.
    ``pairs=None``: the thesis' :data:`DEFAULT_PAIRS`, those whose sets both ran, by
    profile where it can (:func:`choose_pairs`); a pair asked for explicitly whose set did
    not run gets a note."""
    summaries = [set_stats(d, bins) for d in sets]
    basis, chosen = choose_pairs(sets, pairs)
    tests = []
    for a, b, extra in chosen:
        if isinstance(a, SetData):
            for measure in ("emg", "force"):
                t = ttest(a, b, measure, equal_var)
                t["basis"] = basis
                if extra is not None:
                    t["thesis_pair"] = list(extra)
                tests.append(t)
        else:
            tests.append({"a": a, "b": b, "measure": "emg", "p": None, "basis": basis,
                          "note": extra})
    return {"sets": summaries, "ttests": tests, "pairs_basis": basis,
            "direct_indirect": direct_indirect(sets, summaries)}
