"""Loop timing at 1 kHz in real time on the simulator, with the real operator console attached.

The same session (benchmarks/timing_1khz.toml: quick_demo's sets at 1 kHz, minutes long)
runs in the console's own session process (:class:`exoapp.tui.link.ConsoleSession`: a
spawned child pinned to the last CPU, SCHED_FIFO 50 when permitted), once per ``--runs``:

* ``none``: no UI; this process reads the newest telemetry row twice a second.
* ``console``: the real Textual app (:class:`exoapp.tui.app.ConsoleApp`) headless through
  ``App.run_test`` (160x48: every frame composed and every widget rendered, only the write
  to a terminal skipped), driven with keys as an operator would: set-up (Enter),
  calibration (c), session (s: stiction test and dither; s: the subject starts), live
  plots while tracking, abort (a, y), summary. Frames and chart redraws are counted.
* ``terminal``: ``exoapp tui`` itself in a 160x48 tmux terminal, the same keys sent with
  ``send-keys``; the bytes it writes to the terminal are counted.

The console process keeps off the loop's CPU, as ``exoapp tui`` does. Each run lasts
``--duration`` s of loop time (the stiction test before the loop not included; the
protocol has ~170 s) and is then aborted. Per-tick timing comes from the session
recording (``tick_deadline_s``, ``tick_start_s``, ``tick_end_s``); lateness is the tick
start minus the earliest deadline not served (skips included, as the loop judges it).
Requirement (issue #4): p99 <= 200 us and < 0.1 % of ticks more than 1 ms late, with and
without the console.

    python benchmarks/bench_loop_timing_tui.py [--duration 60] [--no-rt] [--out DIR]
                                               [--runs none,console,terminal]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing_record import (Neighbours, RunFailed, cpu_s, machine_line,  # noqa: E402
                           sched_of, tick_timing)

PROTOCOL = Path(__file__).resolve().with_name("timing_1khz.toml")
SIZE = (160, 48)
CHARTS = ("plot-force", "plot-muscle", "plot-knee", "plot-emg")


def _pid(session) -> int:
    return session.pid


@contextmanager
def off_loop_cpu():
    """What ``exoapp tui`` does in real time (the console leaves the last CPU to the
    loop), undone afterwards."""
    from exoapp.cli.tui_cmd import _keep_off_loop_cpu

    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    _keep_off_loop_cpu()
    try:
        yield
    finally:
        if before:
            os.sched_setaffinity(0, before)


# ---------------------------------------------------------------------- runs
def run_none(duration: float, out: Path, rt: bool, protocol: Path = PROTOCOL) -> dict:
    """The console's session process with nobody drawing (auto start after the dither)."""
    with off_loop_cpu():
        return _none(duration, out, rt, protocol)


def _none(duration: float, out: Path, rt: bool, protocol: Path) -> dict:
    from exoapp.tui.link import ConsoleSession, ConsoleSpec
    from exoapp.tui.services import prepare_multiprocessing

    prepare_multiprocessing()
    watch = Neighbours()
    sess = ConsoleSession(ConsoleSpec(protocol=str(protocol), subject_name="B00",
                                      out_dir=str(out), realtime=True, auto_start=True,
                                      rt_priority=50 if rt else None))
    sess.start()
    sched, t_wall = "", time.monotonic()
    try:
        while sess.alive:
            r = sess.latest()
            watch.sample(exclude=_pid(sess))
            if r is not None:
                sched = sched or sched_of(_pid(sess))
                if r[0] >= duration:
                    break
            if time.monotonic() - t_wall > 3 * duration + 120:
                raise RunFailed("the session did not reach the loop time asked for")
            time.sleep(0.5)
        res = sess.stop(timeout=30)
    finally:
        sess.close()
    if not res or not res.get("directory"):
        raise RunFailed(f"session failed: {res}")
    return dict(tick_timing(res["directory"]), sched=sched, load=watch.summary(),
                frames=None, telemetry=None, lost=None)


async def _wait(pilot, cond, timeout: float, what: str, fault_ends: bool = False) -> None:
    """Wait for ``cond``; with ``fault_ends`` a latched fault ends the wait at once (the
    session will not get there: it waited out the timeout)."""
    t0 = time.monotonic()
    while not cond():
        app = pilot.app
        v = app.view
        late = time.monotonic() - t0 > timeout
        if late or (fault_ends and v.fault_cause):
            why = f", fault {v.fault_cause}: {v.fault_reason}" if v.fault_cause else ""
            raise RunFailed(f"console: {'timed out waiting' if late else 'faulted waiting'} "
                            f"for {what} (state {v.state!r}{why}, result "
                            f"{app.session_result})")
        await pilot.pause(0.05)


