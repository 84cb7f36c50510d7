"""Shared helpers for the control tests."""

from __future__ import annotations

import math
import signal

from exoapp.control.controller import Controller, ControllerInput
from exoapp.io.channels import Command
from tests.doubles import FirstOrderBackend


class FakeClock:
    """Monotonic fake clock: every call advances 1 us; ``jump`` adds time."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        self.t += 1e-6
        return self.t

    def jump(self, dt: float) -> None:
        self.t += dt


class InjectingBackend(FirstOrderBackend):
    """First-order double with a scheduled injection: from time ``at_s`` on, ``action``
    (a callable taking the backend) is applied before each read."""

    def _configure(self, config):
        super()._configure(config)
        self.at_s = float(config.get("at_s", math.inf))
        self.action = config.get("action")
        self.fired = 0

    def _read(self):
        if self.t >= self.at_s - 1e-9 and self.action is not None:
            self.fired += 1
            self.action(self)
        return super()._read()


class ScriptedController(Controller):
    """A PI-like effort ``gain * error`` with a hook ``on_step(inp, n)`` for misbehaving."""

    name = "scripted"

    class Params:  # minimal stand-in: no parameters
        def __init__(self, **kw):
            pass

    def __init__(self, on_step=None, gain=0.02):
        self.on_step = on_step
        self.gain = gain
        self.n = 0
        super().__init__()

    def _step(self, inp: ControllerInput) -> Command:
        self.n += 1
        if self.on_step is not None:
            r = self.on_step(inp, self.n)
            if r is not None:
                return r
        return Command.from_effort(self.gain * (inp.force_ref_N - inp.force_N))


class SignalledBackend(FirstOrderBackend):
    """First-order double that delivers ``SIG`` to this process once, 0.2 s into a run (a
    Ctrl-C or kill while a command's loop runs; the handler runs in the main thread)."""

    SIG = None

    def _configure(self, config):
        super()._configure(config)
        self.sent = False

    def _read(self):
        if not self.sent and self.t >= 0.2:
            self.sent = True
            signal.raise_signal(self.SIG)
        return super()._read()


class SigintBackend(SignalledBackend):
    SIG = signal.SIGINT


class SigtermBackend(SignalledBackend):
    SIG = signal.SIGTERM
