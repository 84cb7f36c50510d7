"""The console's key map, one table (no textual): the bindings, the help screen and
docs/tui.md all come from it.

The emergency stop is ``ctrl+e`` (and ``!``): priority bindings of the app, so they reach it
from every screen and dialog. ``ctrl+e`` works even while a text field has the focus;
``!`` is then typed into the field (Textual lets a focused text field consume printable
keys), which only happens on the set-up screen, where nothing actuates. No action needs an
F-key (``f1`` only doubles ``?``): some terminals and multiplexers do not pass them through.
"""

from __future__ import annotations

__all__ = ["ESTOP_KEYS", "KEYMAP"]

ESTOP_KEYS = ("ctrl+e", "exclamation_mark")

#: (where, keys as shown, what it does)
KEYMAP: tuple[tuple[str, str, str], ...] = (
    ("everywhere", "ctrl+e  or  !", "EMERGENCY STOP: vent both chambers within one control "
                                   "tick (also stops a running calibration); in a text "
                                   "field only ctrl+e"),
    ("everywhere", "?  or  f1", "this help"),
    ("everywhere", "ctrl+q", "quit; a running session is stopped cleanly, data kept"),
    ("everywhere", "ctrl+c", "stops nothing: a reminder of ctrl+e and ctrl+q (copies in a "
                             "text field)"),
    ("set-up", "tab / shift+tab", "next / previous field"),
    ("set-up", "enter", "check the set-up (errors show next to the field) and go on; "
                       "on a drop-down list it opens the list"),
    ("calibration", "1  2  3", "run the stiction / viscous C_v / valve calibration"),
    ("calibration", "w", "write the results to a calibration file (in the data folder)"),
    ("calibration", "c  (or enter)", "continue to the session screen (enter on the "
                                 "checkbox ticks it instead)"),
    ("calibration", "escape", "back to the set-up"),
    ("session", "s", "start the session (stiction test, dither, hold the start); press "
                     "again to let the subject start (opens the EMG gate); after a fault "
                     "reset: restart the interrupted set"),
    ("session", "p", "pause (vents) / resume"),
    ("session", "n", "skip the rest between sets"),
    ("session", "a", "abort the session (asks first; the data recorded so far is kept)"),
    ("session", "r", "operator fault reset (clears an e-stop or a fault once its cause is "
                     "gone)"),
    ("session", "q", "quit (asks first while a session runs)"),
    ("summary", "n", "new session (back to the set-up)"),
    ("summary", "q", "quit"),
    ("dialogs", "y / n / escape", "confirm / cancel"),
)
