"""Headless batch runs: one protocol, several virtual subjects, in parallel processes.

Each subject's session runs in a worker process of its own (no state shared with the
parent, a crash or a kill -9 of one loses nothing of the others: ``forkserver`` where the
platform has it - a clean server process imports the session stack once and forks each
worker from it, instead of every worker importing numpy, scipy and the simulator again,
~2 s of CPU each here - else ``spawn``; each worker takes the parent's environment of the
moment, not the server's), writing its own
session directory under ``out_dir``. Progress comes back over a queue the parent drains into
a rich progress display (one bar per subject: set, repetition, state). Ctrl-C reaches every
worker (same process group): each loop stops, vents, and its recorder closes with outcome
``interrupted``; the parent sets the batch's stop event (a worker that missed the signal -
still starting, or only the parent was signalled - stops its session at its next progress
report the same way; one not started yet does not start), waits for them all and reports
where the data is. SIGTERM and SIGHUP (a service manager, a closed terminal) stop the batch
the same way, whether they reach this process alone or its whole group (the forkserver and
the resource tracker start with them ignored and end with this process). A worker whose
batch process is killed stops its session at its next progress report and exits once
idle. The pool starts with these signals deferred, so an interrupt never leaves workers
starting without the parent waiting for them.

Subjects: :func:`exoapp.sim.subject.generate_subjects` with the protocol's body (the
controller's subject file: "true model equals the controller's"), differing by seed, motor
gains and intended speed. ``perturb`` > 0 also perturbs each subject's f_max and moment
arms (log-normal, relative SD ``perturb``): the subject's true muscle model then differs
from the controller's, to study how direct and indirect control degrade.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from exoapp.errors import ExoError, InputError
from exoapp.session.assemble import STAMP_FORMAT
from exoapp.session.batch_progress import ProgressBars, drain_progress
from exoapp.session.batch_signals import (
    STOP_SIGNALS,
    BatchTerminated,
    signals_deferred,
    signals_held,
    stop_signals_as_interrupt,
)
from exoapp.session.flags import SharedFlag
from exoapp.session.unattended import end_unattended

__all__ = ["BatchTerminated", "make_subjects", "run_batch"]

_Q = None
_STOP = None            # the batch's stop event (a worker's copy)
_SIGNAL_SEEN = False    # a stop signal reached this worker while it waited for a session
_IN_SESSION = False     # this worker is running a session

#: what the forkserver imports once for all workers (module doc)
_PRELOAD = ("exoapp.session.run", "exoapp.session.protocol", "exoapp.session.recorder",
            "exoapp.sim.plant", "exoapp.control.loop", "exoapp.control.calibration",
            "exoapp.optimize.inverse", "exoapp.profile.declarative", "scipy.interpolate",
            "scipy.optimize")


def make_subjects(n: int, seed: int = 0, perturb: float = 0.0, body=None):
    """``n`` virtual subjects named ``S01..`` (``P01..`` when perturbed). Subject k
    perturbed is subject k nominal with only its muscle model changed (the perturbation
    draws take the same random numbers whatever their size)."""
    from exoapp.sim.subject import VirtualSubject, generate_subjects

    base = VirtualSubject(body=body)
    subs = generate_subjects(n, seed, f_max_sd=perturb, moment_arm_sd=perturb / 3.0,
                             height_sd_m=0.0, mass_sd_kg=0.0, base=base)
    if perturb > 0:
        subs = [dataclasses.replace(s, name="P" + s.name[1:]) for s in subs]
    return [dataclasses.replace(s, body=body) for s in subs]


def _cohort(n: int, seed: int, perturb: float, body, with_nominal: bool) -> list:
    """[(subject, k)]: k numbers the subject (its noise seed); with ``with_nominal``
    each perturbed subject is followed by its nominal twin, with the same k."""
    subs = list(enumerate(make_subjects(n, seed, perturb, body)))
    if not (with_nominal and perturb > 0):
        return [(s, k) for k, s in subs]
    twins = make_subjects(n, seed, 0.0, body)
    return [pair for k, s in subs for pair in ((s, k), (twins[k], k))]


class _NotStarted(Exception):
    """A worker's session did not start: the batch was interrupted first."""


