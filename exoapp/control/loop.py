"""The fixed-rate control loop: read -> controller -> safety supervisor -> write, per tick.

Pacing (real time): tick ``k`` has the absolute deadline ``t0 + k / rate``; the loop sleeps
until ``spin_s`` before it and busy-waits the rest (``time.sleep`` alone is ~50-100 us
late). A tick that ends past the next deadline does *not* trigger a catch-up burst: the
latest passed deadline is served at once (one late tick), older missed ones are skipped
(counted in the record's ``skipped``), and the loop resumes on the grid. ``lateness_s`` of
a tick is its start minus the earliest deadline not yet served (skipped ones included), so
an overrun shows up there; the supervisor faults when it exceeds its bound. The controller
receives the *measured* dt since the previous tick.

Lockstep mode runs the simulator as fast as it can: virtual time advances by exactly one
period per tick (``backend.sync(k / rate)``), no sleeping, no timing checks.

Safety: every command goes through ``supervisor.filter(sample, command, ...)`` before
``backend.write()``; a plugin exception becomes a latched fault and the safe command in the
same tick. SIGINT/SIGTERM/SIGHUP (when run in the main thread; SIGHUP: the terminal or
ssh session closed) and any exception leave through a
``finally`` that writes the safe command and deactivates the backend. A watchdog thread
(real time only) vents and latches ``watchdog`` if no tick completes for ``watchdog_s``
(e.g. a plugin stuck in an endless loop). Garbage collection is frozen during the run.

A *tick hook* (``hook=``; the session engine) plans each tick: ``hook.before(t, sample,
rod_velocity)`` returns ``(reference_N, reference_rate_N_s, override)`` where ``override``
is ``None`` (run the controller) or a Command that replaces the controller's output (e.g.
SAFE in a state that must vent); ``hook.after(t, sample, command, output, timing)`` sees
what was written (timing = deadline, start, end, lateness in s; the fault if latched).
The hook never bypasses the supervisor: its override goes through ``filter()`` too, and a
hook that raises is a ``plugin_error`` fault with the safe command. ``hook.finished``
(True) ends the run (``stopped_by = "session"``). Every tick's row goes to the in-memory
:class:`~exoapp.control.record.TickLog` (``LoopResult.log``) unless the loop is made with
``keep_log=False`` (a session, whose recorder keeps every tick on disk).

The non-real-time path: :meth:`ControlLoop.post` (thread-safe) or an ``inbox`` queue polled
non-blockingly every ``command_poll_ticks`` ticks carries ``{"op": ...}`` messages:
``stop``, ``reset`` (operator fault reset), ``trip``, ``reference`` (``spec`` mapping).
"""

from __future__ import annotations

import collections
import gc
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any

from exoapp.control.controller import Controller, make_input
from exoapp.control.estimate import VelocityEstimator
from exoapp.control.record import TickLog
from exoapp.control.reference import Reference, make_reference
from exoapp.control.safety import Fault, SafetySupervisor, cause_code, loggable
from exoapp.control.signals import (
    LoopTerminated,
    install_stop_signals,
    pending_signal,
    plugin_failure,
    raise_for_signal,
    signal_number,
    vent_and_restore,
)
from exoapp.control.watchdog import TickStalled, start_watchdog
from exoapp.errors import ConfigError, ExoError
from exoapp.io.bus import Backend

__all__ = ["LoopConfig", "LoopResult", "ControlLoop", "LoopTerminated"]


