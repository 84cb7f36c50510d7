"""Integer codes written in the recorder's ``state``, ``mode`` and ``direction`` columns.

The recorder stores every column as float64; these enums give the integer values their
names. The session state machine (``exoapp.session.states``) uses :class:`State` as its
state enum, the report selects tracking samples with ``state == State.TRACK``. Values are
part of the recording format: never renumber, only append.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["State", "Mode", "Direction"]


class State(IntEnum):
    """Session states (the ``state`` column)."""

    IDLE = 0
    CALIBRATE_STICTION = 1
    DITHER = 2
    WAIT_EMG = 3
    TRACK = 4
    REST = 5
    DONE = 6
    PAUSED = 7
    FAULT = 8
    ABORTED = 9


class Mode(IntEnum):
    """How the target muscle force is controlled (the ``mode`` column, thesis Sec. 7.1)."""

    DIRECT = 0      # inverse of the static optimization at every tick (the thesis' method)
    INDIRECT = 1    # constant knee muscle torque (the thesis' benchmark)

    @classmethod
    def parse(cls, value) -> "Mode":
        """A mode from its code (0/1) or name ("direct"/"indirect", any case)."""
        if isinstance(value, str):
            try:
                return cls[value.strip().upper()]
            except KeyError:
                raise ValueError(f"unknown mode {value!r} (expected 'direct' or "
                                 "'indirect')") from None
        return cls(int(value))


class Direction(IntEnum):
    """Knee motion (the ``direction`` column)."""

    FLEXING = -1
    STILL = 0
    EXTENDING = 1
