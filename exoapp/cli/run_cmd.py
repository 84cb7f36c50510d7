"""``exoapp run PROTOCOL``: headless batch sessions on virtual subjects, then the report."""

from __future__ import annotations

import datetime as _dt
import math
import signal
import sys
from pathlib import Path

from exoapp.cli._common import nonneg_int, positive_int
from exoapp.errors import ExoError, InputError


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run a protocol headless (virtual subjects in parallel), then report",
        description="Run every set of a protocol file for N virtual subjects in parallel "
                    "processes (simulator by default), record each session and write the "
                    "report. Ctrl-C stops cleanly: valves vented, data kept.")
    p.add_argument("protocol", help="protocol file (TOML) or shipped name (thesis_table4)")
    p.add_argument("--backend", default=None, help="override the protocol's backend")
    p.add_argument("--emulate", action="store_true",
                   help="with --backend can: run against the in-process actuator-box "
                        "emulator on python-can's virtual bus (no hardware)")
    p.add_argument("--subjects", type=int, default=1, help="virtual subjects (default 1)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the subjects and noise")
    p.add_argument("--perturb", type=float, default=0.0, metavar="SD",
                   help="perturb each subject's true f_max / moment arms (relative SD, "
                        "e.g. 0.15): the controller's model is then wrong")
    p.add_argument("--with-nominal", action="store_true",
                   help="with --perturb: also run each perturbed subject's nominal twin, so "
                        "the report states what the model error costs")
    p.add_argument("--out", default=None, help="output directory (default: the protocol's "
                   "recording.directory, relative to here, / DATE-TIME_NAME)")
    p.add_argument("--workers", type=positive_int, default=None, help="parallel processes")
    p.add_argument("--realtime", action="store_true", help="pace the loop in real time")
    p.add_argument("--no-report", action="store_true", help="skip the report")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _lockstep_capable(name: str) -> bool:
    """Whether backend ``name`` can run a batch's virtual time (its class says; one not
    found is left to the run's own one-line error)."""
    from exoapp.io.registry import backend_class

    try:
        return bool(backend_class(name).supports_lockstep)
    except Exception:      # unknown or not installed: the session says so, exit 2
        return True


def run(args) -> int:
    from exoapp.session.assemble import STAMP_FORMAT, slug
    from exoapp.session.batch import run_batch
    from exoapp.session.protocol import load_protocol

    if args.emulate and args.backend != "can":
        raise InputError("--emulate needs --backend can (the simulator needs no emulator)")
    if args.subjects < 1 or args.subjects > 64:
        raise InputError(f"--subjects {args.subjects}: must be 1..64")
    if not math.isfinite(args.perturb) or not 0 <= args.perturb <= 1:
        raise InputError(f"--perturb {args.perturb}: must be in [0, 1] (relative SD)")
    if args.with_nominal and not args.perturb > 0:
        raise InputError("--with-nominal needs --perturb SD > 0 (the nominal twins of "
                         "perturbed subjects)")
    proto = load_protocol(args.protocol)          # one-line errors before anything runs
    for n in proto.notes:       # a set's profile name shadowed by another: said, one line
        if n.startswith("warning: "):
            print(f"exoapp: {n}", file=sys.stderr)
    backend = args.backend or proto.backend
    emulated = args.emulate or bool(proto.backend_options.get("emulator"))
    if not args.realtime and not emulated and not _lockstep_capable(backend):
        # lockstep (virtual time) needs a simulated plant: this failed mid-session, after
        # the session folder was made, as "key 'lockstep': ..."
        raise InputError(f"backend '{backend}' runs in real time only: add --realtime (a "
                         f"batch's virtual time needs the simulator, or --emulate)")
    out = Path(args.out) if args.out else Path(proto.recording.directory) / (
        _dt.datetime.now().strftime(STAMP_FORMAT) + f"_{slug(proto.name)}")
    old = _sessions_in(out)
    if old:
        raise InputError(f"--out {out} already holds {old} recorded session(s): give "
                         f"a new directory (its report would mix the two runs)")
    # the run writes to the resolved path: 'typo/../data' made a 'typo' and, refused,
    # removed an empty 'data' the user had, as one the run had made
    target = out.resolve()
    made = _first_missing(target)
    try:
        results = run_batch(proto.source, subjects=args.subjects, seed=args.seed,
                            out_dir=target, realtime=args.realtime, perturb=args.perturb,
                            workers=args.workers, backend=args.backend,
                            emulate=args.emulate, with_nominal=args.with_nominal,
                            show_progress=not args.quiet and sys.stderr.isatty())
    except KeyboardInterrupt as e:      # Ctrl-C, or SIGTERM/SIGHUP (BatchTerminated)
        where = f"; sessions recorded so far are in {out}" if _sessions_in(target) else \
            "; no session had started"
        _drop_if_empty(target, made)
        signum = getattr(e, "signum", None)
        what = "interrupted" if signum is None else f"stopped by {signal.Signals(signum).name}"
        try:
            print(f"exoapp: {what}: valves vented{where}", file=sys.stderr)
        except OSError:                 # SIGHUP: the terminal may be gone
            pass
        return 130 if signum is None else 128 + signum
    except BaseException:           # e.g. a backend that cannot open: nothing was recorded
        _drop_if_empty(target, made)
        raise
    bad = 0
    for r in results:
        flag = "" if r["outcome"] == "completed" else "  <--"
        bad += r["outcome"] != "completed"
        # one time base: the session's (its events', samples' and faults' t); the stiction
        # test before it is said apart
        cal = r.get("calibration_s") or 0.0
        print(f"{r['subject']}: {r['outcome']:<12s} {r['sim_time_s']:7.1f} s session"
              + (f" + {cal:.1f} s calibration" if cal else "")
              + f" in {r['wall_s']:6.1f} s  {r['directory'] or '(not recorded)'}{flag}")
        for f in r["faults"]:
            print(f"    fault: {f.get('reason') or f.get('cause')}")
    if not args.no_report and not proto.recording.enabled:
        print("report: none (the protocol records nothing: recording.enabled = false)")
    elif not args.no_report:
        from exoapp.session.report import write_report

        try:
            summary = write_report(target)
        except KeyboardInterrupt:       # the sessions are done and kept: say so, and how
            print(f"exoapp: interrupted while writing the report: the sessions are "
                  f"recorded in {out}; write it with: exoapp report {out}", file=sys.stderr)
            return 130
        print(f"report: {summary.get('report_md') or target / 'report' / 'report.md'}")
        _print_summary(summary)
    return 0 if not bad else 4


