"""``exoapp report``: figures and a summary of one session or a batch (thesis Ch. 9).

Input: one session directory, or a directory of session directories (a batch: one
session per (virtual) subject, each with all the sets). Output directory (default
``<input>/report``; never a session directory: that is data, refused):

- ``report.md``: per session how it ended (outcome, the faults' cause and message, the
  sets not run or cut short); per set the mean and SD of the achieved target-muscle force
  and of the normalized EMG, the RMS force error (N and % of the mean desired force), the
  one-tailed t-tests between sets (each pair named by set number and profile) and the
  direct-vs-indirect spread; per session and, for a batch, pooled over all sessions ("all
  subjects", Fig. 30). Only the extension strokes are scored (the eccentric/flexion phase
  is not), which every set table says.
- Sessions of different protocols (their planned sets differ: number, profile, mode,
  profile parameters or range of motion of a set, :func:`protocol_groups`) are reported
  as separate groups, each pooled over its own sessions; within a group, too, a set is
  pooled only with the same set of other sessions.
- ``summary.json``: the same numbers, machine-readable: ``{"format": "exoapp-report",
  "version": 1, "sessions": [{"name", "directory", "complete", "problems", "protocol",
  "target_muscle", "perturbed", "outcome", "ended_cleanly", "faults": [{"cause",
  "message", "t_s"}], "alarm", "sets_planned", "sets_not_run", "sets_without_samples",
  "sets_incomplete", "sets",
  "ttests", "pairs_basis", "direct_indirect"}], "groups": [{"protocol", "sessions",
  "combined"}], "combined": {...}, "figures": [...]}``; ``combined`` (the sets, t-tests
  and direct/indirect keys, ``n_sessions``, ``protocol``) is the only group's pool, None
  when the sessions are of several protocols (then see ``groups``); it equals the only
  session's numbers for a single session. Keys of a set, t-test and direct/indirect
  entry: see :mod:`exoapp.session.analysis`; of the outcome: :mod:`exoapp.session.outcome`.
  ``perturbation`` (None unless a virtual subject's true model was perturbed): nominal vs
  perturbed sessions' errors and spread, :mod:`exoapp.session.perturbation`; report.md
  then has a "Model perturbations" section.
- PNG figures (matplotlib, Agg; :mod:`exoapp.session.report_figures`), per session (in
  ``<out>/<session>/`` for a batch) and pooled (``*_all.png``, batch only; with several
  protocols ``*_all_<protocol>.png`` per protocol of more than one session):
  ``force_by_set``: desired vs achieved target force over the knee angle, one panel a set;
  ``emg_by_angle``: normalized EMG over the range of motion per set (Fig. 31);
  ``emg_by_set``: mean EMG and achieved force per set, SD error bars (Fig. 27-30);
  ``direct_indirect``: spread of EMG and force, and force over angle, direct vs indirect
  (Fig. 33-34), when a profile was run in both modes.
  Knee angles are plotted as in the thesis: 0 rad = knee bent 90 degrees (knee + pi/2).
  The figures of a previous report in the output directory (its summary.json's
  ``figures``, only those) are removed, so ``--no-figures`` leaves none stale.

The new report is written into a staging folder in the output directory
(``.exoapp-report-staging``) and only once it is whole replaces the old one there (its
figures removed, each new file moved in, ``summary.json`` last; signals held meanwhile):
a Ctrl-C or a full disk while the report is drawn leaves the previous report as it was
(it deleted the old figures first: the old report.md then pointed at missing files).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from exoapp.errors import InputError
from exoapp.session import perturbation
from exoapp.session.analysis import analyze
from exoapp.session.batch_signals import signals_deferred
from exoapp.session.extract import SetData, extract_sets, planned_keys, target_muscle
from exoapp.session.manifest import jsonable
from exoapp.session.outcome import session_outcome
from exoapp.session.report_figures import figures as draw_figures
from exoapp.session.report_md import markdown
from exoapp.session.samples import (MANIFEST_FILE, SAMPLES_FILE, is_session_dir,
                                    read_session)

__all__ = ["find_sessions", "write_report", "protocol_groups"]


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


def _protocol_name(s) -> str:
    proto = s.manifest.get("protocol")
    name = proto.get("name") if isinstance(proto, dict) else None
    return str(name) if name else "unnamed protocol"


def protocol_groups(sessions, extracted) -> list[tuple[str, list[int]]]:
    """The sessions (their positions) by protocol: sessions whose protocols planned the
    same sets (:func:`exoapp.session.extract.planned_keys`: number, profile, mode,
    parameters, range of motion of every set) form one group, in the order they come;
    ``(label, members)``, the label the protocol's name (made unique)."""
    keyed: dict[tuple, list[int]] = {}
    for i, (s, sets) in enumerate(zip(sessions, extracted)):
        k = planned_keys(s)
        keyed.setdefault(tuple(k) if k is not None else tuple(d.key for d in sets),
                         []).append(i)
    members = list(keyed.values())
    names = [_protocol_name(sessions[g[0]]) for g in members]
    out = []
    for k, (name, g) in enumerate(zip(names, members)):
        if names.count(name) > 1:
            name = f"{name} (variant {names[:k + 1].count(name)}: other sets)"
        out.append((name, g))
    return out