def _init(q, stop=None) -> None:
    global _Q, _STOP
    _Q, _STOP = q, stop
    if q is not None:
        # progress is best effort: this worker's exit never waits for the queue's feeder
        # thread. A stop signal landing inside the first put (the feeder thread's start)
        # left its sentinel unregistered and the exit joined the thread forever (the batch
        # then hung in the pool's shutdown); a full pipe nobody drains blocked it as well
        q.cancel_join_thread()
    # between sessions a Ctrl-C (SIGTERM, SIGHUP) is only noted: a KeyboardInterrupt while
    # the worker waits for its task printed a traceback from multiprocessing's queue
    _handle_stop_signals(_note_signal)
    if hasattr(signal, "pthread_sigmask"):     # a mask blocked while the server started
        signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT, *STOP_SIGNALS))
    threading.Thread(target=_orphan_watch, name="exoapp-batch-orphan", daemon=True).start()


def _orphan_watch() -> None:
    """A worker whose batch process is gone (killed) exits once idle: nobody will send it
    work or the pool's shutdown (a running session stops by :func:`_stop_if_asked`)."""
    while True:
        time.sleep(0.5)
        if not _IN_SESSION and _parent_gone():
            os._exit(0)


def _note_signal(signum, frame) -> None:
    global _SIGNAL_SEEN
    _SIGNAL_SEEN = True


def _interrupt(signum, frame) -> None:
    # SIGTERM/SIGHUP outside a loop: a KeyboardInterrupt that names its signal (signum)
    raise BatchTerminated(signum)


def _handle_stop_signals(handler) -> None:
    for sig in (signal.SIGINT, *STOP_SIGNALS):
        signal.signal(sig, handler)


def _stop_requested() -> bool:
    return _SIGNAL_SEEN or (_STOP is not None and _STOP.is_set())


def _parent_gone() -> bool:
    parent = mp.parent_process()
    return parent is not None and not parent.is_alive()


def _writable_dir(out: Path) -> None:
    """Make ``out`` and check a file can be written there, before any session starts (a
    read-only one was each worker's error, exit 1, after the sessions were set up)."""
    import tempfile

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create the output directory {out}: "
                         f"{e.strerror or e}") from None
    try:
        fd, probe = tempfile.mkstemp(dir=out, prefix=".exoapp-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(f"cannot write in the output directory {out}: "
                         f"{e.strerror or e}") from None


_GONE = "the batch process went away (killed)"


def _stop_if_asked(holder, engine=None) -> None:
    """The batch was interrupted (a Ctrl-C this worker missed while it started, a signal
    to the parent alone): stop as a Ctrl-C does - the loop vents, the recording closes as
    interrupted. Its parent is gone (killed): a session (``engine``) ends itself,
    interrupted by the batch's loss (:mod:`exoapp.session.unattended`; it was on record
    as a SIGINT nobody sent; the stiction test's check says so itself). Once per
    ``holder``."""
    if getattr(holder, "_stop_sent", False):
        return
    asked = _STOP is not None and _STOP.is_set()
    if asked or _parent_gone():
        holder._stop_sent = True
        if not asked and engine is not None:
            end_unattended(engine, "batch", _GONE, "the batch process went away")
            return
        # the signal that stopped the batch, so the session records it (a SIGHUP to the
        # batch was on record as "signal: SIGINT: loop stopped")
        sig = _STOP.value if asked else signal.SIGINT
        os.kill(os.getpid(), sig if sig in (signal.SIGINT, *STOP_SIGNALS) else signal.SIGINT)


def _progress(engine) -> None:
    _stop_if_asked(engine, engine)
    if _Q is None:
        return
    ctx = engine.ctx
    try:
        _Q.put_nowait((engine.subject_name, ctx.set_index, ctx.n_sets, ctx.rep,
                       engine.current_set().repetitions, engine.state.name, ctx.now_s))
    except Exception:   # a full or closed queue never stalls a session
        pass


def _worker(protocol_path: str, subject, seed: int, out_dir: str, realtime: bool,
            backend: str | None, emulate: bool = False,
            environ: dict[str, str] | None = None,
            dir_stamp: str | None = None) -> dict[str, Any]:
    # a Ctrl-C (SIGTERM, SIGHUP) from here on stops the session: in a loop the loop vents,
    # elsewhere it is a KeyboardInterrupt; the recording is kept either way (SIGTERM and
    # SIGHUP killed a worker setting up or between loops, its manifest left 'running').
    # One noted before, or the batch's stop event, means it does not start
    global _IN_SESSION
    _IN_SESSION = True
    try:
        _handle_stop_signals(_interrupt)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if _stop_requested():
            raise _NotStarted(f"{getattr(subject, 'name', 'subject')}: interrupted before "
                              f"the session started")
        return _session(protocol_path, subject, seed, out_dir, realtime, backend, emulate,
                        environ, dir_stamp)
    finally:
        _handle_stop_signals(_note_signal)
        _IN_SESSION = False


