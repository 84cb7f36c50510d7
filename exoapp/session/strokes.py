"""Extension strokes within a recorded repetition, and those that turned back short.

A person may start a stroke, stop short of the range end, go back and start it again: the
session counts one repetition (:mod:`exoapp.session.repetitions`: the knee reached
:data:`~exoapp.session.repetitions.REACH_FRACTION` of the range once, and came back), but
its samples hold two extensions over the first part of the range. The report scores the
one that went on to the end and leaves out - and counts - the one that turned back.

A stroke is a rise of the knee angle by more than :data:`~exoapp.session.repetitions.
EDGE_TOL_RAD` from a valley to the following peak (that much hysteresis, so the direction
estimate's flicker at a reversal or a seal's stick-slip is no turn); it *turned back
short* if its peak is below the repetition's reach (``lo + REACH_FRACTION (hi - lo)``)
and it comes before the repetition's first stroke that reaches it (bumps of the return to
flexion, or a short push after the full stroke, are not "started again": they stay in).
"""

from __future__ import annotations

import numpy as np

from exoapp.session.repetitions import EDGE_TOL_RAD, REACH_FRACTION

__all__ = ["extension_strokes", "turned_back_strokes"]


def extension_strokes(knee_rad, hysteresis_rad: float = EDGE_TOL_RAD) -> list[tuple[int, int]]:
    """(valley, peak) sample indices of each extension stroke in ``knee_rad`` (finite
    values; see the module doc), in order."""
    k = np.asarray(knee_rad, dtype=float).tolist()
    out: list[tuple[int, int]] = []
    lo_i = hi_i = 0
    rising = False
    for i, x in enumerate(k):
        if not rising:
            if x < k[lo_i]:
                lo_i = i
            elif x - k[lo_i] > hysteresis_rad:
                rising, hi_i = True, i
        elif x > k[hi_i]:
            hi_i = i
        elif k[hi_i] - x > hysteresis_rad:
            out.append((lo_i, hi_i))
            rising, lo_i = False, i
    if rising:
        out.append((lo_i, hi_i))
    return out


def turned_back_strokes(knee_rad: np.ndarray, rep_id: np.ndarray, finished: np.ndarray,
                        set_index: np.ndarray, ranges: dict, default_range) -> np.ndarray:
    """Per sample: an id (>= 0, unique over the session) of the turned-back stroke it
    belongs to (valley to peak), else -1; only the finished repetitions (``rep_id >= 0``
    and ``finished``) are looked at. ``ranges``: set number -> (lo, hi) rad."""
    out = np.full(np.asarray(knee_rad).size, -1, dtype=int)
    n = 0
    for r in np.unique(rep_id[(rep_id >= 0) & finished]):
        ix = np.flatnonzero(rep_id == r)
        ix = ix[np.isfinite(knee_rad[ix])]
        if ix.size < 3 or not np.isfinite(set_index[ix[0]]):
            continue
        lo, hi = ranges.get(int(set_index[ix[0]]), default_range)
        reach = lo + REACH_FRACTION * (hi - lo)
        for a, b in extension_strokes(knee_rad[ix])[:-1]:    # the last one stays in
            if knee_rad[ix[b]] >= reach:        # the full stroke: what follows stays in
                break
            out[ix[a]:ix[b] + 1] = n
            n += 1
    return out
