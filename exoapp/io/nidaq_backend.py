"""``nidaq`` backend: the thesis rig on an NI DAQ (USB-6229) through the ``nidaqmx`` package.

**Not run on hardware in this project**: it is tested against a fake of the small nidaqmx
surface it uses (``tests/io/test_nidaq_fake.py``), written from nidaqmx's documented
behaviour and error codes. Choosing it without the driver raises
:class:`~exoapp.errors.BackendUnavailable` with an install hint (when the backend is built,
never at import, never a fallback to ``sim``).

Configuration keys: ``hardware`` (hardware file or shipped name, default
``thesis_rig_nidaq``; schema :mod:`exoapp.io.nidaq_config`), ``daq`` and ``watchdog``
(overrides of those tables).

* The device, first (no task exists, nothing is written): ``[daq] device`` must be a name
  DAQmx knows and, where the file gives ``[daq] product_type``, report that product
  (``nidaqmx.system.Device(device).product_type``, :func:`same_product`); else a
  :class:`~exoapp.errors.ConfigError` naming the hardware file, the key, the expected value
  and the found one (the devices DAQmx knows, for an unknown name). ``status()`` reports the
  product found.
* Inputs: one AI task, every mapped channel as a voltage channel (terminal configuration,
  range), sampled continuously by the device clock (``sample_rate_Hz``) into a buffer of
  ``buffer_s``. Each ``read`` takes *every* sample acquired since the last one (so the
  buffer never fills while the loop keeps up; at least one, waiting up to
  ``read_timeout_s``) and returns the newest, scaled to SI (``last_block_V`` keeps the whole
  block, ``last_volts`` the newest raw volts). ``t_s`` is the device clock
  (samples / rate), ``seq`` the sample count.
* Outputs: one on-demand AO task with the two valves; the safe voltages are written as soon
  as the task exists (configure), before and after every activation, and at close.
* Watchdog (``[watchdog] mode``): ``hardware`` needs a DAQmx watchdog timer task
  (``nidaqmx.system.WatchdogTask`` with AO expiration states at the safe voltages, reset on
  every write; C Series/cDAQ class devices); ``host`` uses a heartbeat thread of the backend
  that writes the safe voltages and latches (writes refused until re-activation) when a
  non-safe command has been held for ``timeout_s`` without a new write; ``auto`` (default)
  tries the hardware watchdog and falls back to the host heartbeat (the USB-6229 has no
  watchdog timer). The AO idle output behaviour is set to 0 V where the device supports it
  (``ao_idle_output_behavior``; not on M Series, whose outputs hold their last value when a
  task stops; their power-up state is ~0 V). ``watchdog_report`` says what is in force. A
  host-side heartbeat cannot act if the whole process dies: the USB-6229 then holds its last
  voltages -- a rig needs a hardware air dump / kill switch (docs/hardware.md).
* Errors: every ``nidaqmx.errors.DaqError`` becomes a typed exoapp error carrying the DAQmx
  code (``error_code``): input buffer overwritten / FIFO overflow (-200279, -200222,
  -200361) -> :class:`DaqmxIOError`; samples not available in time (-200284, -200221,
  -200560) -> :class:`DaqmxTimeout`; device gone (-201003, -200324, -200045) ->
  :class:`DaqmxIOError`; unknown device or reserved resource (-200220, -50103) ->
  :class:`~exoapp.errors.BackendUnavailable` (but -200220 for ``[daq] device`` itself is the
  ConfigError above); bad channel or range (-200170, -200086,
  -200077, -200082) during configure -> :class:`~exoapp.errors.ConfigError` naming the
  hardware file, key and value; anything else -> :class:`DaqmxIOError`
  (:mod:`exoapp.io.nidaq_errors`).
"""

from __future__ import annotations

import threading
import time
from typing import Any

from exoapp.errors import BackendUnavailable, ConfigError, ExoError
from exoapp.io.bus import Backend
from exoapp.io.channels import SAFE_COMMAND, Command, Sample
from exoapp.io.nidaq_errors import (_UNSUPPORTED, _WDT_EXPIRED, UNKNOWN_DEVICE, DaqmxIOError,
                                    DaqmxTimeout, daq_error)

__all__ = ["NidaqBackend", "DaqmxIOError", "DaqmxTimeout", "INSTALL_HINT", "daq_error"]

INSTALL_HINT = ("install the NI-DAQmx runtime from National Instruments (or 'python -m "
                "nidaqmx installdriver') and the Python driver with: pip install "
                "'exoapp[nidaq]'")
_KEYS = ("hardware", "daq", "watchdog")