def _session(protocol_path, subject, seed, out_dir, realtime, backend, emulate,
             environ, dir_stamp) -> dict[str, Any]:
    import warnings

    if environ is not None:     # the parent's environment now, not the forkserver's
        os.environ.clear()      # at its start (e.g. EXOAPP_PROFILE_PATH, CAN_CHANNEL)
        os.environ.update(environ)

    from exoapp.session.protocol import backend_option_error, load_protocol
    from exoapp.session.run import run_session

    warnings.simplefilter("ignore")
    p = load_protocol(protocol_path, check_feasibility=False)
    if backend is not None and backend != p.backend:
        p = dataclasses.replace(p, backend=backend)
    if emulate:
        from types import MappingProxyType

        p = dataclasses.replace(p, backend_options=MappingProxyType(
            dict(p.backend_options, emulator=True)))

    def named(engine):
        engine.subject_name = subject.name
        _progress(engine)

    class _Calibration:         # the stiction test asks every tick (no progress there)
        def __call__(self):
            if _parent_gone() and not _stop_requested():
                return f"gone:batch:{_GONE}"        # run.py: interrupted, on record why
            _stop_if_asked(self)
            return None

    try:
        res = run_session(p, subject=subject, seed=seed, out_dir=out_dir,
                          realtime=realtime, progress=named, abort_calibration=_Calibration(),
                          dir_stamp=dir_stamp)
    except ExoError as e:   # a backend's option error names the protocol's key
        err = backend_option_error(e, p)
        if err is e:
            raise
        raise err from e
    return dataclasses.asdict(res)


def run_batch(protocol_path: str | Path, *, subjects: int = 1, seed: int = 0,
              out_dir: str | Path, realtime: bool = False, perturb: float = 0.0,
              workers: int | None = None, backend: str | None = None,
              emulate: bool = False, show_progress: bool = True,
              with_nominal: bool = False) -> list[dict[str, Any]]:
    """Run the protocol for ``subjects`` virtual subjects; returns each session's result
    (dicts of :class:`~exoapp.session.run.SessionResult`) in subject order. With
    ``perturb`` > 0 and ``with_nominal``, each perturbed subject's nominal twin runs too
    (2 x ``subjects`` sessions) so the report can say what the model error costs.
    Ctrl-C raises KeyboardInterrupt, SIGTERM/SIGHUP :class:`BatchTerminated` (a subclass),
    once every session has stopped (module doc)."""
    with stop_signals_as_interrupt():
        return _run_batch(protocol_path, subjects, seed, out_dir, realtime, perturb,
                          workers, backend, emulate, show_progress, with_nominal)


def _run_batch(protocol_path, subjects, seed, out_dir, realtime, perturb, workers, backend,
               emulate, show_progress, with_nominal) -> list[dict[str, Any]]:
    from exoapp.model.subject import load_subject
    from exoapp.session.protocol import load_protocol

    ctx = _context()    # a forkserver starts importing now, while the protocol is checked
    p = load_protocol(protocol_path)            # validates everything before any actuation
    body = load_subject(p.subject)
    cohort = _cohort(subjects, seed, perturb, body, with_nominal)
    subs = [s for s, _ in cohort]
    out = Path(out_dir)
    if p.recording.enabled:             # not recording: nothing is made
        _writable_dir(out)
    # one process per subject (up to twice the CPUs): 3 subjects on 2 cores finish in 1.5x
    # one subject's time instead of 2x with a pool of 2
    n_workers = max(1, min(workers or 2 * (os.cpu_count() or 1), len(subs)))
    q = ctx.Queue(maxsize=1000)
    stop = SharedFlag(ctx)       # lock-free: a signal inside is_set() hung the batch (flags.py)
    bars = ProgressBars([s.name for s in subs], p, show_progress)
    pool, futs = None, []
    try:
        # no Ctrl-C inside the pool's start: interrupted there, this process dropped the
        # queue the workers were still unpickling (a worker's FileNotFoundError traceback)
        # and never waited for them; a Ctrl-C meanwhile is raised when the pool is up
        with signals_deferred():
            pool = ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_init,
                                       initargs=(q, stop))
            env = dict(os.environ)
            # one time in every session folder's name: sorted by name, they are in
            # subject order (under load S02's started a second before S01's)
            stamp = _dt.datetime.now().strftime(STAMP_FORMAT)
            futs = [pool.submit(_worker, str(p.source), s, seed * 1000 + k, str(out),
                                realtime, backend, emulate, env, stamp) for s, k in cohort]
        with bars:
            while not all(f.done() for f in futs):
                drain_progress(q, bars)
                time.sleep(0.1)
            drain_progress(q, bars)
    except KeyboardInterrupt as e:
        # workers in a session got the same SIGINT (same process group): they vent, close
        # their recordings and return; the stop event stops those that missed it (still
        # starting, or only this process was signalled) and those not started yet, with
        # the signal that stopped the batch
        stop.set(getattr(e, "signum", None) or signal.SIGINT)
        for f in futs:
            try:
                f.result(timeout=30)
            except (Exception, KeyboardInterrupt):  # e.g. interrupted while it set up
                pass
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
    return _collect(futs, [s.name for s in subs])