def _refuse_session_dir(out: Path, label: str) -> None:
    if out.is_dir() and is_session_dir(out):
        held = [n for n in (MANIFEST_FILE, SAMPLES_FILE) if (out / n).exists()]
        raise InputError(f"{label} {out}: a session directory (it holds "
                         f"{' and '.join(held)}): a session directory is data, the report "
                         f"is not written into it; give another directory (the default is "
                         f"SESSION/report)")


def _remove_old_figures(out: Path) -> list[str]:
    """Delete the figures a previous exoapp report in ``out`` wrote (its summary.json's
    ``figures``; nothing else, nothing outside ``out``), and the per-session folders they
    leave empty; returns what was removed."""
    try:
        old = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return []
    if not isinstance(old, dict) or old.get("format") != "exoapp-report":
        return []
    root, removed = out.resolve(), []
    for rel in old.get("figures") or []:
        if not isinstance(rel, str) or not rel.endswith(".png"):
            continue
        p = (out / rel).resolve()
        if root not in p.parents or not p.is_file():
            continue
        try:
            p.unlink()
        except OSError:
            continue
        removed.append(rel)
        parent = p.parent
        while parent != root:           # a batch's per-session folder, if now empty
            try:
                parent.rmdir()
            except OSError:
                break
            parent = parent.parent
    return removed


