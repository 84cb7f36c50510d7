"""Run the control loop isolated from any UI: a process of its own.

Why a process (docs/realtime.md): a Textual UI (or any Python consumer) in the same
interpreter shares the GIL with the loop; a UI frame that holds it for a few milliseconds
would stall ticks. In a separate process (``spawn``, so no UI threads or locks are
inherited) the loop keeps its own GIL, its own CPU (``cpu``) and optionally a real-time
scheduling priority (``realtime_priority``, SCHED_FIFO where permitted).

* Telemetry out: every tick's row (:data:`exoapp.control.record.FIELDS`) is pushed into a
  :class:`~exoapp.control.telemetry.SharedRing` in shared memory. The loop never blocks on
  it; the UI polls :meth:`LoopProcess.read_telemetry` whenever it likes.
* Commands in: a ``multiprocessing.Queue``; the loop polls it non-blockingly every
  ``command_poll_ticks`` ticks (``stop``, ``reset``, ``trip``, ``reference``).
* Result: at the end the child sends a summary (and, if asked, the full tick log) through a
  one-shot Pipe.

:class:`RunSpec` is plain data (picklable), so the child builds backend, controller,
reference and supervisor itself from names: ``backend`` may be a registry name or a
``"module:Class"`` path, ``controller`` likewise.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exoapp.control.controller import load_controller
from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.record import FIELDS, TickLog
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.control.telemetry import SharedRing
from exoapp.errors import ExoError
from exoapp.io.registry import open_backend

__all__ = ["RunSpec", "build_loop", "apply_realtime_settings", "LoopProcess", "RunSummary"]


@dataclass(frozen=True)
class RunSpec:
    backend: str = "sim"
    backend_config: dict[str, Any] = field(default_factory=dict)
    controller: str = "pi"
    controller_params: dict[str, Any] = field(default_factory=dict)
    reference: dict[str, Any] = field(default_factory=lambda: {"kind": "constant",
                                                               "force_N": 0.0})
    loop: LoopConfig = field(default_factory=LoopConfig)
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    duration_s: float | None = None
    cpu: int | None = None
    realtime_priority: int | None = None


@dataclass(frozen=True)
class RunSummary:
    ticks: int
    stopped_by: str
    fault: str | None
    skipped: int
    wall_s: float
    error: str | None = None
    log: np.ndarray | None = None


def build_loop(spec: RunSpec, *, telemetry: Any = None, inbox: Any = None,
               log: TickLog | None = None) -> ControlLoop:
    backend = open_backend(spec.backend, spec.backend_config)
    try:
        controller = load_controller(spec.controller, **spec.controller_params)
    except BaseException:
        backend.close()
        raise
    if log is None and spec.duration_s is not None:   # sized up front: no growth mid-run
        log = TickLog(int(spec.duration_s * spec.loop.rate_hz) + 1024)
    return ControlLoop(backend, controller, spec.reference,
                       supervisor=SafetySupervisor(spec.limits), config=spec.loop,
                       telemetry=telemetry, inbox=inbox, log=log)


def apply_realtime_settings(cpu: int | None, priority: int | None) -> list[str]:
    """Pin to ``cpu`` and/or take SCHED_FIFO ``priority``; returns what could not be done."""
    notes = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, AttributeError, ValueError) as e:
            notes.append(f"cpu {cpu}: {e}")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as e:
            notes.append(f"SCHED_FIFO {priority}: {e}")
    return notes


def _child_main(spec: RunSpec, ring_name: str, capacity: int, inbox, conn,
                return_log: bool) -> None:
    ring = SharedRing(capacity, len(FIELDS), name=ring_name)
    try:
        apply_realtime_settings(spec.cpu, spec.realtime_priority)
        loop = build_loop(spec, telemetry=ring, inbox=inbox)
        try:
            res = loop.run(duration_s=spec.duration_s)
        finally:
            loop.backend.close()
        summary = RunSummary(ticks=res.ticks, stopped_by=res.stopped_by,
                             fault=str(res.fault) if res.fault else None,
                             skipped=res.skipped, wall_s=res.wall_s,
                             log=res.log.data.copy() if return_log else None)
    except ExoError as e:
        summary = RunSummary(0, "error", None, 0, 0.0, error=str(e))
    except BaseException as e:  # pragma: no cover - reported to the parent
        summary = RunSummary(0, "error", None, 0, 0.0,
                             error=f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
    try:
        conn.send(summary)
    except (OSError, EOFError):  # parent gone
        pass
    finally:
        conn.close()
        ring.close()


class LoopProcess:
    """The loop in its own process; see the module doc."""

    def __init__(self, spec: RunSpec, *, ring_capacity: int = 8192,
                 start_method: str = "spawn", return_log: bool = False) -> None:
        self.spec = spec
        self._ctx = mp.get_context(start_method)
        self.ring = SharedRing(ring_capacity, len(FIELDS))
        self.inbox = self._ctx.Queue()
        self._recv, send = self._ctx.Pipe(duplex=False)
        self.process = self._ctx.Process(
            target=_child_main, name="exoapp-loop", daemon=True,
            args=(spec, self.ring.name, ring_capacity, self.inbox, send, return_log))
        self._send_end = send
        self.summary: RunSummary | None = None

    def start(self) -> "LoopProcess":
        self.process.start()
        self._send_end.close()
        return self

    @property
    def alive(self) -> bool:
        """The process runs and has not delivered its result (poll this, not is_alive():
        a child with a large log waits for the parent to take the result)."""
        return self.result(0.0) is None and self.process.is_alive()

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def read_telemetry(self) -> tuple[np.ndarray, int]:
        """New telemetry rows since the last call (never blocks) and how many were missed."""
        return self.ring.read_new()

    def send(self, message: dict[str, Any]) -> None:
        self.inbox.put(message)

    def result(self, timeout: float | None = None) -> RunSummary | None:
        """The child's summary once it is done (waits up to ``timeout``)."""
        if self.summary is None and self._recv.poll(timeout):
            try:
                self.summary = self._recv.recv()
            except EOFError:
                self.summary = RunSummary(0, "error", None, 0, 0.0,
                                          error="loop process died without a result")
        return self.summary

    def join(self, timeout: float | None = None) -> RunSummary | None:
        res = self.result(timeout)
        self.process.join(timeout=5.0 if res is not None else 0.1)
        return res

    def stop(self, timeout: float = 5.0) -> RunSummary | None:
        """Ask the loop to stop; SIGTERM (the loop vents) if it does not; kill at last."""
        if self.process.is_alive():
            self.send({"op": "stop"})
            res = self.result(timeout)
            if res is None and self.process.is_alive():
                self.process.terminate()
                res = self.result(timeout)
            self.process.join(timeout)
            if self.process.is_alive():  # pragma: no cover
                self.process.kill()
                self.process.join(1.0)
        return self.result(0.0)

    def close(self) -> None:
        self.stop()
        self.inbox.close()
        self.inbox.join_thread()
        self.ring.close()

    def __enter__(self) -> "LoopProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
