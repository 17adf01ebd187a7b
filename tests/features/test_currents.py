"""Motor-current statistics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import kurtosis, skew

from tracksense.features.currents import (
    CURRENT_SHAPE,
    CURRENT_STATS,
    current_stats,
    window_current_stats,
)


def test_statistics_of_a_known_signal() -> None:
    fs = 100.0
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 10.0, 1 / fs)
    # Mean current 22 A with one sharp peak every 0.5 s (2 peaks/s) of 6 A.
    base = 22.0 + rng.normal(0.0, 0.05, t.size)
    pulses = 6.0 * (np.arange(t.size) % 50 == 25)
    il, ir = base + pulses + 1.0, base + pulses - 1.0
    s = current_stats(il, ir, fs=fs)
    i = 0.5 * (il + ir)
    assert set(s) == set(CURRENT_STATS)
    assert s["current_mean"] == pytest.approx(i.mean())
    assert s["current_std"] == pytest.approx(i.std())
    assert s["current_rms"] == pytest.approx(np.sqrt(np.mean(i**2)))
    assert s["current_peak_rate"] == pytest.approx(2.0)
    assert s["current_peak_height"] == pytest.approx(6.0, abs=0.3)
    assert s["current_skew"] == pytest.approx(skew(i))
    assert s["current_kurtosis"] == pytest.approx(kurtosis(i))
    assert s["current_crest"] == pytest.approx(i.max() / s["current_rms"])
    assert s["current_asym"] == pytest.approx(2.0 / (il.mean() + ir.mean()))
    assert s["current_left_mean"] - s["current_right_mean"] == pytest.approx(2.0)


def test_constant_and_empty_currents() -> None:
    s = current_stats(np.full(50, 10.0), np.full(50, 10.0), fs=10.0)
    assert s["current_mean"] == 10.0 and s["current_std"] == 0.0
    assert s["current_peak_rate"] == 0.0
    assert np.isnan(s["current_skew"]) and np.isnan(s["current_peak_height"])
    e = current_stats(np.empty(0), np.empty(0), fs=10.0)
    assert all(np.isnan(v) for v in e.values())


def _band_limited_current(fs: float, seconds: float, seed: int) -> np.ndarray:
    """A current whose variation lies below 8 Hz (a sum of tones over a 20 A level),
    sampled at ``fs``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1 / fs)
    tones = [
        (rng.uniform(0.3, 8.0), rng.uniform(0.2, 1.0), rng.uniform(0, 2 * np.pi)) for _ in range(12)
    ]
    return 20.0 + sum(a * np.sin(2 * np.pi * f * t + p) for f, a, p in tones)


def test_band_limited_statistics_of_a_band_limited_current_do_not_depend_on_the_rate() -> None:
    """A current varying below 8 Hz under white sensor noise, at 100 Hz and decimated
    (anti-aliased, as a slower sensor's filter does) to 25 Hz: over the samples its spread
    and peaks differ (the faster stream counts the noise up to its Nyquist frequency);
    band-limited to 9 Hz they agree."""
    from scipy.signal import decimate

    record = _band_limited_current(100.0, 30.0, seed=1)
    record = record + np.random.default_rng(2).normal(0.0, 0.5, record.size)
    # the 10 s window in the middle of the record, away from the filter's edge transients
    fast, slow = record[1000:2000], decimate(record, 4, ftype="fir", zero_phase=True)[250:500]
    got = {}
    for name, i, fs in (("fast", fast, 100.0), ("slow", slow, 25.0)):
        got[name] = current_stats(i, i, fs=fs, band_hz=9.0)
        got[name + "_raw"] = current_stats(i, i, fs=fs)
    for k in ("current_std", "current_crest", "current_peak_height"):
        assert got["slow"][k] == pytest.approx(got["fast"][k], rel=0.01), k
    for k in ("current_skew", "current_kurtosis"):
        assert got["slow"][k] == pytest.approx(got["fast"][k], abs=0.02), k
    assert got["slow"]["current_peak_rate"] == pytest.approx(
        got["fast"]["current_peak_rate"], abs=0.11
    )  # at most one peak in 10 s
    assert got["fast_raw"]["current_std"] > 1.02 * got["slow_raw"]["current_std"]
    assert got["fast_raw"]["current_peak_rate"] > 1.2 * got["slow_raw"]["current_peak_rate"]
    # the levels are over the samples either way
    assert got["fast"]["current_mean"] == pytest.approx(np.mean(fast))


def test_band_limited_statistics_vectorised_equal_one_window_at_a_time() -> None:
    rng = np.random.default_rng(3)
    il, ir = 10 + rng.normal(size=(5, 64)), 10 + rng.normal(size=(5, 64))
    fs = np.array([50.0, 50.001, 49.999, 80.0, 50.0])  # jitter, and one faster window
    many = window_current_stats(il, ir, fs, band_hz=12.0)
    for w in range(5):
        one = current_stats(il[w], ir[w], fs=float(fs[w]), band_hz=12.0)
        for k in CURRENT_STATS:
            assert one[k] == many[k][w] or (np.isnan(one[k]) and np.isnan(many[k][w])), k


def test_band_limited_constant_and_band_above_nyquist() -> None:
    s = current_stats(np.full(50, 10.0), np.full(50, 10.0), fs=10.0, band_hz=2.0)
    assert s["current_std"] == 0.0 and s["current_peak_rate"] == 0.0
    assert np.isnan(s["current_skew"]) and s["current_mean"] == 10.0
    # 6 Hz lies above the 5 Hz Nyquist of a 10 Hz stream: the shape is NaN, the level is not
    rng = np.random.default_rng(4)
    s = current_stats(10 + rng.normal(size=50), 10 + rng.normal(size=50), fs=10.0, band_hz=6.0)
    assert all(np.isnan(s[k]) for k in CURRENT_SHAPE)
    assert np.isfinite(s["current_mean"]) and np.isfinite(s["current_rms"])