def write_report(path, out_dir=None, *, pairs=None, bins: int = 15,
                 equal_var: bool = True, figures: bool = True,
                 pairs_label: str = "pairs", out_label: str = "out_dir") -> dict:
    """Write the report of the session(s) at ``path`` into ``out_dir``; returns the
    summary (also written as ``summary.json``). Explicit ``pairs`` must name two different
    sets that ran in at least one session (:class:`InputError` naming ``pairs_label``
    otherwise, before any output); ``out_dir`` must not be a session directory
    (:class:`InputError` naming ``out_label``). The figures of a previous report in
    ``out_dir`` are removed first (a report without figures leaves none that are stale)."""
    dirs = find_sessions(path)
    out = Path(out_dir) if out_dir is not None else Path(path) / "report"
    _refuse_session_dir(out, out_label)
    sessions = [read_session(d) for d in dirs]   # a damaged one fails before any output
    extracted = [extract_sets(s) for s in sessions]
    if pairs is not None:
        _check_pairs(pairs, {d.index for sets in extracted for d in sets}, path, pairs_label)
    batch = len(dirs) > 1 or Path(path).resolve() != dirs[0].resolve()
    groups = protocol_groups(sessions, extracted)
    label_of = {i: label for label, members in groups for i in members}
    per_session = []
    pert: dict[str, list] = {"nominal": [], "perturbed": []}
    for i, (s, sets) in enumerate(zip(sessions, extracted)):
        flag = perturbation.is_perturbed(s.manifest)
        if flag is not None:
            pert["perturbed" if flag else "nominal"].append((s.manifest, sets))
        res = analyze(sets, pairs, bins, equal_var)
        res.update(name=s.name, directory=str(s.directory), complete=s.complete,
                   target_muscle=target_muscle(s), n_rows=len(s), perturbed=flag,
                   problems=list(s.problems), protocol=label_of[i])
        res.update(session_outcome(s))
        per_session.append(res)
    pooled_groups, group_out = [], []
    for label, members in groups:
        pooled = SetData.pool_sessions(extracted[i] for i in members)
        comb = analyze(pooled, pairs, bins, equal_var)
        comb.update(n_sessions=len(members), protocol=label)
        pooled_groups.append(pooled)
        group_out.append({"protocol": label, "sessions": [sessions[i].name for i in members],
                          "combined": comb})
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    stage = out / STAGING
    committed = False
    try:
        shutil.rmtree(stage, ignore_errors=True)        # a killed run's
        stage.mkdir()
        summary = _write(stage, path, batch, figures, sessions, extracted, per_session,
                         groups, pooled_groups, group_out, pert, pairs, bins, equal_var)
        with signals_deferred():        # the swap is not cut in half (raised after it)
            _commit(stage, out, summary["figures"])
            committed = True
        return summary
    except BaseException:       # Ctrl-C, a full disk: the old report stays as it was, and
        if made and not committed:      # no half report is left in a new folder (a
            shutil.rmtree(out, ignore_errors=True)  # signal held over the swap: kept)
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)


#: the folder in the output directory the new report is written into first
STAGING = ".exoapp-report-staging"


def _commit(stage: Path, out: Path, figures: list[str]) -> None:
    """The whole report in ``stage`` replaces the one in ``out``: the old figures go,
    the new files move in (each a rename within ``out``), summary.json last."""
    _remove_old_figures(out)
    for rel in [*figures, "report.md", "summary.json"]:
        dest = out / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        (stage / rel).replace(dest)


def _write(out, path, batch, figures, sessions, extracted, per_session, groups,
           pooled_groups, group_out, pert, pairs, bins, equal_var) -> dict:
    fig_files: list[str] = []
    if figures:
        for s, sets, res in zip(sessions, extracted, per_session):
            fig_files += draw_figures(sets, res, out / s.name if batch else out, "", out)
        for k, (pooled, g) in enumerate(zip(pooled_groups, group_out)):
            if batch and len(groups) == 1:
                fig_files += draw_figures(pooled, g["combined"], out, "_all", out)
            elif len(g["sessions"]) > 1:        # a protocol's pool; one session: its own
                slug = re.sub(r"[^A-Za-z0-9]+", "_", g["protocol"]).strip("_") or str(k + 1)
                fig_files += draw_figures(pooled, g["combined"], out, f"_all_{slug}", out)
    target = per_session[0]["target_muscle"] if per_session else None
    cmp = perturbation.compare(pert, lambda sets: analyze(sets, pairs, bins, equal_var),
                               target)
    summary = {"format": "exoapp-report", "version": 1, "input": str(path),
               "sessions": per_session,
               "combined": group_out[0]["combined"] if len(group_out) == 1 else None,
               "groups": group_out, "figures": fig_files, "perturbation": cmp}
    summary = jsonable(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False)
                                      + "\n", encoding="utf-8")
    (out / "report.md").write_text(markdown(summary, batch), encoding="utf-8")
    return summary


def _check_pairs(pairs, ran: set[int], path, label: str) -> None:
    for a, b in pairs:
        if a == b:
            raise InputError(f"{label} {a}-{b}: a set compared with itself; give two "
                             f"different sets")
        missing = [i for i in (a, b) if i not in ran]
        if missing:
            have = ", ".join(str(i) for i in sorted(ran)) or "none with tracking samples"
            raise InputError(f"{label} {a}-{b}: set {missing[0]} has no tracking samples in "
                             f"{path} (not run, or its samples lost; sets with samples: "
                             f"{have})")
