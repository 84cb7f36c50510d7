"""``exoapp tui``: the operator console in the terminal (Textual).

Textual is imported only when the command runs, so the other commands (and ``exoapp
--help``) never load it.
"""

from __future__ import annotations

import sys

from exoapp.cli._common import nonneg_int
from exoapp.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "tui", help="operator console in the terminal (set-up, calibration, live session)",
        description="Open the operator console: set-up, calibration, live session with "
                    "plots and controls, summary. Emergency stop: ctrl+e or ! on every "
                    "screen; ? lists all keys. Closing the terminal stops the session "
                    "cleanly (valves vented, data kept).")
    p.add_argument("--protocol", metavar="FILE", default="quick_demo",
                   help="protocol file or shipped name (default quick_demo)")
    p.add_argument("--backend", default=None,
                   help="override the protocol's backend (sim, nidaq, can, ...)")
    p.add_argument("--subject", default="S01", help="subject ID (default S01)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="data folder (default: the protocol's recording directory)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the simulator")
    p.add_argument("--lockstep", action="store_true",
                   help="simulator only: run the loop faster than real time (no timing "
                        "checks), for demos")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.backend:        # the set-up screen offers the registered names only
        from exoapp.io.registry import available_backends

        known = available_backends()
        if args.backend not in known:
            raise InputError(f"--backend {args.backend!r}: unknown backend; known: "
                             f"{', '.join(known)}")
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("exoapp tui needs a terminal (stdin and stdout must be a TTY)")
    from exoapp.tui.app import ConsoleApp, ConsoleConfig

    cfg = ConsoleConfig(protocol=args.protocol, subject=args.subject, backend=args.backend,
                        out_dir=args.out, realtime=not args.lockstep, seed=args.seed)
    if cfg.realtime:
        _keep_off_loop_cpu()
    app = ConsoleApp(cfg)
    try:
        app.run()
    finally:
        res = app.shutdown()          # clean stop whatever ended the app
    if res and res.get("directory"):
        print(f"session {res.get('outcome')}: data in {res['directory']}")
    # as `exoapp run`: 4 if a session ended in a fault (the last one, or an earlier one)
    return int(app.return_code or 0) or app.exit_status


def _keep_off_loop_cpu() -> None:
    """The session's loop process takes the last CPU (docs/realtime.md); keep the console
    (and what it spawns before the loop re-pins itself) off it. Every thread of this process
    is moved, not only the calling one: numpy's BLAS threads exist already. Best effort."""
    import os

    try:
        cpus = os.sched_getaffinity(0)
        n = os.cpu_count() or 1
        rest = cpus - {n - 1}
        if n <= 1 or not rest:
            return
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            tids = [0]
        for tid in tids:
            try:
                os.sched_setaffinity(tid, rest)
            except OSError:          # a thread that ended meanwhile
                pass
    except (AttributeError, OSError):
        pass