@dataclass(frozen=True)
class LoopConfig:
    """``rate_hz`` tick rate; ``lockstep`` virtual time as fast as possible; ``spin_s``
    busy-wait window before each deadline; ``velocity_filter_s`` time constant of the rod
    velocity estimate; ``watchdog_s`` (real time; None = off); ``stop_on_fault`` end the
    run when a fault latches (the safe command is written either way);
    ``command_poll_ticks`` inbox polling period; ``freeze_gc`` disable the cyclic GC."""

    rate_hz: float = 1000.0
    lockstep: bool = False
    spin_s: float = 0.0003
    velocity_filter_s: float = 0.01
    watchdog_s: float | None = 0.05
    stop_on_fault: bool = False
    command_poll_ticks: int = 10
    freeze_gc: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.rate_hz, (int, float)) and 0 < self.rate_hz <= 20000):
            raise ConfigError(f"must be in (0, 20000] Hz, got {self.rate_hz!r}",
                              key="rate_hz", value=self.rate_hz)
        if self.watchdog_s is not None and self.watchdog_s <= 0:
            raise ConfigError(f"must be > 0 or None, got {self.watchdog_s!r}",
                              key="watchdog_s", value=self.watchdog_s)
        n = self.command_poll_ticks
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"must be an integer >= 1, got {n!r}",
                              key="command_poll_ticks", value=n)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class LoopResult:
    ticks: int
    duration_s: float          # loop time covered (s)
    wall_s: float              # wall-clock time the run took (s)
    skipped: int               # deadlines skipped after overruns
    stopped_by: str            # "duration", "ticks", "stop", "fault", "signal", "error"
    fault: Fault | None
    log: TickLog | None        # None: the loop was made with ``keep_log=False``
    signum: int | None = None  # the signal that stopped it (stopped_by "signal")


