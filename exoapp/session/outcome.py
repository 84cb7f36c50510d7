"""How a recorded session ended, for the report: outcome, faults, sets not run.

:func:`session_outcome` reads the manifest's ``outcome``, ``ended_cleanly``, ``faults``
(each ``{"cause", "reason"}`` or a string) and ``alarm`` (the recorder's), and compares the
sets the protocol planned (manifest ``sets``) with the samples and the events: a set with
no tracking sample was not run (a fault, a Ctrl-C or a kill before it) - unless the events
have it tracking, then it ran and its samples are lost (the recording cut short); a set
that ran but finished fewer repetitions (``rep_done`` events) than planned is incomplete.
"""

from __future__ import annotations

import numpy as np

from exoapp.session.codes import State
from exoapp.session.extract import reps_done, set_meta
from exoapp.session.samples import SessionData

__all__ = ["session_outcome", "set_ranges_text", "outcome_text"]

_WHAT = {
    "completed": "completed",
    "interrupted": "interrupted (Ctrl-C, a signal or the loss of its console stopped it)",
    "aborted": "aborted (stopped by the operator)",
    "fault": "FAULT (a safety fault stopped it)",
    "timeout": "timeout (it ran into the session's time cap)",
    "calibration_failed": "calibration failed (no set was run)",
    "error": "error (the program failed during it)",
}


def _fault(f) -> dict:
    if isinstance(f, dict):
        out = {"cause": str(f.get("cause") or "fault"),
               "message": str(f.get("reason") or f.get("message") or "")}
        if isinstance(f.get("t_s"), (int, float)):
            out["t_s"] = float(f["t_s"])
        return out
    return {"cause": "error", "message": str(f)}


def session_outcome(s: SessionData) -> dict:
    """``{"outcome", "ended_cleanly", "faults": [{"cause", "message", "t_s"?}], "alarm",
    "sets_planned", "sets_not_run", "sets_without_samples", "sets_incomplete": [{"index",
    "repetitions_done", "repetitions_planned"}]}`` (set numbers 1-based, as the
    report's)."""
    m = s.manifest
    faults = m.get("faults")
    meta = set_meta(s)
    ran: set[int] = set()
    if len(s) and s.has_column("state") and s.has_column("set_index"):
        col = s.column("set_index")[s.column("state") == int(State.TRACK)]
        ran = {int(i) for i in np.unique(col[np.isfinite(col)])}
    tracked = _tracking_on_record(s)
    done = reps_done(s)
    incomplete = []
    for i, info in sorted(meta.items()):
        planned = info.get("repetitions")
        if (i in ran or i in tracked) and done is not None and isinstance(planned, int) \
                and done.get(i, 0) < planned:
            incomplete.append({"index": i, "repetitions_done": done.get(i, 0),
                               "repetitions_planned": planned})
    return {
        "outcome": str(m.get("outcome") or "unknown"),
        "ended_cleanly": bool(m.get("ended_cleanly")),
        "faults": [_fault(f) for f in faults] if isinstance(faults, list) else [],
        "alarm": m.get("alarm") if isinstance(m.get("alarm"), str) else None,
        "sets_planned": sorted(meta),
        "sets_not_run": [i for i in sorted(meta) if i not in ran and i not in tracked],
        "sets_without_samples": [i for i in sorted(meta) if i not in ran and i in tracked],
        "sets_incomplete": incomplete,
    }


def _tracking_on_record(s: SessionData) -> set[int]:
    """Set numbers (1-based) the events show tracking (a transition into TRACK)."""
    out = set()
    for e in s.events or []:
        if isinstance(e, dict) and e.get("kind") == "transition" and e.get("dest") == "track":
            try:
                out.add(int(e.get("set_index")) + 1)
            except (TypeError, ValueError):
                pass
    return out


def set_ranges_text(indices) -> str:
    """[2, 3, 4, 7] -> "sets 2-4, 7"; [5] -> "set 5"."""
    idx = sorted(indices)
    runs: list[list[int]] = []
    for i in idx:
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    text = ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)
    return ("sets " if len(idx) > 1 else "set ") + text


def outcome_text(o: dict) -> str:
    """One line: how the session ended, its faults, the sets not run or cut short."""
    open_ = o["outcome"] == "running" and not o["ended_cleanly"]
    if open_:   # a report can be made of a session still being recorded
        what = ("not ended: still recording, or the process was killed or crashed "
                "(outcome 'running' on record)")
    else:
        what = _WHAT.get(o["outcome"], o["outcome"])
    parts = [f"outcome {what}"]
    for f in o["faults"]:
        at = f" at {f['t_s']:.3f} s" if "t_s" in f else ""
        parts.append(f"fault {f['cause']}{at}: {f['message']}" if f["message"]
                     else f"fault {f['cause']}{at}")
    if o.get("alarm"):
        parts.append(f"recorder alarm: {o['alarm']}")
    if o["sets_not_run"]:
        parts.append(f"{set_ranges_text(o['sets_not_run'])} not run{' (yet)' if open_ else ''}"
                     f" (of {len(o['sets_planned'])} planned)")
    if o.get("sets_without_samples"):
        lost = o["sets_without_samples"]
        parts.append(f"{set_ranges_text(lost)} ran but {'its' if len(lost) == 1 else 'their'}"
                     f" tracking samples are not in the recording (cut short)")
    for e in o["sets_incomplete"]:
        parts.append(f"set {e['index']}: {e['repetitions_done']} of "
                     f"{e['repetitions_planned']} repetitions finished")
    return "; ".join(parts)
