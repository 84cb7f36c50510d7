"""A fake of the small nidaqmx surface the ``nidaq`` backend uses, and tests of the fake.

Written from nidaqmx's documented behaviour (nidaqmx 1.x docstrings and error codes):

* ``Task()``; ``ai_channels.add_ai_voltage_chan(physical_channel, name_to_assign_to_channel,
  terminal_config, min_val, max_val, units)``; ``ao_channels.add_ao_voltage_chan(...)``
  returning an AO channel whose ``ao_idle_output_behavior`` setter raises -200452 where the
  device does not support it (M Series); ``timing.cfg_samp_clk_timing(rate, sample_mode,
  samps_per_chan)`` (continuous: ``samps_per_chan`` sizes the buffer);
  ``in_stream.avail_samp_per_chan``, ``in_stream.over_write``; ``start/stop/close``;
* ``read(number_of_samples_per_channel, timeout)``: a list per channel (a list of lists for
  several channels) once the number is given; waits for the samples up to ``timeout``
  (simulated time advances), else ``DaqReadError`` -200284 ("Some or all of the samples
  requested have not yet been acquired"); when the application lets the buffer fill
  (DO_NOT_OVERWRITE_UNREAD_SAMPLES) the acquisition fails with ``DaqReadError`` -200279
  ("The application is not able to keep up with the hardware acquisition") until restarted;
* ``write(data, auto_start, timeout)`` on demand: one sample per channel; values outside the
  channel range -> -200561; after a watchdog expiry -> -200678; an unplugged device -> -201003
  on every call; an unknown device -> -200220, a missing channel -> -200170; a second running
  AI task on the device -> -50103 (one AI timing engine);
* ``system.Device(name)`` (no DAQmx call) whose ``product_type`` reads NI MAX's record
  (-200220 for a name DAQmx does not know); ``system.System.local().devices.device_names``;
* ``system.WatchdogTask(device_name, task_name, timeout)``: -200662 on devices without a
  watchdog timer (USB-6229); else ``cfg_watchdog_ao_expir_states`` (``types.AOExpirationState``),
  ``start``, ``reset_timer``, ``stop``, ``expired``, ``clear_expiration``; on expiry the AO
  channels take their expiration states;
* ``errors.DaqError(message, error_code, task_name)`` with ``.error_code``;
  ``DaqNotFoundError`` from ``Task()`` when the runtime is "not installed".

Time is a manual clock (``FakeClock``): deterministic, and a blocking read just advances it.
AI voltages come from ``device.signals[physical_channel]`` (float or callable of t), or from
``device.source(t, physical_channel)`` if set; AI readings saturate at the selected range and
are quantized to 16 bits.
"""

from __future__ import annotations

import collections
import enum
import math
import types

import pytest


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += max(0.0, dt)


# ---------------------------------------------------------------------- errors, constants
class Error(Exception):
    pass


class DaqNotFoundError(Error):
    pass


class DaqNotSupportedError(Error):
    pass


class DaqError(Error):
    def __init__(self, message, error_code, task_name=""):
        self._error_code = int(error_code)
        if str(error_code) not in message:
            message = f"{message}\n\nStatus Code: {error_code}"
        super().__init__(message)

    @property
    def error_code(self):
        return self._error_code


class DaqReadError(DaqError):
    def __init__(self, message, error_code, samps_per_chan_read, task_name=""):
        super().__init__(message, error_code, task_name)
        self.samps_per_chan_read = samps_per_chan_read


class DaqWriteError(DaqError):
    def __init__(self, message, error_code, samps_per_chan_written, task_name=""):
        super().__init__(message, error_code, task_name)
        self.samps_per_chan_written = samps_per_chan_written


class TerminalConfiguration(enum.Enum):
    RSE = 10083
    NRSE = 10078
    DIFF = 10106
    PSEUDO_DIFF = 12529
    DEFAULT = -1


class AcquisitionType(enum.Enum):
    FINITE = 10178
    CONTINUOUS = 10123
    HW_TIMED_SINGLE_POINT = 12522


