"""``can`` backend: the actuator box on a CAN bus, through python-can and a DBC protocol.

The box (or its emulator, :mod:`exoapp.sim.canbox`) speaks the protocol of
:mod:`exoapp.io.can_protocol`; the hardware file (default ``exo_box_can``) names the DBC,
the role/signal mapping and the timing (``docs/hardware.md``). The options and the timing
are read, and the bus opened, by :mod:`exoapp.io.can_config`.

Configuration keys (all optional):

======================  =================================================================
``hardware``            hardware file or shipped name (default ``exo_box_can``)
``bus``                 python-can keyword arguments (``interface``, ``channel``,
                        ``bitrate``, ...) over the hardware file's ``[bus]`` over python-can's
                        own configuration (``can.util.load_config``), checked against
                        python-can's keys (:mod:`exoapp.io.can_bus_keys`); or a ready
                        ``can.BusABC`` (not shut down by the backend)
``python_can_config``   path of a python-can config file; ``python_can_context`` its section
``timing``              overrides of the hardware file's ``[timing]`` keys
``lockstep_box``        an in-process box with ``advance(dt_s)`` (the emulator): lockstep
                        mode, ``sync()`` steps it and every timeout runs on that virtual clock
======================  =================================================================

Link supervision (details and the protocol table: ``docs/hardware.md``): host heartbeat
every ``heartbeat_period_s`` (a thread in real time, from ``sync`` in lockstep) plus one
setpoint per ``write``; ``configure`` fails with :class:`~exoapp.errors.BackendTimeout` if
the box never appears within ``connect_timeout_s``; ``activate`` arms it with a new epoch;
``read`` raises :class:`~exoapp.errors.BackendTimeout` when no valid box heartbeat or
sensor sample arrived for ``heartbeat_timeout_s`` and :class:`~exoapp.errors.BackendIOError`
when the box vented itself or the link failed (bus-off, error-passive if
``on_error_passive = "fault"``, a send buffer full for ``heartbeat_timeout_s``; a single full
buffer drops that setpoint, never retried). Rejected frames (CRC, length, stale or
out-of-order counter) are counted in ``health``; a read with no newer complete sample
returns the previous one (same ``seq``: the supervisor's staleness check decides). Any
failure latches (and flushes the TX buffer where the interface can) until re-activation.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any

from exoapp.errors import BackendIOError, BackendTimeout, BackendUnavailable, ConfigError
from exoapp.io.bus import Backend
from exoapp.io.can_config import INSTALL_HINT
from exoapp.io.channels import Command, Sample

__all__ = ["CanBackend", "INSTALL_HINT"]


class CanBackend(Backend):
    name = "can"

    def __init__(self) -> None:
        super().__init__()
        try:
            import can  # noqa: F401
        except ImportError as e:
            raise BackendUnavailable(f"backend 'can' needs python-can: {INSTALL_HINT}") from e
        self._bus = None
        self._own_bus = False
        self._hb_thread: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._tx_lock = threading.Lock()
        self.health: collections.Counter = collections.Counter()

    # ------------------------------------------------------------------ configure
    def check_config(self, config=None) -> dict[str, Any]:
        from exoapp.io.can_config import check_config   # opens no bus

        return check_config(dict(config or {}))

    def _configure(self, config: dict[str, Any]) -> None:
        from exoapp.io.can_config import check_options, load_timing, open_bus
        from exoapp.io.can_protocol import AliveCounter, SensorAssembler, load_protocol

        check_options(config)
        if self._bus is not None:          # re-configure: release the old bus first
            self._close()
        self.protocol, root = load_protocol(config.get("hardware", "exo_box_can"))
        root.only(("name", "description", "bus", "timing", "protocol"))
        self.hardware_file = root.file
        self.timing = tm = load_timing(root, config.get("timing"))
        box = config.get("lockstep_box")
        if box is not None and not callable(getattr(box, "advance", None)):
            raise ConfigError("must have an advance(dt_s) method (the in-process emulator)",
                              key="backend.lockstep_box", value=box)
        self._box = box
        self.supports_lockstep = box is not None
        self._box_step = getattr(box, "period", tm.sample_period_s) if box else 0.0
        self._vt = 0.0
        self._last_sync: float | None = None
        self._bus, self._own_bus, self.bus_label = open_bus(root.table("bus", required=False),
                                                            config)
        self.emg_muscles = self.protocol.emg_muscles
        self._counters = collections.defaultdict(
            lambda: AliveCounter(self.protocol.counter_modulus("sensors")))
        self._assembler = SensorAssembler(self.protocol.sensor_names,
                                          self.protocol.counter_modulus("sensors"))
        self._tx_count = collections.Counter()
        self._sample: Sample | None = None
        self._sensor_seen = self._hb_seen = -math.inf
        self.box_state, self.box_fault, self.box_epoch = -1, 0, 0
        self._period_seen: float | None = None
        self._epoch, self._arm = 0, False
        self._link_fault: str | None = None
        self._tx_fail_since: float | None = None
        self._next_hb = 0.0
        self.health.clear()
        try:
            self._send_heartbeat()
            if not self._box:
                self._hb_stop.clear()
                self._hb_thread = threading.Thread(target=self._hb_loop, daemon=True,
                                                   name="exoapp-can-heartbeat")
                self._hb_thread.start()
            if not self._pump(lambda: self._hb_seen > -math.inf and self._sample is not None,
                              tm.connect_timeout_s):
                what = "heartbeat" if self._hb_seen == -math.inf else "sensor sample"
                foreign = self.health["rx_foreign"]
                hint = (f"; {foreign} frame(s) with ids the hardware file's protocol does "
                        f"not define arrived: its frame ids (or its DBC) do not match the "
                        f"box's?") if foreign else ""
                raise BackendTimeout(
                    f"backend 'can': the actuator box never appeared on {self.bus_label} "
                    f"(no valid {what} within {tm.connect_timeout_s * 1e3:.0f} ms; "
                    f"rejected frames: {self._rejected()}{hint})")
        except BaseException:
            self._close()
            raise

    # ------------------------------------------------------------------ time and pumping
    def _now(self) -> float:
        return self._vt if self._box is not None else time.monotonic()

    def _sync(self, t_s: float) -> None:
        if self._box is None:
            return
        last, self._last_sync = self._last_sync, t_s
        if last is None or t_s <= last:
            return
        self._advance(t_s - last)

    def _advance(self, dt: float) -> None:
        self._box.advance(dt)
        self._vt += dt
        if self._vt >= self._next_hb - 1e-12:
            self._send_heartbeat()

    def _pump(self, done, timeout_s: float) -> bool:
        """Process frames until ``done()`` or ``timeout_s`` (lockstep: stepping the box)."""
        deadline = self._now() + timeout_s
        while True:
            self._drain()
            if done():
                return True
            if self._now() >= deadline:
                return False
            if self._box is not None:
                self._advance(self._box_step)
            else:
                self._drain(min(0.005, max(0.0, deadline - self._now())))

    def _drain(self, wait_s: float = 0.0) -> None:
        import can
        bus = self._bus
        while True:
            try:
                msg = bus.recv(wait_s)
            except (can.CanError, OSError) as e:
                self._link_error(e, "receive")
                return
            if msg is None:
                return
            wait_s = 0.0
            self._on_message(msg)

    # ------------------------------------------------------------------ receiving
    def _on_message(self, msg) -> None:
        from exoapp.io.can_errors import classify_error_frame
        from exoapp.io.can_protocol import FAULT

        h = self.health
        if msg.is_error_frame:
            kind = classify_error_frame(msg)
            h[f"error_frame_{kind}"] += 1
            if kind == "bus_off":
                self._latch(f"the CAN controller went bus-off on {self.bus_label}")
            elif kind == "error_passive" and self.timing.on_error_passive == "fault":
                self._latch(f"the CAN controller went error-passive on {self.bus_label}")
            return
        fr = self.protocol.decode(msg)
        if fr is None:
            h["rx_foreign"] += 1
            return
        if not fr.ok:
            h[f"rx_rejected_{fr.reason}"] += 1
            return
        verdict = self._counters[fr.message].check(fr.counter)
        if verdict != "ok":
            h[f"rx_rejected_{verdict}"] += 1
            return
        h["rx_frames"] += 1
        now = self._now()
        v = fr.values
        if fr.role == "sensors":
            values = self._assembler.add(fr)
            if values is not None:
                self._sensor_seen = now
                self._sample = self._make_sample(values)
        elif fr.role == "box_heartbeat":
            self._hb_seen = now
            self.box_state, self.box_fault = int(v["state"]), int(v["fault"])
            self.box_epoch = int(v["epoch"])
            p = v.get("sample_period_s", 0.0)
            if self._period_seen is None and p > 0:
                self._period_seen = p
        elif fr.role == "box_fault":
            self.box_state, self.box_fault = int(v.get("state", FAULT)), int(v["fault"])
            h["box_fault_frames"] += 1

    def _make_sample(self, v: dict[str, float]) -> Sample:
        seq = self._assembler.seq
        period = self._period_seen or self.timing.sample_period_s
        emg = tuple(v[c] for c in self.protocol.emg_channels)
        return Sample(seq * period, v["pressure_a_Pa"], v["pressure_b_Pa"], v["force_N"],
                      v["rod_position_m"], v.get("knee_angle_rad", math.nan), emg, seq)

    def _rejected(self) -> int:
        return sum(n for k, n in self.health.items() if k.startswith("rx_rejected"))

    # ------------------------------------------------------------------ link faults
    def _latch(self, reason: str) -> None:
        if self._link_fault is None:
            self._link_fault = reason
            self.health["link_faults"] += 1
        self._flush_tx()

    def _flush_tx(self) -> None:
        try:
            self._bus.flush_tx_buffer()
            self.health["tx_flushes"] += 1
        except Exception:  # NotImplementedError on many interfaces; never fatal here
            self.health["tx_flush_unsupported"] += 1

    def _link_error(self, e: BaseException, what: str) -> None:
        from exoapp.io.can_errors import classify_exception

        kind = classify_exception(e)
        self.health[f"{what}_{kind}"] += 1
        now = self._now()
        if kind == "tx_full" and what == "send":
            if self._tx_fail_since is None:
                self._tx_fail_since = now
            if now - self._tx_fail_since > self.timing.heartbeat_timeout_s:
                self._latch(f"cannot transmit on {self.bus_label} for "
                            f"{(now - self._tx_fail_since) * 1e3:.0f} ms (send buffer full)")
        elif kind == "bus_off":
            self._latch(f"bus-off on {self.bus_label} ({what}: {e})")
        else:
            self._latch(f"{what} failed on {self.bus_label}: {type(e).__name__}: {e}")

    def _check_link(self) -> None:
        """Raise if the link or the box failed; any failure latches (and flushes TX)."""
        from exoapp.io.can_protocol import ARMED, BOX_STATES, FAULT_CODES

        if self._link_fault is not None:
            raise BackendIOError(f"backend 'can': {self._link_fault}; the box vents on its "
                                 f"own; deactivate and activate to resume")
        now, tmo = self._now(), self.timing.heartbeat_timeout_s
        for seen, what in ((self._hb_seen, "box heartbeat"),
                           (self._sensor_seen, "sensor sample")):
            if now - seen > tmo:
                msg = (f"no valid {what} for {(now - seen) * 1e3:.1f} ms (heartbeat timeout "
                       f"{tmo * 1e3:.0f} ms) on {self.bus_label}; rejected frames: "
                       f"{self._rejected()}")
                self._latch(msg)
                raise BackendTimeout(f"backend 'can': {msg}")
        if self._arm and (self.box_state != ARMED or self.box_epoch != self._epoch):
            msg = (f"the actuator box vented itself (state "
                   f"{BOX_STATES.get(self.box_state, self.box_state)}, fault "
                   f"{FAULT_CODES.get(self.box_fault, self.box_fault)}, epoch "
                   f"{self.box_epoch}, ours {self._epoch})")
            self._latch(msg)
            raise BackendIOError(f"backend 'can': {msg}")

    # ------------------------------------------------------------------ sending
    def _send(self, role: str, values: dict[str, float]) -> bool:
        import can
        with self._tx_lock:
            self._tx_count[role] += 1
            msg = self.protocol.encode(role, values, self._tx_count[role])
            try:
                self._bus.send(msg, timeout=self.timing.send_timeout_s)
            except (can.CanError, OSError) as e:
                self._link_error(e, "send")
                return False
        self._tx_fail_since = None
        self.health["tx_frames"] += 1
        return True

    def _send_heartbeat(self) -> None:
        from exoapp.io.can_protocol import HOST_ARM, HOST_DISARM

        self._next_hb = self._now() + self.timing.heartbeat_period_s
        self._send("host_heartbeat", {"state": HOST_ARM if self._arm else HOST_DISARM,
                                      "epoch": self._epoch})

    def _hb_loop(self) -> None:
        while not self._hb_stop.wait(self.timing.heartbeat_period_s):
            try:
                self._send_heartbeat()
            except Exception:  # pragma: no cover - the thread must never die silently
                self.health["heartbeat_errors"] += 1

    def emergency_stop(self, reason: int = 1) -> bool:
        """Send the emergency-stop frame (if the protocol has one): the box vents and
        latches FAULT(estop). Best effort; True if the frame was handed to the bus."""
        if not self.protocol.has("host_estop") or self._bus is None:
            return False
        return self._send("host_estop", {"reason": reason})

    # ------------------------------------------------------------------ bus hooks
    def _activate(self) -> None:
        from exoapp.io.can_protocol import ARMED

        self._link_fault = None
        self._tx_fail_since = None
        self._epoch = max(self.box_epoch, self._epoch) % 255 + 1
        self._arm = True
        self._send_heartbeat()
        tmo = self.timing.connect_timeout_s
        ok = self._pump(lambda: self.box_state == ARMED and self.box_epoch == self._epoch, tmo)
        if not ok:
            self._arm = False
            self._send_heartbeat()
            raise BackendTimeout(f"backend 'can': the actuator box did not arm with epoch "
                                 f"{self._epoch} within {tmo * 1e3:.0f} ms "
                                 f"on {self.bus_label}")

    def _deactivate(self) -> None:
        self._arm = False
        self._send_heartbeat()

    def _close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=1.0)
            self._hb_thread = None
        if self._bus is not None:
            try:
                self._arm = False
                self._send_heartbeat()
            finally:
                if self._own_bus:
                    self._bus.shutdown()
                self._bus = None

    def _read(self) -> Sample:
        wait_s = self.timing.read_wait_s
        if self._box is None and wait_s > 0:
            last = self._sample.seq if self._sample is not None else -1
            deadline = time.monotonic() + wait_s
            self._drain()
            while self._sample.seq == last and time.monotonic() < deadline:
                self._drain(max(0.0, deadline - time.monotonic()))
        else:
            self._drain()
        self._check_link()
        return self._sample

    def _write(self, command: Command) -> None:
        safe = command.is_safe()
        if self._link_fault is not None and not safe:
            raise BackendIOError(f"backend 'can': {self._link_fault}; setpoint not sent")
        sent = self._send("setpoint", {"valve_a_V": command.valve_a_V,
                                       "valve_b_V": command.valve_b_V, "epoch": self._epoch})
        if not sent and not safe and self._link_fault is not None:
            raise BackendIOError(f"backend 'can': {self._link_fault}")
        if not sent:
            self.health["setpoints_dropped"] += 1

    # ------------------------------------------------------------------ inspection
    def status(self) -> dict[str, Any]:
        from exoapp.io.can_protocol import BOX_STATES, FAULT_CODES

        return {"bus": self.bus_label, "hardware": self.hardware_file,
                "box_state": BOX_STATES.get(self.box_state, str(self.box_state)),
                "box_fault": FAULT_CODES.get(self.box_fault, str(self.box_fault)),
                "box_epoch": self.box_epoch, "epoch": self._epoch,
                "link_fault": self._link_fault, "health": dict(self.health)}
