"""Statistics of recorded sessions, as in thesis Sec. 9.1 (the numbers behind the report).

Which samples: the tracking samples (``state == State.TRACK``) of each set within the
set's range of motion (its ``range_rad`` in the manifest's protocol, else -pi/2..-pi/4; the
knee angle as the controller estimated it); if a set has extending samples
(``direction == +1``) only those count, the knee extension from -pi/2 to -pi/4 being the
exercise (the return to flexion is not); a repetition that never finished (no
``rep_done`` transition on record for it: the session stopped, faulted or was killed
during it) is left out and counted (``unfinished_reps_left_out``). Which signals, for the target
muscle ``m`` (manifest ``target_muscle``, else ``protocol.target_muscle``, else the only
EMG muscle, else ``rectus_femoris``): desired force ``desired_muscle_force_N``; achieved
force ``f_true_<m>`` (the virtual subject's) where recorded and finite, else the
controller model's prediction ``predicted_muscle_force_N``; EMG ``emg_env_<m>``
(normalized to MVC).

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
if they are equal. ``confidence = 1 - p`` (the thesis reports 99%, 86%, 94%).

Direct vs indirect (Fig. 33-34): for each profile run in both modes, the spread (SD of
the samples about the set mean, over the range of motion) of the achieved force and of
the EMG in direct and in indirect mode, and the ratio direct / indirect (the thesis:
EMG spread 18% lower, ratio 0.82; a perfect model: force ratio 0). Also the SD of the
binned mean curve (``force_curve_sd``), which leaves out the repetition-to-repetition
noise. The spread is about the mean, so it is meant for constant profiles (as Fig. 33-34).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats

from exoapp.session.codes import Direction, Mode, State
from exoapp.session.samples import SessionData

__all__ = ["SetData", "target_muscle", "extract_sets", "set_stats", "ttest",
           "direct_indirect", "analyze", "DEFAULT_PAIRS", "KNEE_RANGE_RAD"]

DEFAULT_PAIRS = ((1, 5), (1, 3), (3, 5))
KNEE_RANGE_RAD = (-math.pi / 2, -math.pi / 4)


@dataclass
class SetData:
    """The tracking samples of one set (of one session, or pooled over sessions)."""

    index: int
    profile: str | None
    mode: str                     # "direct" or "indirect"
    angle: np.ndarray             # knee angle, rad
    desired: np.ndarray           # N
    achieved: np.ndarray          # N
    emg: np.ndarray               # normalized to MVC (NaN if not recorded)
    rep: np.ndarray               # repetition key (int; unique across pooled sessions)
    achieved_source: str = "predicted"
    range_rad: tuple[float, float] = KNEE_RANGE_RAD
    #: repetitions left out because they never finished (no ``rep_done`` on record: the
    #: session was stopped, faulted or killed during them)
    unfinished_reps: int = 0

    @staticmethod
    def pool_sessions(sessions) -> list["SetData"]:
        """Each set index's data pooled over sessions (lists of SetData), in set order."""
        by: dict[int, list] = {}
        for sets in sessions:
            for d in sets:
                by.setdefault(d.index, []).append(d)
        return [SetData.pool(v) for _, v in sorted(by.items())]

    @staticmethod
    def pool(parts: list["SetData"]) -> "SetData":
        reps, offset = [], 0
        for p in parts:
            reps.append(p.rep + offset)
            offset += int(p.rep.max()) + 1 if p.rep.size else 0
        cat = np.concatenate
        srcs = {p.achieved_source for p in parts}
        return SetData(parts[0].index, parts[0].profile, parts[0].mode,
                       cat([p.angle for p in parts]), cat([p.desired for p in parts]),
                       cat([p.achieved for p in parts]), cat([p.emg for p in parts]),
                       cat(reps), srcs.pop() if len(srcs) == 1 else "mixed",
                       parts[0].range_rad, sum(p.unfinished_reps for p in parts))


def target_muscle(s: SessionData) -> str:
    """The session's target muscle (see the module doc for where it comes from)."""
    m = s.manifest.get("target_muscle")
    proto = s.manifest.get("protocol")
    if not m and isinstance(proto, dict):
        m = proto.get("target_muscle")
    if m:
        return str(m)
    emg = s.names_with_prefix("emg_env_")
    return emg[0] if len(emg) == 1 else "rectus_femoris"