class VoltageUnits(enum.Enum):
    VOLTS = 10348


class OverwriteMode(enum.Enum):
    OVERWRITE_UNREAD_SAMPLES = 10252
    DO_NOT_OVERWRITE_UNREAD_SAMPLES = 10159


class AOIdleOutputBehavior(enum.Enum):
    ZERO_VOLTS = 12526
    HIGH_IMPEDANCE = 12527
    MAINTAIN_EXISTING_VALUE = 12528


class WatchdogAOExpirState(enum.Enum):
    VOLTAGE = 10322
    CURRENT = 10134
    NO_CHANGE = 10160


AOExpirationState = collections.namedtuple(
    "AOExpirationState", ["physical_channel", "expiration_state", "output_type"])

MSG = {
    -200279: "The application is not able to keep up with the hardware acquisition.",
    -200284: "Some or all of the samples requested have not yet been acquired.",
    -200220: "Device identifier is invalid.",
    -200170: "Physical channel specified does not exist on this device.",
    -200077: "Requested value is not a supported value for this property.",
    -200452: "Specified property is not supported by the device or is not applicable to "
             "the task.",
    -200561: "Attempted writing analog data that is too large or too small.",
    -200662: "Watchdog Timer is not supported by this device.",
    -200678: "Write failed, because the watchdog timer expired.",
    -201003: "Device cannot be accessed. Possible causes: Device is no longer present.",
    -50103: "The specified resource is reserved. The operation could not be completed as "
            "specified.",
}


def daq_error(code, cls=DaqError, **kw):
    return cls(MSG[code], code, **kw) if cls is DaqError else cls(MSG[code], code, 0)


# ---------------------------------------------------------------------- device
class FakeDevice:
    AI_RANGES = (0.2, 1.0, 5.0, 10.0)     # M Series (USB-6229) input ranges, +-V

    def __init__(self, name="Dev1", product_type="USB-6229", n_ai=32, n_ao=4,
                 watchdog=False, idle_behavior=False, clock=None) -> None:
        self.name, self.product_type = name, product_type
        self.n_ai, self.n_ao = n_ai, n_ao
        self.watchdog, self.idle_behavior = watchdog, idle_behavior
        self.clock = clock or FakeClock()
        self.signals: dict[str, object] = {}
        self.source = None
        self.ao_V = {f"{name}/ao{i}".lower(): 0.0 for i in range(n_ao)}  # power-up ~0 V
        self.ao_log: list[tuple[float, str, float]] = []
        self.present = True
        self.ai_busy = None
        self.wdt = None

    def voltage(self, phys: str, t: float) -> float:
        if self.source is not None:
            return self.source(t, phys)
        s = self.signals.get(phys.lower(), 0.0)
        return s(t) if callable(s) else float(s)

    def set_ao(self, phys: str, v: float) -> None:
        self.ao_V[phys.lower()] = v
        self.ao_log.append((self.clock(), phys.lower(), v))

    def check(self) -> None:
        if not self.present:
            raise daq_error(-201003)
        w = self.wdt
        if w is not None and w.running and not w.expired and \
                self.clock() - w.last_reset > w.timeout:
            w.expired = True
            for phys, state in w.states.items():
                self.set_ao(phys, state)


