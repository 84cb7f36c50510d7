"""Surface EMG: synthesis for the simulator and the standard envelope processor.

Synthesis (:class:`EmgSynth`, the simulator side)
-------------------------------------------------
Per electrode muscle, the raw (amplified) signal is

    emg(t) = mvc_rms_V * a(t)^k * n(t)  +  noise_rms_V * w(t)  +  hum_V sin(2 pi f_hum t + phi)

``n`` unit-variance Gaussian noise with the classic surface-EMG spectrum (Shwedyk et al.
1977; Hogan & Mann 1980): ``PSD(f) ~ f^2 / ((f^2 + f_l^2)(f^2 + f_h^2)^2)`` with
``spectrum_Hz = (f_l, f_h) = (60, 120)`` Hz (power peaking near 70 Hz, median ~100 Hz),
limited by the amplifier band ``band_Hz`` (20-450 Hz); ``a`` the muscle activation (the
activation dynamics and the electromechanical delay live in the nervous system: the EMG
follows the activation, the force follows it ``electromechanical_delay_s`` later), ``w``
white measurement noise of
the amplifier/electrodes, plus optional mains hum. Blocks of ``block_s`` (10 ms) are made
at once with numpy for the electrode muscles only; the activation is held over a block.
The band-limited noise is pre-filtered in chunks with carried filter state (continuous
across chunks). DAQ quantization and faults (electrode lift-off) are applied by the
sensor layer.

Processing (:class:`EnvelopeProcessor`, usable on raw EMG from any backend)
--------------------------------------------------------------------------
The standard linear envelope: band-pass (Butterworth, 20-450 Hz), full-wave rectify,
low-pass (Butterworth, 6 Hz), normalize to the MVC envelope. Streaming with carried state:
``process(block)`` uses ``scipy.signal.sosfilt`` with ``zi``; ``update(sample)`` is the
same filter for one sample in plain Python (transposed direct form II, the state layout of
``sosfilt``), for a per-tick loop; the two can be mixed. Non-finite samples are processed
as 0 V and counted in ``bad_samples``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from exoapp.errors import ConfigError

__all__ = ["EmgParams", "EmgSynth", "EnvelopeProcessor", "mvc_reference_V", "shaping_sos"]


@dataclass(frozen=True)
class EmgParams:
    """EMG synthesis parameters (V at the DAQ input, i.e. after the amplifier)."""

    mvc_rms_V: float = 1.0
    band_Hz: tuple[float, float] = (20.0, 450.0)
    spectrum_Hz: tuple[float, float] = (60.0, 120.0)
    shaping_order: int = 1
    amplitude_exponent: float = 1.0
    noise_rms_V: float = 0.01
    hum_V: float = 0.0
    hum_Hz: float = 50.0
    block_s: float = 0.01

    def __post_init__(self) -> None:
        for k in ("mvc_rms_V", "amplitude_exponent", "noise_rms_V", "hum_V", "hum_Hz",
                  "block_s"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ConfigError(f"must be a finite number >= 0, got {v!r}",
                                  key=f"emg.{k}", value=v)
        lo, hi = self.band_Hz
        if not 0 < lo < hi:
            raise ConfigError(f"must be (low, high) with 0 < low < high, got {self.band_Hz!r}",
                              key="emg.band_Hz", value=self.band_Hz)
        if self.block_s <= 0 or self.amplitude_exponent <= 0:
            raise ConfigError("block_s and amplitude_exponent must be > 0", key="emg")
        fl, fh = self.spectrum_Hz
        if not 0 < fl <= fh:
            raise ConfigError(f"must be (f_l, f_h) with 0 < f_l <= f_h, got "
                              f"{self.spectrum_Hz!r}", key="emg.spectrum_Hz",
                              value=self.spectrum_Hz)


def shaping_sos(params: EmgParams, fs: float) -> np.ndarray:
    """SOS of the EMG shaping filter: ``s / ((s + w_l)(s + w_h)^2)`` (bilinear, pre-warped)
    cascaded with a Butterworth band-pass of order ``shaping_order`` on ``band_Hz``."""
    fl, fh = params.spectrum_Hz
    warp = [2 * fs * math.tan(math.pi * f / fs) for f in (min(fl, 0.45 * fs),
                                                           min(fh, 0.45 * fs))]
    z, p, k = signal.bilinear_zpk([0.0], [-warp[0], -warp[1], -warp[1]], 1.0, fs)
    shape = signal.zpk2sos(z, p, k)
    band = signal.butter(params.shaping_order, _band(params.band_Hz, fs), btype="bandpass",
                         fs=fs, output="sos")
    return np.vstack([shape, band])


def _band(band: tuple[float, float], fs: float) -> tuple[float, float]:
    lo, hi = band
    hi = min(hi, 0.45 * fs)
    if lo >= hi:
        raise ConfigError(f"EMG band {band!r} Hz does not fit the sample rate {fs:g} Hz")
    return lo, hi


class EmgSynth:
    """Raw-EMG generator for ``n`` electrode channels at sample rate ``fs`` (Hz).

    Noise (band-limited, white, hum) is generated ``chunk`` samples at a time with numpy
    and kept as lists; a block is then assembled in plain Python (cheaper than numpy for
    a 10-sample block).
    """

    def __init__(self, params: EmgParams, n: int, fs: float, rng: np.random.Generator,
                 chunk: int = 2048):
        self.p, self.n, self.fs = params, int(n), float(fs)
        self.rng = rng
        self.block = max(1, int(round(params.block_s * fs)))
        self.sos = shaping_sos(params, fs)
        imp = np.zeros(16384)
        imp[0] = 1.0
        self.gain = 1.0 / math.sqrt(float(np.sum(signal.sosfilt(self.sos, imp) ** 2)))
        self.zi = np.zeros((self.sos.shape[0], self.n, 2))
        self.chunk = max(int(chunk), self.block)
        self.phase = rng.uniform(0, 2 * math.pi, self.n)
        self.index = 0       # sample index of the next block
        self._pos = self.chunk
        self._shaped: list[list[float]] = []
        self._base: list[list[float]] = []

    def _refill(self) -> None:
        p, c = self.p, self.chunk
        w = self.rng.standard_normal((self.n, c))
        y, self.zi = signal.sosfilt(self.sos, w, axis=-1, zi=self.zi)
        self._shaped = (y * (self.gain * p.mvc_rms_V)).tolist()
        base = self.rng.standard_normal((self.n, c)) * p.noise_rms_V
        if p.hum_V > 0:
            t = (self.index + np.arange(c)) / self.fs
            base += p.hum_V * np.sin(2 * math.pi * p.hum_Hz * t[None, :]
                                     + self.phase[:, None])
        self._base = base.tolist()
        self._pos = 0

    def next_lists(self, activations) -> list[list[float]]:
        """The next ``block`` samples per channel (lists), activation held per channel."""
        m = self.block
        out = []
        if self._pos + m > self.chunk:
            # finish the chunk sample by sample across the boundary
            rows = [[] for _ in range(self.n)]
            for _ in range(m):
                if self._pos >= self.chunk:
                    self._refill()
                j = self._pos
                for c, a in enumerate(activations):
                    rows[c].append(self._amp(a) * self._shaped[c][j] + self._base[c][j])
                self._pos += 1
            self.index += m
            return rows
        j0, j1 = self._pos, self._pos + m
        for c, a in enumerate(activations):
            g = self._amp(a)
            sh, ba = self._shaped[c], self._base[c]
            out.append([g * sh[j] + ba[j] for j in range(j0, j1)])
        self._pos = j1
        self.index += m
        return out

    def _amp(self, a: float) -> float:
        a = 0.0 if a < 0.0 else 1.0 if a > 1.0 else a
        k = self.p.amplitude_exponent
        return a if k == 1.0 else a ** k

    def next_block(self, activations) -> np.ndarray:
        """The next ``block`` samples as an array of shape (n, block)."""
        return np.array(self.next_lists(list(activations)), dtype=float)


class EnvelopeProcessor:
    """Streaming EMG envelope: band-pass, rectify, low-pass, normalize to MVC.

    ``fs_Hz`` sample rate; ``band_Hz`` band-pass corners (the upper one is capped at 0.45
    fs); ``lowpass_Hz`` envelope low-pass corner; ``*_order`` Butterworth orders (the
    band-pass has ``2 * band_order`` poles); ``mvc_V`` the envelope at maximal voluntary
    contraction (set it or :meth:`calibrate` before using the ``*_mvc`` outputs).
    """

    def __init__(self, fs_Hz: float, band_Hz: tuple[float, float] = (20.0, 450.0),
                 lowpass_Hz: float = 6.0, band_order: int = 2, lowpass_order: int = 2,
                 mvc_V: float | None = None):
        if not fs_Hz > 0 or not 0 < lowpass_Hz < 0.5 * fs_Hz:
            raise ConfigError(f"envelope: need fs > 0 and 0 < lowpass < fs/2, got fs "
                              f"{fs_Hz!r} Hz, lowpass {lowpass_Hz!r} Hz")
        self.fs = float(fs_Hz)
        self.sos_bp = signal.butter(band_order, _band(band_Hz, fs_Hz), btype="bandpass",
                                    fs=fs_Hz, output="sos")
        self.sos_lp = signal.butter(lowpass_order, lowpass_Hz, btype="low", fs=fs_Hz,
                                    output="sos")
        self._bp = [tuple(float(c) for c in row) for row in self.sos_bp]
        self._lp = [tuple(float(c) for c in row) for row in self.sos_lp]
        self.mvc_V = mvc_V
        self.reset()

    def reset(self) -> None:
        """Zero the filter state."""
        self.zi_bp = np.zeros((self.sos_bp.shape[0], 2))
        self.zi_lp = np.zeros((self.sos_lp.shape[0], 2))
        self._zbp = [[0.0, 0.0] for _ in self._bp]
        self._zlp = [[0.0, 0.0] for _ in self._lp]
        self._scalar = False     # which state copy is current
        self.last_V = 0.0
        self.bad_samples = 0

    # the two state copies (numpy for blocks, lists for scalars) are synced lazily
    def _to_arrays(self) -> None:
        if self._scalar:
            self.zi_bp = np.array(self._zbp)
            self.zi_lp = np.array(self._zlp)
            self._scalar = False

    def _to_lists(self) -> None:
        if not self._scalar:
            self._zbp = self.zi_bp.tolist()
            self._zlp = self.zi_lp.tolist()
            self._scalar = True

    def process(self, x) -> np.ndarray:
        """Envelope (V) of a block of raw samples (1-D), continuing the stream."""
        x = np.asarray(x, dtype=float)
        bad = ~np.isfinite(x)
        if bad.any():
            self.bad_samples += int(bad.sum())
            x = np.where(bad, 0.0, x)
        self._to_arrays()
        y, self.zi_bp = signal.sosfilt(self.sos_bp, x, zi=self.zi_bp)
        env, self.zi_lp = signal.sosfilt(self.sos_lp, np.abs(y), zi=self.zi_lp)
        if env.size:
            self.last_V = float(env[-1])
        return env

    def update(self, x: float) -> float:
        """Envelope (V) after one raw sample (plain Python; same filter as process)."""
        if not math.isfinite(x):
            self.bad_samples += 1
            x = 0.0
        if not self._scalar:            # per sample: _to_lists() only when it has work
            self._to_lists()
        for (b0, b1, b2, _, a1, a2), z in zip(self._bp, self._zbp):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        x = -x if x < 0.0 else x
        for (b0, b1, b2, _, a1, a2), z in zip(self._lp, self._zlp):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        self.last_V = x
        return x

    # ---------------------------------------------------------------- normalization
    def _mvc(self) -> float:
        if not self.mvc_V:
            raise ConfigError("EMG envelope: MVC level not set (calibrate() first)")
        return self.mvc_V

    def process_mvc(self, x) -> np.ndarray:
        """Envelope of a block as a fraction of MVC."""
        return self.process(x) / self._mvc()

    def update_mvc(self, x: float) -> float:
        """Envelope after one sample as a fraction of MVC."""
        y = self.update(x)
        m = self.mvc_V                  # self._mvc() inline (per tick)
        if not m:
            raise ConfigError("EMG envelope: MVC level not set (calibrate() first)")
        return y / m

    def calibrate(self, raw_mvc, settle_s: float = 0.5) -> float:
        """Set ``mvc_V`` to the mean envelope of a raw MVC recording (after ``settle_s``
        of filter transient) processed by a fresh copy of this filter; returns it."""
        fresh = EnvelopeProcessor.__new__(EnvelopeProcessor)
        fresh.__dict__.update(self.__dict__)
        fresh.reset()
        env = fresh.process(raw_mvc)
        k = int(settle_s * self.fs)
        if env.size <= k:
            raise ConfigError(f"EMG MVC calibration needs more than {settle_s} s of data")
        self.mvc_V = float(np.mean(env[k:]))
        return self.mvc_V


def mvc_reference_V(params: EmgParams, fs_Hz: float, seconds: float = 6.0, seed: int = 0,
                    **processor_kwargs) -> float:
    """Mean envelope (V) of simulated EMG at full activation (a = 1) through an
    :class:`EnvelopeProcessor` built with ``processor_kwargs``: the MVC level of a virtual
    subject, as an MVC trial would measure it."""
    synth = EmgSynth(params, 1, fs_Hz, np.random.default_rng(seed))
    blocks = int(math.ceil(seconds * fs_Hz / synth.block))
    raw = np.concatenate([synth.next_block([1.0])[0] for _ in range(blocks)])
    proc = EnvelopeProcessor(fs_Hz, **processor_kwargs)
    return proc.calibrate(raw, settle_s=1.0)