def _set_meta(s: SessionData) -> dict[int, dict]:
    out = {}
    for e in s.manifest.get("sets") or []:
        if isinstance(e, dict) and "index" in e:
            try:
                out[int(e["index"])] = e
            except (TypeError, ValueError):
                continue
    return out


def _reps_done(s: SessionData) -> dict[int, int] | None:
    """Set number (1-based, as the samples count) -> repetitions finished (its
    ``rep_done`` transitions); None when the session has no events to tell."""
    events = s.events or []
    if not any(isinstance(e, dict) and e.get("kind") == "transition" for e in events):
        return None
    out: dict[int, int] = {}
    for e in events:
        if isinstance(e, dict) and e.get("kind") == "transition" \
                and e.get("trigger") == "rep_done":
            try:
                k = int(e.get("set_index")) + 1
            except (TypeError, ValueError):
                continue
            out[k] = out.get(k, 0) + 1
    return out


def _set_ranges(s: SessionData) -> dict[int, tuple[float, float]]:
    """Set number (1-based, as recorded) -> the set's range of motion from the manifest."""
    proto = s.manifest.get("protocol")
    out: dict[int, tuple[float, float]] = {}
    if not isinstance(proto, dict):
        return out
    default = proto.get("range_rad")
    for k, e in enumerate(proto.get("sets") or []):
        r = e.get("range_rad", default) if isinstance(e, dict) else default
        try:
            lo, hi = float(r[0]), float(r[1])
        except (TypeError, ValueError, IndexError):
            continue
        if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
            out[k + 1] = (lo, hi)
    return out


