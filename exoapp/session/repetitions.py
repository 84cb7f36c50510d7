"""Counting repetitions in TRACK.

A repetition is counted when the knee has covered at least :data:`REACH_FRACTION` of the
set's range (from its start, ``range_rad[0]``) and come back to within
:data:`EDGE_TOL_RAD` of the start; the repetition clock then restarts. A repetition that
takes longer than the timeout is overdue (the session faults with cause ``stall``: the
subject is blocked or has stopped).
"""

from __future__ import annotations

EDGE_TOL_RAD = 0.04          # how close to the start counts as "back"
REACH_FRACTION = 0.8         # a repetition reaches at least this fraction of the range


class RepetitionCounter:
    """Repetition detection from the knee angle (see the module doc)."""

    def __init__(self, timeout_s: float = 60.0):
        self.timeout_s = timeout_s
        self.reached_end = False     # this repetition has reached the far end
        self.t0_s = 0.0              # when this repetition started

    def start(self, t_s: float) -> None:
        """A repetition starts at ``t_s`` (entering TRACK)."""
        self.reached_end = False
        self.t0_s = t_s

    def update(self, t_s: float, knee_rad: float, lo_rad: float, hi_rad: float) -> bool:
        """Advance with the knee at ``knee_rad`` (finite) over the range ``lo_rad`` ..
        ``hi_rad``; True when a repetition completed now (the next one starts)."""
        if not self.reached_end:
            if knee_rad >= lo_rad + REACH_FRACTION * (hi_rad - lo_rad):
                self.reached_end = True
        elif knee_rad <= lo_rad + EDGE_TOL_RAD:
            self.start(t_s)
            return True
        return False

    def overdue(self, t_s: float) -> bool:
        """The current repetition has taken longer than the timeout."""
        return t_s - self.t0_s > self.timeout_s
