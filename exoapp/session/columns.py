"""Column names of a session recording (the engine writes these exact names).

Units are in the names (``docs/conventions.md``); integer codes of ``state``, ``mode`` and
``direction`` are in :mod:`exoapp.session.codes`; ``safety_flags`` is the code of the
latched safety fault (0 none, else :func:`exoapp.control.safety.cause_code`: not a
bitmask; docs/recordings.md lists them). Re-exported by :mod:`exoapp.session.recorder`.
"""

from __future__ import annotations

__all__ = ["BASE_COLUMNS", "TRUE_KNEE_COLUMN", "TIMING_COLUMNS", "muscle_force_columns",
           "emg_columns", "session_columns"]

#: per-tick columns every session records, in this order
BASE_COLUMNS = (
    "t_s", "state", "set_index", "rep_index", "direction", "mode",
    "pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m",
    "knee_angle_rad", "knee_velocity_rad_s", "valve_a_V", "valve_b_V",
    "desired_actuator_force_N", "desired_actuator_torque_Nm",
    "desired_muscle_force_N", "predicted_muscle_force_N",
)
#: the virtual subject's true knee angle (simulator backend; NaN on hardware)
TRUE_KNEE_COLUMN = "true_knee_angle_rad"
#: loop timing (loop clock, s) and the safety supervisor's flags (int bitmask)
TIMING_COLUMNS = ("tick_deadline_s", "tick_start_s", "tick_end_s", "safety_flags")


def muscle_force_columns(names, which=("pred", "true")) -> list[str]:
    """``f_pred_<muscle>`` (controller model's prediction) for every muscle, then
    ``f_true_<muscle>`` (the virtual subject's true force; NaN on hardware)."""
    return [f"f_{w}_{m}" for w in which for m in names]


def emg_columns(names) -> list[str]:
    """``emg_raw_<muscle>_V`` (raw electrode voltage) for every electrode muscle, then
    ``emg_env_<muscle>`` (envelope normalized to MVC, 0..1+)."""
    return [f"emg_raw_{m}_V" for m in names] + [f"emg_env_{m}" for m in names]


def session_columns(muscles, emg_muscles) -> list[str]:
    """The full column list of a session recording, in the canonical order: base,
    f_pred_*, f_true_*, true knee angle, emg_raw_*, emg_env_*, timing."""
    return (list(BASE_COLUMNS) + muscle_force_columns(muscles) + [TRUE_KNEE_COLUMN]
            + emg_columns(emg_muscles) + list(TIMING_COLUMNS))