def _counted(obj, name: str, counts: dict, key: str) -> None:
    """Count calls of ``obj.name`` (an instance attribute shadows the bound method)."""
    fn = getattr(obj, name)

    def wrapper(*a, **k):
        counts[key] = counts.get(key, 0) + 1
        return fn(*a, **k)
    setattr(obj, name, wrapper)


async def _console(duration: float, out: Path, rt: bool, protocol: Path) -> dict:
    from textual.widgets import Static

    from exoapp.session.codes import State
    from exoapp.tui.app import ConsoleApp, ConsoleConfig
    from exoapp.tui.screens.calibration import CalibrationScreen
    from exoapp.tui.screens.confirm import ConfirmScreen
    from exoapp.tui.screens.session import SessionScreen
    from exoapp.tui.screens.summary import SummaryScreen
    from exoapp.tui.widgets.chart import Chart

    app = ConsoleApp(ConsoleConfig(protocol=str(protocol), subject="B01", out_dir=str(out),
                                   realtime=True, rt_priority=50 if rt else None))
    counts: dict[str, int] = {}
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("enter")                       # set-up: check the protocol
        await _wait(pilot, lambda: isinstance(app.screen, CalibrationScreen), 120,
                    "the calibration screen")
        await pilot.press("c")
        await _wait(pilot, lambda: isinstance(app.screen, SessionScreen), 30,
                    "the session screen")
        scr = app.screen
        charts = [scr.query_one(f"#{c}", Chart) for c in CHARTS]
        _counted(scr, "_compositor_refresh", counts, "frames")
        for c in charts:
            _counted(c, "_build", counts, "renders")
        await pilot.press("s")                           # stiction test, then the loop
        await _wait(pilot, lambda: not app.view.empty or app.session_result is not None,
                    120, "the session loop")
        if app.view.empty:
            res = app.session_result
            raise RunFailed(f"console: the session ended before its loop ran: "
                            f"{res.get('outcome')} ({res.get('why') or res.get('error')})")
        t_wall, watch = time.monotonic(), Neighbours()   # from here on: the measurement
        cpu0 = cpu_s(os.getpid())
        counts.clear()
        updates0 = sum(c.updates for c in charts)
        pid = _pid(app.session)
        sched = sched_of(pid)
        await _wait(pilot, lambda: app.view.state is State.WAIT_EMG, 60, "WAIT_EMG", True)
        await pilot.press("s")                           # the subject may start
        await _wait(pilot, lambda: app.view.state is State.TRACK, 60, "tracking", True)
        while app.view.value("t_s") < duration:          # the app runs on its own meanwhile
            if app.session_result is not None:
                break                                    # ended early: measured as it is
            if time.monotonic() - t_wall > 3 * duration + 120:
                raise RunFailed("console: the loop time did not advance")
            watch.sample(exclude=pid)
            await asyncio.sleep(0.5)
        wall, cpu = time.monotonic() - t_wall, cpu_s(os.getpid()) - cpu0
        frames, renders = counts.get("frames", 0), counts.get("renders", 0)
        updates = sum(c.updates for c in charts) - updates0
        health = str(scr.query_one("#health-panel", Static).render()).replace("\n", ", ")
        await pilot.press("a")
        await _wait(pilot, lambda: isinstance(app.screen, ConfirmScreen)
                    or app.session_result is not None, 10, "the abort question")
        if isinstance(app.screen, ConfirmScreen):
            await pilot.press("y")
        await _wait(pilot, lambda: isinstance(app.screen, SummaryScreen), 300,
                    "the summary screen")
        res = app.session_result or {}
        view = app.view
        app.exit()
    if not res.get("directory"):
        raise RunFailed(f"console session failed: {res}")
    return dict(tick_timing(res["directory"]), sched=sched, load=watch.summary(),
                frames=frames, telemetry=view.rows_total, lost=view.ui_missed,
                ui=f"over {wall:.1f} s of the session loop the console used "
                   f"{100 * cpu / wall:.0f} % of a CPU, composed {frames} frames "
                   f"({frames / wall:.1f}/s), redrew the charts {renders} times "
                   f"({renders / wall / len(CHARTS):.1f}/s each; {updates} data updates); "
                   f"loop panel: {health}")


def run_console(duration: float, out: Path, rt: bool, protocol: Path = PROTOCOL) -> dict:
    """The real console attached (module doc)."""
    with off_loop_cpu():
        return asyncio.run(_console(duration, out, rt, protocol))


