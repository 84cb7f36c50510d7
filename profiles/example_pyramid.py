"""Example Python profile: the force changes across repetitions (a pyramid) and eases in at
the start of each repetition.

Repetition r of a set of n gets ``low_N + (peak_N - low_N) * (1 - |2 r / (n - 1) - 1|)``:
low at the first and last repetition, peak in the middle. In each repetition the force
ramps in smoothly over the first ``ease_s`` seconds, so a start is never a jerk.

A Python profile is a class deriving from exoapp.profile.api.Profile with declarations as
class attributes and a ``_force(state, params)`` method; see docs/profiles.md.
"""

import math

from exoapp.profile.api import Profile, ProfileParam


class PyramidProfile(Profile):
    name = "example_pyramid"
    title = "Example: rectus femoris pyramid over the repetitions of a set"
    description = __doc__
    muscles = ("rectus_femoris",)
    rom_rad = (-math.pi / 2, -math.pi / 4)
    max_velocity_rad_s = math.radians(45)
    repetitions = 9
    sets = 2
    params = (
        ProfileParam("low_N", "N", (50.0, 400.0), 200.0, "first and last repetition"),
        ProfileParam("peak_N", "N", (100.0, 600.0), 450.0, "middle repetition"),
        ProfileParam("ease_s", "s", (0.0, 2.0), 0.5, "ease-in time at each start"),
    )

    def _force(self, state, p):
        n = self.repetitions
        x = 1.0 - abs(2.0 * state.repetition / (n - 1) - 1.0) if n > 1 else 1.0
        level = p["low_N"] + (p["peak_N"] - p["low_N"]) * x
        if p["ease_s"] > 0.0 and state.time_s < p["ease_s"]:
            u = state.time_s / p["ease_s"]
            level *= 0.5 + 0.5 * u * u * (3.0 - 2.0 * u)  # from half force, smoothly
        return level
