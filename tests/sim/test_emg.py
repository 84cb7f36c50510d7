"""EMG synthesis and the streaming envelope processor."""

import math

import numpy as np
import pytest
from scipy import signal

from exoapp.sim.emg import EmgParams, EmgSynth, EnvelopeProcessor, mvc_reference_V


def _raw(a, seconds=4.0, params=EmgParams(), fs=1000.0, seed=0):
    syn = EmgSynth(params, 1, fs, np.random.default_rng(seed))
    n = int(seconds * fs / syn.block)
    return np.concatenate([syn.next_block([a])[0] for _ in range(n)])


def test_scalar_update_equals_block_processing():
    x = _raw(0.5, 2.0)
    a, b = EnvelopeProcessor(1000.0), EnvelopeProcessor(1000.0)
    env_block = a.process(x)
    env_scalar = np.array([b.update(float(v)) for v in x])
    assert np.allclose(env_block, env_scalar, rtol=1e-10, atol=1e-12)
    # mixing block and scalar calls continues the same stream
    c = EnvelopeProcessor(1000.0)
    mixed = np.concatenate([c.process(x[:700]), [c.update(float(v)) for v in x[700:1300]],
                            c.process(x[1300:])])
    assert np.allclose(mixed, env_block, rtol=1e-10, atol=1e-12)


def test_envelope_normalized_to_mvc_tracks_activation():
    fs = 1000.0
    mvc = mvc_reference_V(EmgParams(), fs)
    for a in (0.1, 0.3, 0.7):
        p = EnvelopeProcessor(fs, mvc_V=mvc)
        env = p.process_mvc(_raw(a, 4.0, seed=3))
        assert float(np.mean(env[1000:])) == pytest.approx(a, rel=0.08, abs=0.01)


def test_raw_emg_band_and_amplitude():
    fs = 1000.0
    x = _raw(1.0, 8.0, EmgParams(noise_rms_V=0.0))
    assert float(np.sqrt(np.mean(x ** 2))) == pytest.approx(1.0, rel=0.05)
    f, pxx = signal.welch(x, fs, nperseg=1024)
    inband = pxx[(f >= 20) & (f <= 450)].sum() / pxx.sum()
    assert inband > 0.9
    assert f[np.argmax(pxx)] < 200          # surface EMG: power peaks at ~50-150 Hz


def test_blocks_are_continuous_across_chunks():
    """Chunked pre-filtering keeps the shaping filter state (no seam at chunk ends)."""
    p = EmgParams(noise_rms_V=0.0)
    syn = EmgSynth(p, 1, 1000.0, np.random.default_rng(0), chunk=64)
    x = np.concatenate([syn.next_block([1.0])[0] for _ in range(100)])
    d = np.abs(np.diff(x))
    assert d.max() < 8 * d.mean()


def test_hum_and_noise_and_nan_handling():
    x = _raw(0.0, 2.0, EmgParams(hum_V=0.2, noise_rms_V=0.0))
    f, pxx = signal.welch(x, 1000.0, nperseg=1000)
    assert abs(f[np.argmax(pxx)] - 50.0) <= 1.0
    proc = EnvelopeProcessor(1000.0)
    proc.update(math.nan)
    proc.process([1.0, math.nan, 2.0])
    assert proc.bad_samples == 2
    assert math.isfinite(proc.last_V)
    with pytest.raises(Exception, match="MVC"):
        proc.update_mvc(0.1)


def test_envelope_rejects_bad_settings():
    with pytest.raises(Exception):
        EnvelopeProcessor(1000.0, lowpass_Hz=600.0)
    with pytest.raises(Exception):
        EmgParams(band_Hz=(400.0, 20.0))
