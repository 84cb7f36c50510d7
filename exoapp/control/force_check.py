"""The load cell against the chamber pressures: a dead or disconnected load cell.

The supervisor's force limit reads the load cell, and so does a force controller: a load
cell that reads about nothing while the cylinder pushes (a broken cable, a dead bridge
supply: a DAQ's open input reads 0 V, i.e. 0 N) lets the controller open the valve until
the supply's full force is on the leg, unseen. The chamber pressures give the same force
another way: ``F_p = p_a A_a - p_b A_b - p_atm A_rod`` (the rod's side at atmosphere, as
in the cylinder model, exoapp/model/device.py), and the load cell reads
``F_p`` less the seals' friction and the piston's inertia. So the two may differ by at most

    ``force_mismatch_N + force_mismatch_frac |F_p| + force_mismatch_N_s_m |v_rod|``

(:class:`~exoapp.control.safety_limits.SafetyLimits`; for a device: the seals' breakaway
force, 1 % of range error on each pressure sensor over the piston, 5x the load cell's
noise and 50 N; a quarter of the force for the line pressure drop of a fast flow and the
scale errors; the seals' viscous friction) - for longer than ``force_mismatch_s`` (10 ms in
a session or calibration) this is a ``force_mismatch`` fault (either sensor is wrong: a
dead pressure sensor gives it too). Not checked within ``end_margin_m`` (15 mm) of the rod
limits, which lie 5 mm beyond the stroke: 10 mm from each end, where the end cap, not the
load cell, takes the chamber force. Not in the valve calibration either (the rod held:
a clamp between the cylinder and the load cell takes the force).

In the simulated Table 4 sessions (sim_rig_pfc, whose bound is 220 N + 25 %) the two differ
by 20 N (median), 90 N at the 99.9th percentile and 116 N at most, and by more than 17 N
for no 0.2 s together. On a real rig the bound is the data sheets' (check it there: the
pressure taps' place in the lines matters).
"""

from __future__ import annotations

import math

__all__ = ["ForceCheck"]


class ForceCheck:
    """The load cell against the pressures (see the module doc); one per supervisor."""

    def __init__(self, limits) -> None:
        self.limits = limits            # frozen: what a tick needs is taken out once
        self._areas = limits.chamber_areas_m2
        self._atm_rod_N = limits.atmosphere_Pa * self._areas[2]
        m = limits.end_margin_m
        self._lo_m = -math.inf if limits.rod_min_m is None else limits.rod_min_m + m
        self._hi_m = math.inf if limits.rod_max_m is None else limits.rod_max_m - m
        self._bound = (limits.force_mismatch_N, limits.force_mismatch_frac,
                       limits.force_mismatch_N_s_m)
        self._since = math.nan

    def update(self, s, rod_velocity_m_s: float) -> tuple[str, str] | None:
        """A ``force_mismatch`` (cause, message) once the sample ``s`` and those before it
        disagreed for ``force_mismatch_s``, else None."""
        if not self._lo_m < s.rod_position_m < self._hi_m:
            self._since = math.nan          # at an end: the cap takes the chamber force
            return None
        a_a, a_b, _ = self._areas
        f_p = s.pressure_a_Pa * a_a - s.pressure_b_Pa * a_b - self._atm_rod_N
        n, frac, viscous = self._bound
        bound = n + frac * abs(f_p) + viscous * abs(rod_velocity_m_s)
        if abs(f_p - s.force_N) <= bound:
            self._since = math.nan
            return None
        t0 = self._since
        if t0 != t0:                        # NaN: starts now
            self._since = s.t_s
            return None
        if s.t_s - t0 < self.limits.force_mismatch_s:
            return None
        return "force_mismatch", (
            f"channel 'force_N' reads {s.force_N:.0f} N but the chamber pressures give "
            f"{f_p:.0f} N (beyond +-{bound:.0f} N for {s.t_s - t0:.2f} s): a dead or "
            f"disconnected load cell, or a wrong pressure sensor")
