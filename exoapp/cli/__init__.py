"""Command line entry point ``exoapp``.

Each sub-command lives in its own module of this package with a ``register(subparsers)``
function; the module list below is the only place that names them. Errors derived from
:class:`exoapp.errors.ExoError` are printed as one line and give a non-zero exit; no
traceback reaches a user (set ``EXOAPP_DEBUG=1`` to see one).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys

from exoapp import __version__
from exoapp.control.signals import LoopTerminated, signal_number
from exoapp.errors import ExoError

#: sub-command modules, in the order ``exoapp --help`` lists them
COMMAND_MODULES = (
    "exoapp.cli.run_cmd",
    "exoapp.cli.protocol_cmd",
    "exoapp.cli.solve",
    "exoapp.cli.model_cmd",
    "exoapp.cli.device_cmd",
    "exoapp.cli.subject_cmd",
    "exoapp.cli.bank",
    "exoapp.cli.profile_cmd",
    "exoapp.cli.session_cmd",
    "exoapp.cli.export_cmd",
    "exoapp.cli.report_cmd",
    "exoapp.cli.control_cmd",
    "exoapp.cli.track_cmd",
    "exoapp.cli.sim_cmd",
    "exoapp.cli.hw_cmd",
    "exoapp.cli.tui_cmd",
)


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line usage errors (no usage dump), exit status 2, and a value
    that starts as a negative number taken as one: a comma list (``--knee-range
    -1.5708,-0.7854``: every knee range is negative), an exponent (``-1e3``), ``-inf``
    (argparse took them for options: 'expected one argument'). No option of exoapp looks
    like a negative number, so none is lost."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_LIKE

    def error(self, message: str):  # noqa: D401 - argparse hook
        self.exit(2, f"exoapp: error: {message} (see '{self.prog} --help')\n")


#: what argparse reads as a (negative) value rather than an option
_NEGATIVE_LIKE = re.compile(r"^-(?:\d|\.\d|inf$|infinity$|nan$)", re.IGNORECASE)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="exoapp",
        description="Muscle-specific force control of a pneumatic leg exoskeleton.",
    )
    parser.add_argument("--version", action="version", version=f"exoapp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # a Ctrl-C from here on, the ~0.2 s of importing the commands too, is one line (not
    # in Python's own start and the import of this module, ~0.1 s: its traceback)
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("exoapp: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if not argv and sys.stdin.isatty() and sys.stdout.isatty():
        argv = ["tui"]               # `exoapp` alone in a terminal opens the console
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, usage errors
        return int(e.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except ExoError as exc:
        if os.environ.get("EXOAPP_DEBUG"):
            raise
        print(f"exoapp: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:
        return 0
    except LoopTerminated as exc:   # SIGTERM/SIGHUP: a loop stopped on it, vented
        signum = signal_number(exc)
        try:
            print(f"exoapp: stopped by {signal.Signals(signum).name}: valves vented",
                  file=sys.stderr)
        except OSError:             # SIGHUP: the terminal may be gone
            pass
        return 128 + signum
    except SystemExit as exc:       # no command exits so: a plugin's or library's sys.exit()
        print(f"exoapp: error: the command was ended by a sys.exit({exc.code!r}) inside it "
              f"(a plugin's?); nothing after that point ran", file=sys.stderr)
        return 1
    except OSError as exc:          # a file or device the command could not use
        if os.environ.get("EXOAPP_DEBUG"):
            raise
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"exoapp: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 1
    except Exception as exc:        # a bug: still one line, the traceback on request
        if os.environ.get("EXOAPP_DEBUG"):
            raise
        print(f"exoapp: internal error: {type(exc).__name__}: {exc} (run with "
              f"EXOAPP_DEBUG=1 for the traceback, and please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