def _first_missing(directory: Path) -> Path | None:
    """The outermost of ``directory`` (resolved: no '..') and its parents that does not
    exist yet (what the run will create), or None if ``directory`` exists."""
    if directory.exists():
        return None
    top = directory
    while not directory.parent.exists() and directory.parent != directory:
        directory = top = directory.parent
    return top


def _drop_if_empty(directory: Path, made: Path | None) -> None:
    """Remove the output directory this run made, and the parents it made with it
    (``made``: the outermost), if they stayed empty (a refused run left ``sessions/``)."""
    if made is None:
        return
    d = directory
    try:
        while d.is_dir() and not any(d.iterdir()):
            d.rmdir()
            if d == made or made not in d.parents:
                break
            d = d.parent
    except OSError:
        pass


def _sessions_in(directory: Path) -> int:
    """How many recorded sessions ``directory`` holds (0 if none or it does not exist)."""
    from exoapp.session.report import find_sessions

    try:
        return len(find_sessions(directory)) if directory.is_dir() else 0
    except ExoError:
        return 0


def _print_summary(summary: dict) -> None:
    comb = summary.get("combined") or {}
    cmp = summary.get("perturbation")
    if cmp and cmp.get("n_nominal"):      # a pool of perturbed and nominal means nothing
        comb = {}
    for s in comb.get("sets", []):
        rms, crv = s.get("rms_error_pct"), s.get("curve_rms_error_pct")
        curve = f", mean curve {crv:.1f} %" if crv is not None else ""
        med = s.get("abs_error_median_pct")
        curve += f", median |error| {med:.1f} %" if med is not None else ""
        print(f"  set {s.get('index')}: {s.get('profile')} ({s.get('mode')}) "
              f"force RMS error {rms:.1f} %{curve}" if rms is not None else
              f"  set {s.get('index')}: {s.get('profile')}")
    for d in comb.get("direct_indirect", []):
        r = d.get("force_spread_ratio")
        if r is not None:
            print(f"  direct/indirect spread of the target force: {r:.3f}")
    if cmp and cmp.get("n_nominal"):
        print(f"  model perturbations ({cmp['n_perturbed']} perturbed vs "
              f"{cmp['n_nominal']} nominal subjects): see the report's section")
        for r in cmp["sets"]:
            a, b = r.get("rms_error_pct_nominal"), r.get("rms_error_pct_perturbed")
            if a is not None and b is not None:
                print(f"    set {r['index']}: RMS error {a:.1f} % nominal -> {b:.1f} % "
                      "perturbed")
        for d in cmp["direct_indirect"]:
            a, b = d.get("force_spread_ratio_nominal"), d.get("force_spread_ratio_perturbed")
            if a is not None and b is not None:
                print(f"    direct/indirect spread ({d['profile']}): {a:.3f} nominal -> "
                      f"{b:.3f} perturbed")
