"""Test doubles: a first-order pneumatic backend (no exoapp.sim needed).

Each chamber pressure relaxes towards supply (valve above 5 V) or atmosphere (below 5 V)
at a rate proportional to the opening: ``dP/dt = |u| / tau (P_target - P)``, ``u = (V-5)/5``.
The force is ``Pa Aa - Pb Ab - Patm Arod`` at a fixed rod position, so the vented state
(both valves at 0 V) gives zero force. Fault injection: ``overrides`` replaces channel
values; ``freeze`` repeats the previous sample (stale); ``fail_read`` raises.
"""

from __future__ import annotations

import dataclasses
import json
import math

from exoapp.io.bus import Backend
from exoapp.io.channels import SAFE_COMMAND, Command, Sample

P_ATM = 101325.0


class FirstOrderBackend(Backend):
    name = "double"
    supports_lockstep = True

    def _configure(self, config):
        self.supply_Pa = float(config.get("supply_Pa", 7.0e5))
        self.tau_s = float(config.get("tau_s", 0.05))
        bore, rod = float(config.get("bore_m", 0.027)), float(config.get("rod_m", 0.008))
        self.area_a = math.pi / 4 * bore ** 2
        self.area_rod = math.pi / 4 * rod ** 2
        self.area_b = self.area_a - self.area_rod
        self.rod_m = float(config.get("rod_position_m", 0.09))
        self.dump_path = config.get("dump_path")
        self.pa = self.pb = P_ATM
        self.t = 0.0
        self.seq = 0
        self.cmd = SAFE_COMMAND
        self.writes: list[tuple[float, Command]] = []
        self.overrides: dict[str, float] = {}
        self.freeze = False
        self.fail_read = False
        self._last: Sample | None = None
        self.n_writes = 0

    def force(self) -> float:
        return self.pa * self.area_a - self.pb * self.area_b - P_ATM * self.area_rod

    def _relax(self, p: float, v: float, dt: float) -> float:
        u = (v - 5.0) / 5.0
        target = self.supply_Pa if u > 0 else P_ATM
        return target + (p - target) * math.exp(-abs(u) * dt / self.tau_s)

    def _sync(self, t_s):
        dt = t_s - self.t
        if dt <= 0:
            return
        self.pa = self._relax(self.pa, self.cmd.valve_a_V, dt)
        self.pb = self._relax(self.pb, self.cmd.valve_b_V, dt)
        self.t = t_s

    def _read(self):
        if self.fail_read:
            raise OSError("injected read failure")
        if self.freeze and self._last is not None:
            return self._last
        self.seq += 1
        s = Sample(t_s=self.t, pressure_a_Pa=self.pa, pressure_b_Pa=self.pb,
                   force_N=self.force(), rod_position_m=self.rod_m, seq=self.seq)
        if self.overrides:
            s = dataclasses.replace(s, **self.overrides)
        self._last = s
        return s

    def _write(self, command):
        self.cmd = command
        self.n_writes += 1
        if len(self.writes) < 200000:
            self.writes.append((self.t, command))

    def _close(self):
        if self.dump_path:
            with open(self.dump_path, "w") as f:
                json.dump({"last": [self.cmd.valve_a_V, self.cmd.valve_b_V],
                           "n_writes": self.n_writes, "closed": True}, f)


class ModelPlantBackend(Backend):
    """Fixed-rod pneumatic plant built from exoapp.model (valves with spool lag, orifice
    flows, isothermal chambers), integrated with explicit substeps. No friction/motion."""

    name = "model_double"
    supports_lockstep = True

    def _configure(self, config):
        from exoapp.model.device import load_device
        self.dev = load_device(config.get("device"))
        c = self.dev.cylinder
        self.x = float(config.get("rod_position_m", 0.5 * c.stroke_m))
        self.substep = float(config.get("substep_s", 1e-4))
        self.pa = self.pb = self.dev.supply.atmosphere_Pa
        self.spool_a = self.spool_b = 0.0
        self.t = 0.0
        self.seq = 0
        self.cmd = SAFE_COMMAND

    def force(self):
        from exoapp.model.pneumatics import piston_force
        return piston_force(self.dev.cylinder, self.pa, self.pb, self.dev.supply.atmosphere_Pa)

    def _sync(self, t_s):
        from exoapp.model.pneumatics import pressure_derivatives
        from exoapp.model.valve import spool_step, valve_mass_flow
        d = self.dev
        ps, patm = d.supply.pressure_Pa, d.supply.atmosphere_Pa
        while self.t < t_s - 1e-12:
            h = min(self.substep, t_s - self.t)
            self.spool_a = spool_step(self.spool_a, self.cmd.valve_a_V, h,
                                      d.valve_a.time_constant_s)
            self.spool_b = spool_step(self.spool_b, self.cmd.valve_b_V, h,
                                      d.valve_b.time_constant_s)
            ma = valve_mass_flow(d.valve_a, self.spool_a, self.pa, ps, patm)
            mb = valve_mass_flow(d.valve_b, self.spool_b, self.pb, ps, patm)
            dpa, dpb = pressure_derivatives(d.cylinder, self.x, 0.0, self.pa, self.pb, ma, mb)
            self.pa = max(1.0, self.pa + h * dpa)
            self.pb = max(1.0, self.pb + h * dpb)
            self.t += h

    def _read(self):
        self.seq += 1
        return Sample(t_s=self.t, pressure_a_Pa=self.pa, pressure_b_Pa=self.pb,
                      force_N=self.force(), rod_position_m=self.x, seq=self.seq)

    def _write(self, command):
        self.cmd = command