class _Tmux:
    """A detached tmux session on a private server (as tests/tui/test_tmux.py)."""

    def __init__(self, cmd: str, cwd: Path, capture: Path) -> None:
        tmux = shutil.which("tmux")
        if tmux is None:
            raise SystemExit("--runs terminal needs tmux")
        self.base = [tmux, "-L", f"exoapp-bench-{uuid.uuid4().hex[:8]}", "-f", "/dev/null"]
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
        self.run("new-session", "-d", "-s", "b", "-x", str(SIZE[0]), "-y", str(SIZE[1]),
                 "-c", str(cwd), cmd, env=env)
        self.run("pipe-pane", "-o", "-t", "b", f"cat > {capture}")   # what the app writes

    def run(self, *args: str, env=None) -> str:
        return subprocess.run([*self.base, *args], capture_output=True, text=True,
                              env=env).stdout

    def screen(self) -> str:
        return self.run("capture-pane", "-p", "-t", "b")

    def wait(self, text: str, timeout: float) -> None:
        t0 = time.monotonic()
        while text not in (scr := self.screen()):
            ended = [ln.strip(" │") for ln in scr.splitlines() if "ENDED" in ln]
            if ended and text != "summary: session":
                raise RunFailed(f"terminal: the session ended: {ended[0]}")
            if time.monotonic() - t0 > timeout:
                raise RunFailed(f"terminal: no '{text}' after {timeout:g} s:\n{scr}")
            time.sleep(0.2)

    def key(self, key: str, then: str, timeout: float = 60.0) -> None:
        """Press ``key``, wait for ``then`` on the screen."""
        self.run("send-keys", "-t", "b", key)
        self.wait(then, timeout)


def _recorded_s(out: Path) -> float:
    """Seconds of loop time recorded so far in the one recording under ``out`` (from the
    size of samples.bin: cheap, slightly high by the frame headers)."""
    dirs = [d for d in out.iterdir() if (d / "samples.bin").is_file()]
    try:
        m = json.loads((dirs[0] / "manifest.json").read_text())
        size = (dirs[0] / "samples.bin").stat().st_size
    except (IndexError, OSError, ValueError):
        return 0.0
    return size / (8 * len(m["columns"])) / float(m["loop_rate_Hz"])


def _session_child(pid: int) -> int | None:
    """The session process among the children of the console process ``pid``."""
    for task in Path(f"/proc/{pid}/task").iterdir():     # a worker thread spawns it
        for kid in (task / "children").read_text().split():
            if b"spawn_main" in Path(f"/proc/{kid}/cmdline").read_bytes():
                return int(kid)
    return None


def run_terminal(duration: float, out: Path, rt: bool, protocol: Path = PROTOCOL) -> dict:
    """``exoapp tui`` itself in a 160x48 tmux terminal, driven with send-keys."""
    if not rt:
        raise SystemExit("--runs terminal runs exoapp tui as shipped (SCHED_FIFO asked for)")
    exe = Path(sys.executable).with_name("exoapp")
    out.mkdir(parents=True, exist_ok=True)
    cap = out / "terminal_output.bin"
    term = _Tmux(f"exec {exe} tui --protocol {protocol} --subject B02 --out {out}", out, cap)
    try:
        term.wait("exoapp operator console: set-up", 60)
        term.key("Enter", "calibration: device", 120)
        term.key("c", "READY")
        term.key("s", "let the subject start", 120)     # stiction test, dither, hold
        t_wall, watch, bytes0 = time.monotonic(), Neighbours(), cap.stat().st_size
        pids = [int(term.run("display", "-p", "-t", "b", f"#{{{k}}}"))
                for k in ("pane_pid", "pid")]           # exoapp tui, the tmux server
        cpu0 = sum(cpu_s(p) for p in pids)
        child = _session_child(pids[0])
        sched = sched_of(child) if child else "unknown (no session process found)"
        term.key("s", "TRACK")                           # the subject may start
        shots, changed, last = 0, 0, ""
        while _recorded_s(out) < duration + 1.0:
            if time.monotonic() - t_wall > 3 * duration + 120:
                raise RunFailed("terminal: the loop time did not advance")
            scr = term.screen()
            shots, changed, last = shots + 1, changed + (scr != last), scr
            if "ENDED" in scr or "summary: session" in scr:
                break                                    # ended early: measured as it is
            watch.sample(exclude=child)
            time.sleep(0.5)
        wall, nbytes = time.monotonic() - t_wall, cap.stat().st_size - bytes0
        cpu = sum(cpu_s(p) for p in pids) - cpu0
        health = ", ".join(re.findall(r"\S+ / \d+ Hz|late p99 \S+ ms|overruns \d+", last))
        if "ENDED" not in last and "summary: session" not in last:
            term.key("a", "Abort session", 10)
            term.run("send-keys", "-t", "b", "y")
        term.wait("summary: session", 300)
        term.run("send-keys", "-t", "b", "C-q")
    finally:
        term.run("kill-server")
    rec = next(d for d in out.iterdir() if (d / "manifest.json").is_file())
    return dict(tick_timing(rec), sched=sched, load=watch.summary(), frames=None,
                telemetry=None, lost=None,
                ui=f"over {wall:.1f} s of the session loop the console and tmux used "
                   f"{100 * cpu / wall:.0f} % of a CPU, the console wrote "
                   f"{nbytes / 1e6:.1f} MB to the terminal ({nbytes / wall / 1e3:.0f} kB/s); "
                   f"{changed} of {shots} screen captures (2/s) had changed; loop panel: "
                   f"{health}")


