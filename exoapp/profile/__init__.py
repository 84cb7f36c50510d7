"""Muscle-profile plugins: what force the target muscle should carry at each state.

* :mod:`~exoapp.profile.api` -- :class:`ProfileState`, :class:`ProfileParam`,
  :class:`DesiredForce`, the :class:`Profile` base class;
* :mod:`~exoapp.profile.expr` -- the safe formula evaluator of declarative profiles;
* :mod:`~exoapp.profile.declarative` -- TOML profiles (formula or table of points);
* :mod:`~exoapp.profile.registry` -- discovery (profile directories, entry points);
* :mod:`~exoapp.profile.check` -- the feasibility check (:func:`check_profile`), which a
  session runs before it accepts a profile; :mod:`~exoapp.profile.preview` and
  :mod:`~exoapp.profile.plot` -- the preview curves and figure.

Layering: this package imports :mod:`exoapp.model` and :mod:`exoapp.optimize` only. The
guide for physiologists is ``docs/profiles.md``.
"""

from exoapp.profile.api import (DesiredForce, Profile, ProfileInfo, ProfileParam,
                                ProfileState)
from exoapp.profile.check import CheckPoint, CheckReport, check_profile
from exoapp.profile.registry import discover, load_profile

__all__ = ["DesiredForce", "Profile", "ProfileInfo", "ProfileParam", "ProfileState",
           "CheckPoint", "CheckReport", "check_profile", "discover", "load_profile"]