class FakeDriver:
    """The fake ``nidaqmx`` package: ``Task``, ``constants``, ``errors``, ``system``,
    ``types``; ``devices`` by name; ``installed=False`` makes ``Task()`` raise
    DaqNotFoundError."""

    def __init__(self, *devices: FakeDevice, installed: bool = True) -> None:
        self.devices = {d.name.lower(): d for d in (devices or (FakeDevice(),))}
        self.installed = installed
        self.tasks: list[FakeTask] = []
        drv = self
        self.constants = types.SimpleNamespace(
            TerminalConfiguration=TerminalConfiguration, AcquisitionType=AcquisitionType,
            VoltageUnits=VoltageUnits, OverwriteMode=OverwriteMode,
            AOIdleOutputBehavior=AOIdleOutputBehavior,
            WatchdogAOExpirState=WatchdogAOExpirState, READ_ALL_AVAILABLE=-1)
        self.errors = types.SimpleNamespace(
            Error=Error, DaqError=DaqError, DaqReadError=DaqReadError,
            DaqWriteError=DaqWriteError, DaqNotFoundError=DaqNotFoundError,
            DaqNotSupportedError=DaqNotSupportedError)
        self.types = types.SimpleNamespace(AOExpirationState=AOExpirationState)

        def watchdog_task(device_name, task_name="", timeout=10):
            return FakeWatchdog(drv.device(device_name), timeout)

        class Device:          # nidaqmx.system.Device: properties query DAQmx
            def __init__(self, name):
                drv.runtime()
                self.name = name

            @property
            def product_type(self):             # NI MAX's record: also while unplugged
                d = drv.devices.get(self.name.lower())
                if d is None:
                    raise daq_error(-200220)
                return d.product_type

        class System:
            @staticmethod
            def local():
                drv.runtime()
                names = [d.name for d in drv.devices.values()]
                return types.SimpleNamespace(devices=types.SimpleNamespace(device_names=names))
        self.system = types.SimpleNamespace(WatchdogTask=watchdog_task, Device=Device,
                                            System=System)

    def runtime(self) -> None:
        if not self.installed:
            raise DaqNotFoundError("Could not find an installation of NI-DAQmx.")

    def device(self, name: str) -> FakeDevice:
        d = self.devices.get(name.lower())
        if d is None:
            raise daq_error(-200220)
        d.check()
        return d

    def Task(self, new_task_name=""):  # noqa: N802 - the nidaqmx name
        self.runtime()
        t = FakeTask(self, new_task_name)
        self.tasks.append(t)
        return t

    def module(self) -> types.ModuleType:
        """A module object (for sys.modules['nidaqmx'])."""
        m = types.ModuleType("nidaqmx")
        for k in ("Task", "constants", "errors", "system", "types"):
            setattr(m, k, getattr(self, k))
        return m


class FakeWatchdog:
    def __init__(self, device: FakeDevice, timeout: float) -> None:
        if not device.watchdog:
            raise daq_error(-200662)
        self.device, self.timeout = device, float(timeout)
        self.states: dict[str, float] = {}
        self.running = self.expired = False
        self.last_reset = 0.0
        device.wdt = self

    def cfg_watchdog_ao_expir_states(self, expiration_states):
        for e in expiration_states:
            assert e.output_type is WatchdogAOExpirState.VOLTAGE
            self.states[e.physical_channel.lower()] = float(e.expiration_state)

    def start(self):
        self.running, self.last_reset = True, self.device.clock()

    def reset_timer(self):
        self.device.check()
        self.last_reset = self.device.clock()

    def clear_expiration(self):
        self.expired = False

    def stop(self):
        self.running = False

    def close(self):
        self.running = False
        self.device.wdt = None


class _Chan:
    def __init__(self, task, phys, name, lo, hi, term=None):
        dev_name, _, rest = phys.partition("/")
        self.device = task.driver.device(dev_name)
        kind, n = rest[:2].lower(), rest[2:]
        limit = self.device.n_ai if kind == "ai" else self.device.n_ao
        if kind not in ("ai", "ao") or not n.isdigit() or int(n) >= limit:
            raise daq_error(-200170)
        if not lo < hi:
            raise DaqError("Minimum is not less than maximum.", -200082)
        self.phys, self.name, self.lo, self.hi, self.term = phys, name or phys, lo, hi, term
        if kind == "ai":
            need = max(abs(lo), abs(hi))
            fits = [r for r in FakeDevice.AI_RANGES if r >= need - 1e-12]
            if not fits:
                raise daq_error(-200077)
            self.range = fits[0]
        elif max(abs(lo), abs(hi)) > 10.0 + 1e-12:
            raise daq_error(-200077)
        self._idle = AOIdleOutputBehavior.MAINTAIN_EXISTING_VALUE

    @property
    def ao_idle_output_behavior(self):
        return self._idle

    @ao_idle_output_behavior.setter
    def ao_idle_output_behavior(self, val):
        if not self.device.idle_behavior:
            raise daq_error(-200452)
        self._idle = val