def _collect(futs, names: list[str]) -> list[dict[str, Any]]:
    """The sessions' results, in order. One that failed (an error outside its loop, a
    plugin's sys.exit()) is an ``outcome: error`` row naming the error, so the others'
    results and the report are kept; when every one failed, the first error is raised
    (e.g. a backend that cannot open: one error for the batch)."""
    results: list[dict[str, Any] | None] = [None] * len(futs)
    failed = []
    for i, f in enumerate(futs):
        try:
            results[i] = f.result()
        except (Exception, SystemExit) as e:
            failed.append((i, e))
    # a worker that died (killed, out of memory: the pool is broken) is its session's
    # failure, never the batch's internal error
    died = [isinstance(e, BrokenProcessPool) for _i, e in failed]
    if failed and len(failed) == len(futs) and not all(died):
        raise failed[0][1]
    for (i, e), dead in zip(failed, died):
        why = ("the batch's worker pool broke (a worker process died: killed, or out of "
               "memory); this session was stopped with it, or never started - a recording "
               "it made holds what it wrote before") if dead else f"{type(e).__name__}: {e}"
        results[i] = {"directory": None, "outcome": "error", "sim_time_s": 0.0,
                      "wall_s": 0.0, "subject": names[i], "calibration_s": 0.0,
                      "faults": ({"cause": "error", "reason": why},)}
    return [r for r in results if r is not None]


def _context():
    """The workers' start method (module doc)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(_PRELOAD))
    from multiprocessing import forkserver, resource_tracker

    # Both helper processes start with this process's stop signals held (signals_held):
    # ignored, so a signal to the process group (a closed terminal, a service manager)
    # does not kill them under the sessions - they end with this process (the workers set
    # their handlers in _init) - and kept pending here, raised once the handlers are back.
    # The resource tracker first, on its own: its start guards SIGINT and SIGTERM itself
    # (and unblocks them, which would discard one held across it), so only SIGHUP here.
    # The forkserver imports _PRELOAD before it ignores SIGINT itself: it starts with all
    # three ignored, so a Ctrl-C then prints no traceback from inside an import.
    if hasattr(signal, "SIGHUP"):
        with signals_held((signal.SIGHUP,)):
            resource_tracker.ensure_running()
    with signals_held((signal.SIGINT, *STOP_SIGNALS)), _server_import_path():
        forkserver.ensure_running()
    return ctx


class _server_import_path:
    """The forkserver starts with this process's import path, not the current directory
    first: it is a `python -c` (cwd first on its path) and Python < 3.12 ignores the path
    it is handed, so a folder named exoapp where the user stands would be what the workers
    import."""

    _KEYS = ("PYTHONPATH", "PYTHONSAFEPATH")

    def __enter__(self):
        path = os.pathsep.join(os.path.abspath(d) if d == "" else d
                               for d in sys.path if isinstance(d, str))
        self._saved = {k: os.environ.get(k) for k in self._KEYS}
        os.environ["PYTHONSAFEPATH"] = "1"
        os.environ["PYTHONPATH"] = path
        return self

    def __exit__(self, *exc):
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        return False
