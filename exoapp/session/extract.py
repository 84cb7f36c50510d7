"""Which samples the report analyses, what makes two sets "the same set", and pooling.

Which samples: the tracking samples (``state == State.TRACK``) of each set within the
set's range of motion (its ``range_rad`` in the manifest's protocol, else -pi/2..-pi/4; the
knee angle as the controller estimated it); if a set has extending samples
(``direction == +1``) only those count, the knee extension from -pi/2 to -pi/4 being the
exercise (the return to flexion, an eccentric profile's flexion phase included, is not
scored); a repetition that never finished (no ``rep_done`` transition on record for it:
the session stopped, faulted or was killed during it) is left out and counted
(``unfinished_reps_left_out``), and so is a stroke that turned back short of the range end
and was started again within its repetition (:mod:`exoapp.session.strokes`;
``turned_back_strokes_left_out``): the stroke that went on to the end is scored. Which
signals, for the target muscle ``m`` (manifest ``target_muscle``, else
``protocol.target_muscle``, else the only EMG muscle, else ``rectus_femoris``): desired
force ``desired_muscle_force_N``; achieved force ``f_true_<m>`` (the virtual subject's)
where recorded and finite, else the controller model's prediction
``predicted_muscle_force_N``; EMG ``emg_env_<m>`` (normalized to MVC).

The same set (:attr:`SetData.key`, :func:`planned_keys`): the set number, the profile, the
mode, the profile's parameters and the range of motion all agree. Only the same set of
different sessions is pooled (:meth:`SetData.pool_sessions`): two protocols whose set 2
differs (``table4_set3`` here, ``example_eccentric`` there) keep two set-2 entries.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from exoapp.session.codes import Direction, Mode, State
from exoapp.session.protocol_spec import custom_label
from exoapp.session.samples import SessionData
from exoapp.session.strokes import turned_back_strokes

__all__ = ["SetData", "target_muscle", "extract_sets", "planned_keys", "set_key",
           "KNEE_RANGE_RAD"]

KNEE_RANGE_RAD = (-math.pi / 2, -math.pi / 4)


def set_key(index: int, profile, mode: str, parameters, range_rad) -> tuple:
    """What identifies a set across sessions (hashable; equal only for the same set)."""
    params = json.dumps(parameters or {}, sort_keys=True, default=str)
    lo, hi = range_rad
    return (int(index), None if profile is None else str(profile), str(mode), params,
            (round(float(lo), 9), round(float(hi), 9)))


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
    #: repetitions left out because they did not finish within the recorded samples (the
    #: session was stopped, faulted or killed during them, or the recording is cut short)
    unfinished_reps: int = 0
    #: the profile's parameters as run (manifest ``sets[].parameters``)
    parameters: dict = field(default_factory=dict)
    #: the protocol's own label of the set ("" if it gave none; not part of :attr:`key`)
    label: str = ""
    #: which pooled session each sample came from (an index into :attr:`origins`; None:
    #: all of them from ``origins[0]``, one session's set)
    session: np.ndarray | None = None
    #: the sessions the samples came from (their directories; ``("",)`` if not known)
    origins: tuple[str, ...] = ("",)
    #: extension strokes left out because they turned back short of the range end and
    #: were started again in the same repetition (:mod:`exoapp.session.strokes`)
    turned_back_strokes: int = 0

    def by_session(self) -> list[tuple[str, np.ndarray]]:
        """(origin, sample indices) of each session pooled here (one for one session)."""
        if self.session is None or self.session.size == 0:
            return [(self.origins[0], np.arange(self.angle.size))]
        return [(self.origins[int(k)], np.flatnonzero(self.session == k))
                for k in np.unique(self.session)]

    def session_slices(self) -> list[np.ndarray]:
        """The sample indices of each session pooled here (one entry for one session)."""
        return [ix for _o, ix in self.by_session()]

    @property
    def key(self) -> tuple:
        """See :func:`set_key`: sets of different sessions pool only if their keys agree."""
        return set_key(self.index, self.profile, self.mode, self.parameters, self.range_rad)

    @staticmethod
    def pool_sessions(sessions) -> list["SetData"]:
        """Each set's data pooled over sessions (lists of SetData), in set order: only the
        same set (:attr:`key`) is pooled, so one set number can give several entries."""
        by: dict[tuple, list] = {}
        for sets in sessions:
            for d in sets:
                by.setdefault(d.key, []).append(d)
        return [SetData.pool(v) for _, v in sorted(by.items(), key=lambda kv: _order(kv[0]))]

    @staticmethod
    def pool(parts: list["SetData"]) -> "SetData":
        """The parts (the same set of several sessions, :attr:`key`) as one set."""
        if len({p.key for p in parts}) > 1:
            raise ValueError("pool: the parts are not the same set (index, profile, mode, "
                             "parameters, range of motion)")
        reps, offset, sess, origins = [], 0, [], []
        for p in parts:
            reps.append(p.rep + offset)
            offset += int(p.rep.max()) + 1 if p.rep.size else 0
            own = np.zeros(p.angle.size, dtype=int) if p.session is None else p.session
            where = []
            for o in p.origins:   # the same origin in two parts: one session
                if o not in origins:
                    origins.append(o)
                where.append(origins.index(o))
            sess.append(np.asarray(where, dtype=int)[own] if own.size else own)
        cat = np.concatenate
        srcs = {p.achieved_source for p in parts}
        return SetData(parts[0].index, parts[0].profile, parts[0].mode,
                       cat([p.angle for p in parts]), cat([p.desired for p in parts]),
                       cat([p.achieved for p in parts]), cat([p.emg for p in parts]),
                       cat(reps), srcs.pop() if len(srcs) == 1 else "mixed",
                       parts[0].range_rad, sum(p.unfinished_reps for p in parts),
                       dict(parts[0].parameters), parts[0].label, cat(sess), tuple(origins),
                       sum(p.turned_back_strokes for p in parts))


def _order(key: tuple):
    return (key[0], key[1] or "", key[2], key[3], key[4])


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


def _label_of(info: dict) -> str:
    given = info.get("label_given")
    return custom_label(info.get("label"), given if isinstance(given, bool) else None)


def set_meta(s: SessionData) -> dict[int, dict]:
    """Set number (1-based) -> the manifest's ``sets`` entry (profile, mode, ...)."""
    out = {}
    for e in s.manifest.get("sets") or []:
        if isinstance(e, dict) and "index" in e:
            try:
                out[int(e["index"])] = e
            except (TypeError, ValueError):
                continue
    return out