def extract_sets(s: SessionData, target: str | None = None,
                 direction: int | None = int(Direction.EXTENDING)) -> list[SetData]:
    """The tracking samples of each set of session ``s``, by set index."""
    m = target or target_muscle(s)
    track = s.column("state") == int(State.TRACK)
    if direction is not None and s.has_column("direction"):
        d = s.column("direction") == direction
        if np.any(track & d):
            track &= d
    meta = _set_meta(s)
    ranges = _set_ranges(s)
    done = _reps_done(s)
    set_col = s.column("set_index")
    knee = s.column("knee_angle_rad")
    out = []
    for idx in np.unique(set_col[track & np.isfinite(set_col)]):
        lo, hi = ranges.get(int(idx), KNEE_RANGE_RAD)
        sel = track & (set_col == idx) & (knee >= lo - 1e-9) & (knee <= hi + 1e-9)
        desired = s.column("desired_muscle_force_N")[sel]
        achieved, source = None, "predicted"
        if s.has_column(f"f_true_{m}"):
            a = s.column(f"f_true_{m}")[sel]
            if np.any(np.isfinite(a)):
                achieved, source = a, "true"
        if achieved is None:
            achieved = s.column("predicted_muscle_force_N")[sel]
        emg = (s.column(f"emg_env_{m}")[sel] if s.has_column(f"emg_env_{m}")
               else np.full(int(sel.sum()), np.nan))
        rep = (s.column("rep_index")[sel] if s.has_column("rep_index")
               else np.zeros(int(sel.sum())))
        rep = np.nan_to_num(rep, nan=-1).astype(int)
        unfinished = 0
        if done is not None and rep.size:   # repetitions that never finished: left out
            keep = rep < done.get(int(idx), 0)
            unfinished = int(np.unique(rep[~keep]).size)
            if unfinished:
                knee_s, desired, achieved, emg, rep = (
                    knee[sel][keep], desired[keep], achieved[keep], emg[keep], rep[keep])
            else:
                knee_s = knee[sel]
        else:
            knee_s = knee[sel]
        rep = rep - rep.min() if rep.size else rep
        info = meta.get(int(idx), {})
        if "mode" in info:
            mode = Mode.parse(info["mode"]).name.lower()
        elif s.has_column("mode"):
            mode = Mode(int(round(float(np.nanmedian(s.column("mode")[sel]))))).name.lower()
        else:
            mode = "direct"
        profile = info.get("profile")
        out.append(SetData(int(idx), None if profile is None else str(profile), mode,
                           knee_s, desired, achieved, emg, rep, source,
                           (float(lo), float(hi)), unfinished))
    return out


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
    curve_vals = np.array([v for v in ach_m if v is not None])
    curve_err = np.array([a - b for a, b in zip(ach_m, des_m) if a is not None and b is not None])
    curve_rms = float(np.sqrt(np.mean(curve_err ** 2))) if curve_err.size else math.nan
    return {
        "index": d.index, "profile": d.profile, "mode": d.mode,
        "achieved_source": d.achieved_source,
        "n_samples": int(d.angle.size), "n_reps": int(np.unique(d.rep).size),
        "unfinished_reps_left_out": int(d.unfinished_reps),
        "force_desired_mean_N": _f(mean_des),
        "force_achieved_mean_N": _f(ach.mean()) if ach.size else None,
        "force_achieved_sd_N": _f(_sd(ach)),
        "force_curve_sd_N": _f(_sd(curve_vals)),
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
    out = {"a": a.index, "b": b.index, "measure": measure, "unit": "repetition",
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
    v = np.concatenate([getattr(p, attr) for p in parts])
    return _sd(v[np.isfinite(v)])


def _ratio(a: float, b: float) -> float | None:
    return _f(a / b) if b and math.isfinite(a) and math.isfinite(b) else None


def direct_indirect(sets: list[SetData], set_summaries: dict[int, dict]) -> list[dict]:
    """Spread of force and EMG in direct vs indirect mode, per profile run in both."""
    out = []
    profiles = sorted({d.profile for d in sets if d.profile is not None})
    for prof in profiles:
        dirs = [d for d in sets if d.profile == prof and d.mode == "direct"]
        inds = [d for d in sets if d.profile == prof and d.mode == "indirect"]
        if not dirs or not inds:
            continue
        fd, fi = _spread(dirs, "achieved"), _spread(inds, "achieved")
        ed, ei = _spread(dirs, "emg"), _spread(inds, "emg")
        cd = [set_summaries[d.index]["force_curve_sd_N"] for d in dirs]
        ci = [set_summaries[d.index]["force_curve_sd_N"] for d in inds]
        cd_m = float(np.mean([c for c in cd if c is not None] or [math.nan]))
        ci_m = float(np.mean([c for c in ci if c is not None] or [math.nan]))
        er = _ratio(ed, ei)
        out.append({
            "profile": prof, "direct_sets": [d.index for d in dirs],
            "indirect_sets": [d.index for d in inds],
            "force_sd_direct_N": _f(fd), "force_sd_indirect_N": _f(fi),
            "force_spread_ratio": _ratio(fd, fi),
            "force_curve_sd_direct_N": _f(cd_m), "force_curve_sd_indirect_N": _f(ci_m),
            "force_curve_spread_ratio": _ratio(cd_m, ci_m),
            "emg_sd_direct": _f(ed), "emg_sd_indirect": _f(ei), "emg_spread_ratio": er,
            "emg_sd_reduction_pct": _f(100 * (1 - er)) if er is not None else None,
        })
    return out


def analyze(sets: list[SetData], pairs=None, bins: int = 15,
            equal_var: bool = True) -> dict:
    """Per-set statistics, t-tests for ``pairs`` (EMG and force) and direct/indirect.
    ``pairs=None``: the thesis' :data:`DEFAULT_PAIRS`, those whose sets both ran; a pair
    asked for explicitly whose set did not run gets a note."""
    by_index = {d.index: d for d in sets}
    summaries = {d.index: set_stats(d, bins) for d in sets}
    tests = []
    default = pairs is None
    for a, b in DEFAULT_PAIRS if default else pairs:
        if a in by_index and b in by_index:
            for measure in ("emg", "force"):
                tests.append(ttest(by_index[a], by_index[b], measure, equal_var))
        elif not default:
            tests.append({"a": a, "b": b, "measure": "emg", "p": None,
                          "note": f"set {a if a not in by_index else b} was not run"})
    return {"sets": [summaries[i] for i in sorted(summaries)], "ttests": tests,
            "direct_indirect": direct_indirect(sets, summaries)}
