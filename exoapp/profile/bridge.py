"""Adapters from a profile to the simpler shapes other parts of exoapp consume.

:func:`bank_source` serves ``exoapp bank build --profile``: the force bank is a table over
(knee angle, knee velocity), so it takes a profile as a function of those two only. The
time in the repetition is derived as in :func:`exoapp.profile.check.check_profile` (a
repetition extends from the low end of the range of motion and returns); a profile that
depends on the repetition or set index cannot be banked and is refused (a Python profile,
whose dependencies are unknown, is banked at repetition 0 of set 0).
"""

from __future__ import annotations

import hashlib
import inspect
from pathlib import Path
from typing import Callable

from exoapp.errors import ProfileError
from exoapp.profile.api import Profile, ProfileState
from exoapp.profile.registry import load_profile

__all__ = ["bank_source", "profile_digest", "state_at"]


def state_at(profile: Profile, knee_rad: float, knee_velocity_rad_s: float,
             repetition: int = 0, set_index: int = 0) -> ProfileState:
    """The state of a steady repetition at this knee angle and velocity."""
    lo, hi = profile.rom_rad
    v = knee_velocity_rad_s
    if v > 0:
        t = max(knee_rad - lo, 0.0) / v
    elif v < 0:
        t = (hi - lo) / -v + max(hi - knee_rad, 0.0) / -v
    else:
        t = 0.0
    return ProfileState(knee_rad, v, t, repetition, set_index)


def profile_digest(profile: Profile, params=None) -> str:
    """Stable digest of what defines the profile: its source (the sha256 of the file it was
    loaded from, :attr:`~exoapp.profile.api.Profile.source_sha256`; else of its file now,
    or of its class source), name and parameter values."""
    from exoapp.optimize.bank import digest_of

    sha = profile.source_sha256
    if sha is None:
        src = b""
        origin = Path(str(profile.origin).split(":")[0])
        if origin.is_file():
            src = origin.read_bytes()
        else:
            try:
                src = inspect.getsource(type(profile)).encode()
            except (OSError, TypeError):
                src = profile.name.encode()
        sha = hashlib.sha256(src).hexdigest()
    return digest_of({"profile": profile.name, "source_sha256": sha,
                      "params": dict(profile.param_values(params))})


def bank_source(name_or_path: str, muscle: str, model=None, params=None
                ) -> tuple[Callable[[float, float], float], str, str]:
    """(force(knee_rad, knee_velocity_rad_s) -> N, profile name, digest) for a force bank."""
    names = model.names if model is not None else None
    profile = load_profile(name_or_path, muscle_names=names)
    if tuple(profile.muscles) != (muscle,):
        raise ProfileError(f"profile '{profile.name}' targets {', '.join(profile.muscles)}, "
                           f"not {muscle}", file=profile.origin)
    uses = profile.uses()
    if uses is not None and uses & {"rep", "set"}:
        raise ProfileError(f"profile '{profile.name}' changes across repetitions or sets: a "
                           "force bank is indexed by knee angle and velocity only",
                           file=profile.origin)
    pvals = profile.param_values(params)

    def force(knee_rad: float, knee_velocity_rad_s: float) -> float:
        return profile.desired(state_at(profile, knee_rad, knee_velocity_rad_s),
                               pvals).force_N

    return force, profile.name, profile_digest(profile, params)