def reps_done(s: SessionData) -> dict[int, int] | None:
    """Set number (1-based, as the samples count) -> repetitions finished (its
    ``rep_done`` transitions since the set last (re)started: an operator reset after a
    fault restarts the interrupted set from its first repetition); None when the session
    has no events to tell."""
    events = s.events or []
    if not any(isinstance(e, dict) and e.get("kind") == "transition" for e in events):
        return None
    out: dict[int, int] = {}
    ended: set[int] = set()     # sets that reached their REST: a reset restarts none of them
    for e in events:
        if not (isinstance(e, dict) and e.get("kind") == "transition"):
            continue
        trig = e.get("trigger")
        if trig not in ("rep_done", "reset"):
            continue
        try:
            k = int(e.get("set_index")) + 1
        except (TypeError, ValueError):
            continue
        if trig == "rep_done":
            out[k] = out.get(k, 0) + 1
            if e.get("dest") == "rest":
                ended.add(k)
        elif k not in ended:
            out[k] = 0
    return out


def repetition_ids(s: SessionData) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: (an id of its repetition, whether that repetition was finished).

    A repetition is a run of consecutive TRACK samples of one set and ``rep_index``. It
    is finished when tracking next goes on with a later repetition of the set or the
    set's REST follows; not when the next tracking redoes it (resumed after a pause),
    starts the set again (after an operator reset) or never comes (a fault, the end of
    the recording). Ids are unique over the session: a redone repetition or a restarted
    set gets new ids, never the interrupted attempt's (whose strokes were merged into
    them). -1 outside TRACK."""
    st = s.column("state")
    n = st.size
    ids = np.full(n, -1, dtype=int)
    finished = np.zeros(n, dtype=bool)
    if not n:
        return ids, finished
    si = np.nan_to_num(s.column("set_index"), nan=-1.0)
    ri = (np.nan_to_num(s.column("rep_index"), nan=-1.0) if s.has_column("rep_index")
          else np.zeros(n))
    track = st == int(State.TRACK)
    change = np.ones(n, dtype=bool)
    change[1:] = (track[1:] != track[:-1]) | (si[1:] != si[:-1]) | (ri[1:] != ri[:-1])
    starts = np.flatnonzero(change)
    ends = np.append(starts[1:], n)
    rest = st == int(State.REST)
    # the runs of samples; of each TRACK run, the next TRACK or REST run decides
    runs = [(a, b) for a, b in zip(starts, ends)]
    later = [i for i, (a, _) in enumerate(runs) if track[a] or rest[a]]
    for k, (i, j) in enumerate(zip(later, later[1:] + [None])):
        a, b = runs[i]
        if not track[a]:
            continue
        ids[a:b] = k
        if j is not None:
            c = runs[j][0]
            finished[a:b] = si[c] == si[a] and (rest[c] or ri[c] > ri[a])
    return ids, finished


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


def _mode_of(info: dict) -> str | None:
    try:
        return Mode.parse(info["mode"]).name.lower() if "mode" in info else None
    except (TypeError, ValueError):     # unreadable (a damaged manifest): the samples'
        return None


def _params_of(info: dict) -> dict:
    p = info.get("parameters")
    return dict(p) if isinstance(p, dict) else {}


def planned_keys(s: SessionData) -> list[tuple] | None:
    """The :func:`set_key` of every set the session's protocol planned (its manifest's
    ``sets``), in order; None when the manifest does not list them."""
    meta = set_meta(s)
    if not meta:
        return None
    ranges = _set_ranges(s)
    out = []
    for i, info in sorted(meta.items()):
        prof = info.get("profile")
        out.append(set_key(i, prof, _mode_of(info) or "direct", _params_of(info),
                           ranges.get(i, KNEE_RANGE_RAD)))
    return out


def extract_sets(s: SessionData, target: str | None = None,
                 direction: int | None = int(Direction.EXTENDING)) -> list[SetData]:
    """The tracking samples of each set of session ``s``, by set index."""
    m = target or target_muscle(s)
    track = s.column("state") == int(State.TRACK)
    meta = set_meta(s)
    ranges = _set_ranges(s)
    rep_id, finished = repetition_ids(s)
    set_col = s.column("set_index")
    knee = s.column("knee_angle_rad")
    short = turned_back_strokes(knee, rep_id, finished, set_col, ranges, KNEE_RANGE_RAD)
    out = []
    for idx in np.unique(set_col[track & np.isfinite(set_col)]):
        lo, hi = ranges.get(int(idx), KNEE_RANGE_RAD)
        in_set = track & (set_col == idx)
        if direction is not None and s.has_column("direction"):
            d = s.column("direction") == direction
            if np.any(in_set & d):      # per set: one without direction data stays in
                in_set &= d
        sel = in_set & (knee >= lo - 1e-9) & (knee <= hi + 1e-9)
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
        # repetitions that never finished (a pause, a fault, the end): left out
        keep = finished[sel]
        unfinished = int(np.unique(rep_id[sel][~keep]).size)
        # strokes that turned back short and were redone in their repetition: left out
        turned = short[sel]
        n_turned = int(np.unique(turned[keep & (turned >= 0)]).size)
        keep &= turned < 0
        knee_s, desired, achieved, emg = knee[sel][keep], desired[keep], achieved[keep], \
            emg[keep]
        # 0, 1, ... in the order done (each attempt its own)
        rep = np.unique(rep_id[sel][keep], return_inverse=True)[1].astype(int)
        info = meta.get(int(idx), {})
        mode = _mode_of(info)
        if mode is None and s.has_column("mode"):
            modes = s.column("mode")[in_set]
            modes = modes[np.isfinite(modes)]
            if modes.size:
                mode = Mode(int(round(float(np.median(modes))))).name.lower()
        profile = info.get("profile")
        out.append(SetData(int(idx), None if profile is None else str(profile),
                           mode or "direct", knee_s, desired, achieved, emg, rep, source,
                           (float(lo), float(hi)), unfinished, _params_of(info),
                           _label_of(info), None, (str(s.directory),), n_turned))
    return out