def same_product(want: str, found: str) -> bool:
    """DAQmx's product type ``found`` is the hardware file's ``want``: equal, case and
    spacing aside, or a variant of it in parentheses (a file's "USB-6229" is the
    "USB-6229 (BNC)" too: the connectors differ, not the channels)."""
    w, f = (" ".join(x.split()).casefold() for x in (want, found))
    return f == w or (f.startswith(w + " (") and f.endswith(")"))

class NidaqBackend(Backend):
    name = "nidaq"

    def __init__(self, driver: Any = None) -> None:
        super().__init__()
        if driver is None:
            try:
                import nidaqmx
                import nidaqmx.constants
                import nidaqmx.errors
                import nidaqmx.system
                import nidaqmx.types  # noqa: F401
            except ImportError as e:
                raise BackendUnavailable(f"backend 'nidaq' needs the nidaqmx driver: "
                                         f"{INSTALL_HINT}") from e
            driver = nidaqmx
        self._nx = driver
        self._ai = self._ao = self._wdt = None
        self._ai_running = False
        self._hb: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self.watchdog_report: dict[str, str] = {}
        self.product_type: str | None = None    # what DAQmx reports for [daq] device
        self.last_volts: dict[str, float] = {}
        self.last_block_V: list[list[float]] = []

    # ------------------------------------------------------------------ errors
    def _guard(self, what: str, fn, *args, key=None, value=None, **kw):
        try:
            return fn(*args, **kw)
        except self._nx.errors.DaqError as e:
            raise daq_error(e, what, file=self.rig.file, key=key, value=value) from e
        except (self._nx.errors.DaqNotFoundError, self._nx.errors.DaqNotSupportedError) as e:
            raise BackendUnavailable(f"backend 'nidaq': the NI-DAQmx runtime is missing "
                                     f"({e}); {INSTALL_HINT}") from e

    # ------------------------------------------------------------------ configure
    def check_config(self, config=None) -> dict[str, Any]:
        from exoapp.io.nidaq_config import check_config   # creates no task

        return check_config(dict(config or {}), _KEYS)

    def _configure(self, config: dict[str, Any]) -> None:
        from exoapp.io.nidaq_config import check_keys, load_nidaq_rig

        check_keys(config, _KEYS)
        if self._ao is not None:
            self._close()
        self.rig = load_nidaq_rig(config.get("hardware", "thesis_rig_nidaq"),
                                  {k: config.get(k) for k in ("daq", "watchdog")})
        self.emg_muscles = self.rig.emg_muscles
        try:
            self._open()
        except BaseException:
            self._close_tasks()
            raise

    def _check_device(self) -> None:
        """Before any task exists (nothing written): ``[daq] device`` is a device DAQmx
        knows and, if the file gives ``product_type``, that product (:func:`same_product`);
        else a ConfigError naming the key, the expected and the found value."""
        nx, rig = self._nx, self.rig
        self.product_type = None
        try:
            found = self._guard(f"query the device {rig.device!r}",
                                lambda: str(nx.system.Device(rig.device).product_type),
                                key="daq.device", value=rig.device)
        except BackendUnavailable as e:
            if getattr(e, "error_code", None) != UNKNOWN_DEVICE:
                raise
            try:
                here = ", ".join(nx.system.System.local().devices.device_names) or "none"
            except Exception:  # only for the hint: the error stands without it
                here = "unknown"
            raise ConfigError(f"DAQmx knows no device {rig.device!r} (DAQmx {UNKNOWN_DEVICE}; "
                              f"devices here: {here}): give the name NI MAX shows",
                              file=rig.file, key="daq.device", value=rig.device) from e
        self.product_type = found
        want = rig.product_type
        if want is not None and not same_product(want, found):
            raise ConfigError(f"expected {want!r}, DAQmx reports {found!r} for device "
                              f"{rig.device!r}: the file is for another DAQ (nothing was "
                              f"written)", file=rig.file, key="daq.product_type", value=want)

    def _open(self) -> None:
        nx, rig = self._nx, self.rig
        c = nx.constants
        self._check_device()
        self._ai = self._guard("create the AI task", nx.Task)
        for ch in rig.inputs:
            key = f"inputs.{ch.name}.physical_channel"
            self._guard(f"add AI channel {ch.physical_channel}",
                        self._ai.ai_channels.add_ai_voltage_chan, ch.physical_channel,
                        name_to_assign_to_channel=ch.name,
                        terminal_config=c.TerminalConfiguration[ch.terminal_config],
                        min_val=ch.min_V, max_val=ch.max_V, units=c.VoltageUnits.VOLTS,
                        key=key, value=ch.physical_channel)
        self._guard("configure the AI sample clock", self._ai.timing.cfg_samp_clk_timing,
                    rig.sample_rate_Hz, sample_mode=c.AcquisitionType.CONTINUOUS,
                    samps_per_chan=rig.buffer_samples, key="daq.sample_rate_Hz",
                    value=rig.sample_rate_Hz)
        self._guard("set the AI overwrite mode", setattr, self._ai.in_stream, "over_write",
                    c.OverwriteMode.DO_NOT_OVERWRITE_UNREAD_SAMPLES)
        self._ao = self._guard("create the AO task", nx.Task)
        chans = []
        for ch in rig.outputs:
            chans.append(self._guard(
                f"add AO channel {ch.physical_channel}", self._ao.ao_channels.add_ao_voltage_chan,
                ch.physical_channel, name_to_assign_to_channel=ch.name, min_val=ch.min_V,
                max_val=ch.max_V, units=c.VoltageUnits.VOLTS,
                key=f"outputs.{ch.name}.physical_channel", value=ch.physical_channel))
        self._set_idle_behaviour(chans)
        self._write_volts(SAFE_COMMAND, "write the safe voltages")
        self._setup_watchdog()

    def _set_idle_behaviour(self, chans) -> None:
        if self.rig.idle_output == "off":
            self.watchdog_report["idle_output"] = "not requested"
            return
        try:
            for ch in chans:
                ch.ao_idle_output_behavior = self._nx.constants.AOIdleOutputBehavior.ZERO_VOLTS
            self.watchdog_report["idle_output"] = "0 V when no generation runs"
        except self._nx.errors.DaqError as e:
            self.watchdog_report["idle_output"] = (
                f"not supported by the device (DAQmx {e.error_code}): the outputs hold "
                f"their last value when a task stops")

    def _setup_watchdog(self) -> None:
        rig, nx = self.rig, self._nx
        self.watchdog_report["host_heartbeat"] = (
            f"safe voltages after {rig.watchdog_timeout_s * 1e3:.0f} ms without a command")
        self.watchdog_report["power_up"] = "device default (about 0 V on M Series: vented)"
        if rig.watchdog_mode == "host":
            self.watchdog_report["hardware_watchdog"] = "not requested (mode host)"
            return
        try:
            wdt = nx.system.WatchdogTask(rig.device, timeout=rig.watchdog_timeout_s)
            try:
                c = nx.constants
                wdt.cfg_watchdog_ao_expir_states([
                    nx.types.AOExpirationState(ch.physical_channel, ch.scale(0.0),
                                               c.WatchdogAOExpirState.VOLTAGE)
                    for ch in rig.outputs])
            except BaseException:
                wdt.close()
                raise
        except nx.errors.DaqError as e:
            if rig.watchdog_mode == "hardware" and e.error_code in _UNSUPPORTED:
                raise ConfigError(f"{self.product_type or rig.device} has no hardware "
                                  f"watchdog timer (DAQmx {e.error_code}); use mode 'auto' "
                                  f"or 'host'", file=rig.file, key="watchdog.mode",
                                  value=rig.watchdog_mode) from e
            if e.error_code not in _UNSUPPORTED:
                raise daq_error(e, "create the hardware watchdog", file=rig.file,
                                key="watchdog.mode", value=rig.watchdog_mode) from e
            self.watchdog_report["hardware_watchdog"] = (
                f"not supported by {self.product_type or rig.device} (DAQmx {e.error_code}):"
                f" host heartbeat only")
            return
        self._wdt = wdt
        self.watchdog_report["hardware_watchdog"] = (
            f"armed while active: {rig.watchdog_timeout_s * 1e3:.0f} ms, expiration state "
            f"= safe voltages")

    # ------------------------------------------------------------------ AI
    def _start_ai(self) -> None:
        if self._ai_running:
            self._guard("stop the AI task", self._ai.stop)
        self._guard("start the AI task", self._ai.start)
        self._ai_running = True
        self._n_since_start = 0
        now = time.monotonic()
        if not hasattr(self, "_t0"):
            self._t0, self._seq = now, 0
        self._t_base = now - self._t0

    def _read(self) -> Sample:
        if not self._ai_running:
            self._start_ai()
        ai, rig = self._ai, self.rig
        avail = self._guard("query available samples",
                            lambda: ai.in_stream.avail_samp_per_chan)
        n = max(1, int(avail))
        data = self._guard("read", ai.read, number_of_samples_per_channel=n,
                           timeout=rig.read_timeout_s)
        if len(rig.inputs) == 1:
            data = [data]
        got = len(data[0])
        self._n_since_start += got
        self._seq += got
        self.last_block_V = data
        v = {}
        for ch, row in zip(rig.inputs, data):
            self.last_volts[ch.name] = row[-1]
            v[ch.name] = ch.scale(row[-1])
        emg = tuple(v[c.name] for c in rig.inputs if c.name.startswith("emg_"))
        t = self._t_base + (self._n_since_start - 1) / rig.sample_rate_Hz
        return Sample(t, v["pressure_a_Pa"], v["pressure_b_Pa"], v["force_N"],
                      v["rod_position_m"], v.get("knee_angle_rad", float("nan")), emg,
                      self._seq)

    # ------------------------------------------------------------------ AO
    def _write_volts(self, command: Command, what: str) -> None:
        a, b = self.rig.outputs
        volts = [a.scale(command.valve_a_V), b.scale(command.valve_b_V)]
        try:
            self._guard(what, self._ao.write, volts, auto_start=True,
                        timeout=self.rig.write_timeout_s)
        except DaqmxIOError as e:
            # an expired hardware watchdog holds the outputs at its expiration states,
            # which are the safe voltages: a safe write has nothing left to do
            if not (command.is_safe() and e.error_code in _WDT_EXPIRED):
                raise
            self.watchdog_report["expired"] = "the hardware watchdog expired"

    def _write(self, command: Command) -> None:
        safe = command.is_safe()
        if self._tripped and not safe:
            raise DaqmxIOError(f"backend 'nidaq': the host heartbeat vented the valves "
                               f"({self._tripped}); deactivate and activate to resume")
        self._write_volts(command, "write")
        if self._wdt is not None:
            self._guard("reset the hardware watchdog", self._wdt.reset_timer)
        self._last_write = time.monotonic()
        self._holding = not safe

    _tripped: str | None = None
    _last_write = 0.0
    _holding = False          # the outputs hold a non-safe command

    def _heartbeat(self) -> None:
        """Vent if a non-safe command is held for ``timeout_s`` without a new write (while
        the outputs are at the safe voltages there is nothing to undo)."""
        limit = self.rig.watchdog_timeout_s
        while not self._hb_stop.wait(limit / 4):
            idle = time.monotonic() - self._last_write
            if idle > limit and self._holding and self._tripped is None:
                self._tripped = f"no command for {idle * 1e3:.0f} ms"
                try:
                    self.write_safe()
                except ExoError:
                    pass

    # ------------------------------------------------------------------ lifecycle
    def _activate(self) -> None:
        self._tripped, self._holding = None, False
        self._start_ai()                        # a fresh buffer for the run
        if self._wdt is not None:
            if getattr(self._wdt, "expired", False):
                self._guard("clear the watchdog expiration", self._wdt.clear_expiration)
            self._guard("start the hardware watchdog", self._wdt.start)
        self._last_write = time.monotonic()
        self._hb_stop.clear()
        self._hb = threading.Thread(target=self._heartbeat, name="exoapp-nidaq-heartbeat",
                                    daemon=True)
        self._hb.start()

    def _stop_heartbeat(self) -> None:
        self._hb_stop.set()
        if self._hb is not None and self._hb is not threading.current_thread():
            self._hb.join(timeout=1.0)
        self._hb = None

    def _deactivate(self) -> None:
        self._stop_heartbeat()
        if self._wdt is not None:
            self._guard("stop the hardware watchdog", self._wdt.stop)
        if self._ai_running:
            self._ai_running = False
            self._guard("stop the AI task", self._ai.stop)

    def _close(self) -> None:
        self._stop_heartbeat()
        first: BaseException | None = None
        if self._ao is not None:
            try:
                self._write_volts(SAFE_COMMAND, "write the safe voltages at close")
            except ExoError as e:
                first = e
        try:
            self._close_tasks()
        except ExoError as e:
            first = first or e
        if first is not None:
            raise first

    def _close_tasks(self) -> None:
        first = None
        for attr in ("_wdt", "_ao", "_ai"):
            task = getattr(self, attr)
            setattr(self, attr, None)
            if task is None:
                continue
            try:
                task.close()
            except Exception as e:  # DaqError and friends: close the others first
                first = first or e
        self._ai_running = False
        if first is not None:
            raise daq_error(first, "close the tasks") from first

    def status(self) -> dict[str, Any]:
        rig = self.rig
        return {"hardware": rig.file, "device": rig.device,
                "product_type": self.product_type or rig.product_type,
                "sample_rate_Hz": rig.sample_rate_Hz, "buffer_samples": rig.buffer_samples,
                "watchdog": dict(self.watchdog_report), "tripped": self._tripped}