class FakeTask:
    def __init__(self, driver: FakeDriver, name: str) -> None:
        self.driver, self.name = driver, name
        self.ai: list[_Chan] = []
        self.ao: list[_Chan] = []
        self.rate = None
        self.buffer = 0
        self.running = self.closed = False
        self.failed = None
        self.read_pos = 0
        self.t_start = 0.0
        task = self
        self.ai_channels = types.SimpleNamespace(add_ai_voltage_chan=self._add_ai)
        self.ao_channels = types.SimpleNamespace(add_ao_voltage_chan=self._add_ao)
        self.timing = types.SimpleNamespace(cfg_samp_clk_timing=self._timing)

        class InStream:
            over_write = OverwriteMode.DO_NOT_OVERWRITE_UNREAD_SAMPLES

            @property
            def avail_samp_per_chan(self):
                return task._available()
        self.in_stream = InStream()

    def _dev(self) -> FakeDevice:
        d = (self.ai or self.ao)[0].device
        d.check()
        return d

    def _add_ai(self, physical_channel, name_to_assign_to_channel="",
                terminal_config=TerminalConfiguration.DEFAULT, min_val=-5.0, max_val=5.0,
                units=VoltageUnits.VOLTS, custom_scale_name=""):
        ch = _Chan(self, physical_channel, name_to_assign_to_channel, min_val, max_val,
                   terminal_config)
        self.ai.append(ch)
        return ch

    def _add_ao(self, physical_channel, name_to_assign_to_channel="", min_val=-10.0,
                max_val=10.0, units=VoltageUnits.VOLTS, custom_scale_name=""):
        ch = _Chan(self, physical_channel, name_to_assign_to_channel, min_val, max_val)
        self.ao.append(ch)
        return ch

    def _timing(self, rate, source="", active_edge=None, sample_mode=AcquisitionType.FINITE,
                samps_per_chan=1000):
        if not 0 < rate * max(1, len(self.ai)) <= 250_000:
            raise daq_error(-200077)
        self.rate, self.mode, self.buffer = float(rate), sample_mode, int(samps_per_chan)

    def start(self):
        d = self._dev()
        if self.ai:
            if d.ai_busy is not None and d.ai_busy is not self:
                raise daq_error(-50103)
            d.ai_busy = self
            self.t_start, self.read_pos, self.failed = d.clock(), 0, None
        self.running = True

    def stop(self):
        if self.ai and self.running:
            self._dev().ai_busy = None
        self.running = False

    def close(self):
        if self.running:
            self.stop()
        self.closed = True

    def _acquired(self) -> int:
        return int(math.floor((self._dev().clock() - self.t_start) * self.rate + 1e-9))

    def _available(self) -> int:
        if not self.running:
            return 0
        self._dev()
        n = self._acquired() - self.read_pos
        if n > self.buffer:
            self.failed = -200279
        if self.failed:
            raise daq_error(self.failed, DaqReadError)
        return n

    def read(self, number_of_samples_per_channel=None, timeout=10.0):
        if not self.running:
            self.start()
        d = self._dev()
        n = 1 if number_of_samples_per_channel in (None, -1) else number_of_samples_per_channel
        avail = self._available()
        if number_of_samples_per_channel == -1:
            n = max(avail, 0)
        if avail < n:
            need = (self.read_pos + n) / self.rate - (d.clock() - self.t_start)
            if need > timeout + 1e-12:
                d.clock.advance(timeout)
                raise daq_error(-200284, DaqReadError)
            d.clock.advance(need + 1e-9)
        rows = []
        for ch in self.ai:
            r = ch.range
            row = []
            for k in range(self.read_pos, self.read_pos + n):
                v = d.voltage(ch.phys, self.t_start + k / self.rate)
                v = min(r * 1.02, max(-r * 1.02, v))
                row.append(round(v / (2 * r) * 65536) * (2 * r) / 65536)
            rows.append(row)
        self.read_pos += n
        if number_of_samples_per_channel is None:
            return rows[0][0] if len(rows) == 1 else [row[0] for row in rows]
        return rows[0] if len(rows) == 1 else rows

    def write(self, data, auto_start=True, timeout=10.0):
        d = self._dev()
        values = [data] if not isinstance(data, (list, tuple)) else list(data)
        if d.wdt is not None and d.wdt.expired:
            raise daq_error(-200678, DaqWriteError)
        for ch, v in zip(self.ao, values):
            if not ch.lo - 1e-9 <= v <= ch.hi + 1e-9:
                raise daq_error(-200561, DaqWriteError)
        for ch, v in zip(self.ao, values):
            d.set_ao(ch.phys, float(v))
        return 1