class ControlLoop:
    def __init__(self, backend: Backend, controller: Controller,
                 reference: Reference | dict[str, Any], *,
                 supervisor: SafetySupervisor | None = None,
                 config: LoopConfig | None = None, log: TickLog | None = None,
                 telemetry: Any = None, inbox: Any = None, clock=time.perf_counter,
                 hook: Any = None, keep_log: bool = True) -> None:
        self.backend = backend
        self.controller = controller
        self.reference = make_reference(reference)
        self.hook = hook
        self.supervisor = supervisor or SafetySupervisor()
        self.config = config or LoopConfig()
        # keep_log=False: the hook records every tick itself (a session's recorder), so a
        # second in-memory copy would only cost time
        self.log = (log if log is not None else TickLog()) if keep_log else None
        self.telemetry = telemetry
        self.inbox = inbox
        self._clock = clock
        self._posted: collections.deque = collections.deque()
        self._stop = False
        self._own_signals = False   # run() installed the stop signals (the main thread)
        self._beat = 0.0
        self._t0 = 0.0
        #: loop time already covered by earlier run() calls (time continues across runs)
        self.elapsed_s = 0.0
        self.total_ticks = 0
        self._velocity = VelocityEstimator(self.config.velocity_filter_s)
        self.rod_velocity_m_s = 0.0

    # ------------------------------------------------------------------ control path
    def post(self, message: dict[str, Any]) -> None:
        """Queue a message for the loop (thread-safe); handled between ticks."""
        self._posted.append(message)

    def stop(self) -> None:
        self._stop = True

    def _handle(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "stop":
            self._stop = True
        elif op == "reset":
            self.supervisor.reset()
            try:
                self.controller.reset()
            except BaseException as e:  # a plugin's failure latches a fault
                e = plugin_failure(e, self._own_signals)
                self.supervisor.trip("plugin_error", f"controller reset() raised "
                                                     f"{type(e).__name__}: {e}")
        elif op == "trip":
            self.supervisor.trip("external", str(msg.get("reason", "operator stop")))
        elif op == "reference":
            self.reference = make_reference(msg["spec"])

    def _poll(self) -> None:
        if self._own_signals:
            sig = pending_signal()
            if sig is not None:   # a signal whose exception a plugin caught: it stops us
                raise_for_signal(sig)
        while self._posted:
            self._handle(self._posted.popleft())
        if self.inbox is not None:
            for _ in range(16):
                try:
                    msg = self.inbox.get_nowait()
                except Exception:  # queue.Empty (or a closed queue): nothing to do
                    break
                self._handle(msg)

    # ------------------------------------------------------------------ run
    def run(self, duration_s: float | None = None, max_ticks: int | None = None) -> LoopResult:
        """Run until ``duration_s`` of loop time, ``max_ticks`` ticks, a stop message or (with
        ``stop_on_fault``) a fault. The backend is activated here and always left vented and
        deactivated."""
        cfg = self.config
        if cfg.lockstep and not self.backend.supports_lockstep:
            raise ConfigError(f"backend '{self.backend.name}' runs in real time only; "
                              f"lockstep needs a simulated backend", key="lockstep",
                              value=True)
        period = cfg.period_s
        n_max = math.inf if max_ticks is None else max_ticks
        if duration_s is not None:
            n_max = min(n_max, int(round(duration_s * cfg.rate_hz)))
        in_main = threading.current_thread() is threading.main_thread()
        old_handlers = self._install_signals() if in_main else None
        self._own_signals = old_handlers is not None
        self._vent_told = False
        gc_was = gc.isenabled()
        watchdog = None
        stopped_by = "error"
        signum = None
        ticks = skipped = 0
        wall0 = time.perf_counter()
        k = 0
        try:
            if cfg.freeze_gc:    # collect before activating: a long collect must not starve
                gc.collect()     # a backend's heartbeat thread (CAN) once commands flow
                gc.freeze()
                gc.disable()
            if not self.backend.active:
                self.backend.activate()
            # lockstep time is virtual: counted from 0, not from the wall clock, so the
            # ticks' times (base + k period) do not carry the clock's rounding and a seeded
            # run repeats bit for bit
            t0 = 0.0 if cfg.lockstep else self._clock() + period
            self._beat = self._clock()
            if not cfg.lockstep and cfg.watchdog_s is not None:
                watchdog = self._start_watchdog()
            base = self.elapsed_s
            self._t0 = t0 - base
            prev_start = None
            last_skip = 0
            stopped_by = "duration" if duration_s is not None else "ticks"
            while k < n_max:
                deadline = t0 + k * period
                if cfg.lockstep:
                    start = deadline
                else:
                    self._pace(deadline)
                    start = self._clock()
                dt = period if (cfg.lockstep or prev_start is None) else start - prev_start
                # lateness against the earliest deadline not yet served (skips included)
                lateness = start - deadline + last_skip * period
                self._tick(self.total_ticks, ticks > 0, base + deadline - t0,
                           base + start - t0, dt, lateness, last_skip)
                skipped += last_skip
                ticks += 1
                self.total_ticks += 1
                prev_start = start
                if cfg.lockstep:
                    k += 1
                else:
                    end = self._clock()
                    self._beat = end
                    # the most recent passed deadline is served at once (late), older
                    # missed ones are skipped: at most one late tick, never a burst
                    k_next = max(k + 1, math.floor((end - t0) / period))
                    last_skip = k_next - (k + 1)
                    k = k_next
                if ticks % cfg.command_poll_ticks == 0:
                    self._poll()
                if self._stop:
                    stopped_by = "stop"
                    break
                if self.hook is not None and self.hook.finished:
                    stopped_by = "session"
                    break
                if cfg.stop_on_fault and self.supervisor.latched:
                    stopped_by = "fault"
                    break
        except TickStalled:      # it landed just past the stuck tick: the fault stands
            stopped_by = "fault"
        except (KeyboardInterrupt, LoopTerminated) as e:
            stopped_by = "signal"
            signum = signal_number(e)
            self.supervisor.trip("signal", f"{signal.Signals(signum).name}: loop stopped, "
                                           f"valves vented")
        except ExoError as e:
            self.supervisor.trip("backend_io", str(e))
            raise
        finally:
            # a signal's stop: the hook records the vent as a last row (at the next tick's
            # time), once the safe command is out
            vent_t = self.elapsed_s + (k + 1) * period if stopped_by == "signal" else None
            # the retry sits here, in the frame of the finally: a signal's handler runs
            # as a called function starts, so one landing as _shutdown starts raises
            # into this try (with the handlers spent, the second run is not interrupted)
            try:
                self._shutdown(watchdog, old_handlers, gc_was, vent_t)
            except TickStalled:   # the watchdog's, landing as the way out ran: run it again
                self._shutdown(watchdog, old_handlers, gc_was, vent_t)
            except (KeyboardInterrupt, LoopTerminated):
                self._shutdown(watchdog, old_handlers, gc_was, vent_t)
                raise
            finally:
                self.elapsed_s += k * period
        return LoopResult(ticks=ticks, duration_s=k * period, wall_s=time.perf_counter() - wall0,
                          skipped=skipped, stopped_by=stopped_by, fault=self.supervisor.fault,
                          log=self.log, signum=signum)

    def _pace(self, deadline: float) -> None:
        clock = self._clock
        remaining = deadline - clock() - self.config.spin_s
        if remaining > 0:
            time.sleep(remaining)
        while clock() < deadline:
            pass

    def _tick(self, index: int, judge_timing: bool, deadline: float, start: float, dt: float,
              lateness: float, skipped: int) -> None:
        cfg = self.config
        b, sup = self.backend, self.supervisor
        t = deadline if cfg.lockstep else start
        b.sync(t)
        s = b.read()
        self.rod_velocity_m_s = self._velocity.update(s.t_s, s.rod_position_m)
        hook = self.hook
        err = cmd = override = None
        source = "controller"
        if hook is not None:
            try:
                ref, rate, override = hook.before(t, s, self.rod_velocity_m_s)
            # the planner's (or a profile plugin's) failure is a safety fault too; a
            # plugin's sys.exit() or KeyboardInterrupt as well (only a signal's exceptions
            # leave the loop: plugin_failure)
            except BaseException as e:
                err = plugin_failure(e, self._own_signals)
                ref, rate, override = math.nan, 0.0, None
                source = "the tick hook (a session's planner or profile)"
        else:
            ref, rate = self.reference.value(t), self.reference.rate(t)
        c0 = self._clock()
        if override is not None:
            cmd = override
            try:
                self.controller.reset()    # no integrator wind-up while overridden
            except BaseException as e:
                err = plugin_failure(e, self._own_signals)
        elif err is None:
            inp = make_input(t, dt, ref, s.force_N, s.pressure_a_Pa, s.pressure_b_Pa,
                                  s.rod_position_m, self.rod_velocity_m_s, rate)
            try:
                cmd = self.controller.step(inp)
            except BaseException as e:  # a plugin's failure is a fault, not a crash
                err = plugin_failure(e, self._own_signals)
        elapsed = self._clock() - c0
        timing = not cfg.lockstep
        # tick 0 is the warm-up (first plant step, caches): not judged for lateness
        out = sup.filter(s, cmd, lateness_s=lateness if (timing and judge_timing) else 0.0,
                         plugin_elapsed_s=elapsed if timing else 0.0, plugin_error=err,
                         loop_t_s=t, error_source=source)
        b.write(out)
        if cmd is not None:
            cmd = loggable(cmd)     # a refused return value must not break the record
        end = deadline if cfg.lockstep else self._clock() - self._t0
        fault = sup.fault
        log, telemetry = self.log, self.telemetry
        if log is not None or telemetry is not None:
            nan = math.nan
            row = (index, deadline, start, end, lateness if timing else 0.0, dt, skipped,
                   s.t_s, s.seq, ref, s.force_N, s.pressure_a_Pa, s.pressure_b_Pa,
                   s.rod_position_m, self.rod_velocity_m_s, s.knee_angle_rad,
                   cmd.valve_a_V if cmd is not None else nan,
                   cmd.valve_b_V if cmd is not None else nan, out.valve_a_V, out.valve_b_V,
                   cause_code(fault.cause) if fault is not None else 0, elapsed)
            if log is not None:
                log.append(row)
            if telemetry is not None:
                telemetry.push(row)
        if hook is not None:
            hook.after(t, s, cmd, out, (deadline, start, end, lateness), fault)

    # ------------------------------------------------------------------ safety exits
    def _install_signals(self):
        return install_stop_signals()

    def _shutdown(self, watchdog, old_handlers, gc_was: bool,
                  vent_t: float | None = None) -> None:
        # no signal may interrupt the way out (signals.vent_and_restore)
        def vent() -> None:
            try:
                if watchdog is not None:
                    watchdog[1].set()
                    watchdog[0].join(timeout=1.0)
                try:
                    self.backend.write_safe()
                    record = getattr(self.hook, "vented", None)
                    if vent_t is not None and record is not None and not self._vent_told:
                        self._vent_told = True        # once (the way out may run twice)
                        try:
                            record(vent_t, self.supervisor.fault)
                        except Exception:   # the record must not stop the way out
                            pass
                finally:
                    self.backend.deactivate()
            finally:
                if self.config.freeze_gc:
                    gc.unfreeze()
                    if gc_was:
                        gc.enable()
        vent_and_restore(old_handlers, vent)

    def _start_watchdog(self):
        return start_watchdog(self)