# ---------------------------------------------------------------------- report
def verdict(r: dict) -> bool:
    return r["p99"] <= 200.0 and r["late1ms"] < 0.1


def row(name: str, r: dict) -> str:
    def _n(v) -> str:
        return "-" if v is None else str(v)
    return (f"{name:9s} {r['ticks']:6d} {r['skipped']:5d} {r['p50']:7.1f} {r['p99']:7.1f} "
            f"{r['p999']:7.1f} {r['max']:8.1f} {r['late1ms']:7.3f} {r['busy99']:7.1f} "
            f"{_n(r['frames']):>6s} {_n(r['telemetry']):>6s} {_n(r['lost']):>5s}  "
            f"{'PASS' if verdict(r) else 'FAIL'} (p99 <= 200 us, < 0.1% > 1 ms)")


def details(name: str, r: dict) -> list[str]:
    from exoapp.session.codes import State

    lines = [f"  {name}: {r['loop_s']:.1f} s of loop time, outcome {r['outcome']}, "
             f"recording {'complete' if r['complete'] else 'INCOMPLETE'}, "
             f"{r['n_late1ms']} ticks > 1 ms late"
             + (f"; first fault {r['fault']}" if r["fault"] else ""),
             f"  {name}: {r['load']}",
             f"  {name}: session process threads {r['sched']}",
             "  " + name + ": worst ticks " + ", ".join(
                 f"{lat:.0f} us at t={t:.2f} s ({State(s).name})" for t, s, lat in r["worst"])]
    if r.get("ui"):
        lines.append(f"  {name}: {r['ui']}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0,
                    help="seconds of loop time per run (60)")
    ap.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO")
    ap.add_argument("--out", default=None, help="keep the recordings here (default: temp)")
    ap.add_argument("--runs", default="none,console",
                    help="comma-separated, in order: none (no UI), console (the app, "
                         "headless), terminal (`exoapp tui` in tmux); default none,console")
    args = ap.parse_args(argv)
    runners = {"none": run_none, "console": run_console, "terminal": run_terminal}
    modes = [m.strip() for m in args.runs.split(",") if m.strip()]
    if not modes or set(modes) - set(runners):
        ap.error(f"--runs: choose from {', '.join(runners)}")
    rt = not args.no_rt
    print(f"1 kHz real-time session on the simulator ({PROTOCOL.name}), {args.duration:g} s "
          f"of loop time per run, SCHED_FIFO {'requested' if rt else 'off'}, "
          f"{os.cpu_count()} CPUs")
    print(machine_line())
    with tempfile.TemporaryDirectory(prefix="bench_tui_") as tmp:
        base = Path(args.out or tmp)
        results = {}
        for m in modes:
            for attempt in (1, 2):       # a failed stiction test (before the loop): again
                try:
                    results[m] = runners[m](args.duration, base / m / str(attempt), rt)
                    break
                except RunFailed as e:
                    results[m] = None
                    again = attempt == 1 and "calibration_failed" in str(e)
                    print(f"{m}: run failed{', trying again' if again else ''}: {e}")
                    if not again:
                        break
    print(f"{'UI':9s} {'ticks':>6s} {'skip':>5s} {'p50 us':>7s} {'p99 us':>7s} "
          f"{'p99.9':>7s} {'max us':>8s} {'>1ms %':>7s} {'busy99':>7s} {'frames':>6s} "
          f"{'rows':>6s} {'lost':>5s}  verdict")
    done = {m: r for m, r in results.items() if r is not None}
    for m, r in done.items():
        print(row(m, r))
    for m, r in done.items():
        print("\n".join(details(m, r)))
    return 0 if len(done) == len(results) and all(map(verdict, done.values())) else 1


if __name__ == "__main__":
    sys.exit(main())