# ---------------------------------------------------------------------- tests of the fake
@pytest.fixture
def drv():
    return FakeDriver(FakeDevice())


def test_fake_reads_wait_then_time_out_with_200284(drv):
    t = drv.Task()
    t.ai_channels.add_ai_voltage_chan("Dev1/ai0", min_val=-10.0, max_val=10.0)
    t.timing.cfg_samp_clk_timing(1000.0, sample_mode=AcquisitionType.CONTINUOUS,
                                 samps_per_chan=100)
    drv.devices["dev1"].signals["dev1/ai0"] = 2.5
    t.start()
    assert t.read(number_of_samples_per_channel=3, timeout=1.0) == pytest.approx([2.5] * 3,
                                                                                 abs=1e-3)
    assert drv.devices["dev1"].clock() == pytest.approx(0.003, abs=1e-6)
    with pytest.raises(DaqReadError) as ei:
        t.read(number_of_samples_per_channel=50, timeout=0.01)
    assert ei.value.error_code == -200284


def test_fake_buffer_overflow_is_200279_until_restart(drv):
    t = drv.Task()
    t.ai_channels.add_ai_voltage_chan("Dev1/ai0", min_val=0.0, max_val=10.0)
    t.timing.cfg_samp_clk_timing(1000.0, sample_mode=AcquisitionType.CONTINUOUS,
                                 samps_per_chan=100)
    t.start()
    drv.devices["dev1"].clock.advance(0.2)
    for _ in range(2):
        with pytest.raises(DaqReadError) as ei:
            t.read(number_of_samples_per_channel=1)
        assert ei.value.error_code == -200279
    t.stop()
    t.start()
    assert t.read(number_of_samples_per_channel=1) == [0.0]


def test_fake_device_errors_and_shapes(drv):
    t = drv.Task()
    with pytest.raises(DaqError) as ei:
        t.ai_channels.add_ai_voltage_chan("Dev9/ai0")
    assert ei.value.error_code == -200220
    with pytest.raises(DaqError) as ei:
        t.ai_channels.add_ai_voltage_chan("Dev1/ai40")
    assert ei.value.error_code == -200170
    t.ai_channels.add_ai_voltage_chan("Dev1/ai0")
    t.ai_channels.add_ai_voltage_chan("Dev1/ai1")
    t.timing.cfg_samp_clk_timing(100.0, sample_mode=AcquisitionType.CONTINUOUS,
                                 samps_per_chan=10)
    assert isinstance(t.read(), list) and len(t.read()) == 2        # 1 sample, 2 channels
    assert len(t.read(number_of_samples_per_channel=2)) == 2        # [[..],[..]]
    with pytest.raises(DaqError) as ei:
        drv.system.WatchdogTask("Dev1", timeout=0.05)
    assert ei.value.error_code == -200662                          # USB-6229: no WDT
    ao = drv.Task()
    c = ao.ao_channels.add_ao_voltage_chan("Dev1/ao0", min_val=0.0, max_val=10.0)
    with pytest.raises(DaqError) as ei:
        c.ao_idle_output_behavior = AOIdleOutputBehavior.ZERO_VOLTS
    assert ei.value.error_code == -200452
    with pytest.raises(DaqWriteError):
        ao.write(11.0)
    drv.devices["dev1"].present = False
    with pytest.raises(DaqError) as ei:
        ao.write(1.0)
    assert ei.value.error_code == -201003
