"""Welch PSD, fundamental and odd harmonics, band powers, current PSD amplitude."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import get_window

from tracksense.features.spectra import (
    band_power_db,
    current_psd_db,
    find_fundamental,
    harmonics,
    welch_psd,
)

AMPS = {1: 1.0, 3: 0.5, 5: 0.3, 7: 0.2}


def _odd_harmonics(f1: float, fs: float, duration: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / fs)
    x = sum(a * np.sin(2 * np.pi * k * f1 * t + k) for k, a in AMPS.items())
    return 9.81 + x + rng.normal(0.0, 0.01, t.size)


def _expected_db(amplitude: float, fs: float, nperseg: int) -> float:
    """PSD level of a sinusoid with a Hann window: A^2/2 over the noise-equivalent bandwidth."""
    w = get_window("hann", nperseg)
    enbw_hz = fs * np.sum(w**2) / np.sum(w) ** 2
    return 10 * np.log10(amplitude**2 / 2 / enbw_hz)


@pytest.mark.parametrize("f1", [7.316, 10.0, 10.29, 10.6])
def test_harmonics_recovered(f1: float) -> None:
    fs, nperseg = 400.0, 800
    x = _odd_harmonics(f1, fs, 10.0)
    freqs, dbs = harmonics(x, fs=fs, band=(5.0, 15.0), nperseg=nperseg)
    for j, (k, a) in enumerate(AMPS.items()):
        assert abs(freqs[j] - k * f1) < 0.2
        assert abs(dbs[j] - _expected_db(a, fs, nperseg)) < 1.0


def test_harmonics_vectorised_over_windows() -> None:
    fs = 400.0
    x = np.stack([_odd_harmonics(f, fs, 10.0, seed=i) for i, f in enumerate((9.0, 11.0))])
    freqs, dbs = harmonics(x, fs=fs, band=(5.0, 15.0), nperseg=800)
    for i in range(2):
        f1, d1 = harmonics(x[i], fs=fs, band=(5.0, 15.0), nperseg=800)
        np.testing.assert_allclose(freqs[i], f1, rtol=1e-12)
        np.testing.assert_allclose(dbs[i], d1, rtol=1e-12)


def test_low_rate_harmonics_only_below_nyquist() -> None:
    fs, f1 = 100.0, 10.3
    x = _odd_harmonics(f1, fs, 1.7)
    freqs, dbs = harmonics(x, fs=fs, band=(5.0, 15.0), nperseg=200)
    assert abs(freqs[0] - f1) < 0.2 and abs(freqs[1] - 3 * f1) < 0.2
    # 5 f1 = 51.5 Hz and 7 f1 = 72.1 Hz are above the 50 Hz Nyquist.
    assert np.isnan(freqs[2:]).all() and np.isnan(dbs[2:]).all()
    assert np.isfinite(dbs[:2]).all()


def test_first_harmonic_stays_in_band() -> None:
    fs = 100.0
    t = np.arange(0.0, 1.7, 1 / fs)
    # A weak line inside the band and a strong one just above it.
    x = 0.2 * np.sin(2 * np.pi * 13.0 * t) + 2.0 * np.sin(2 * np.pi * 15.9 * t)
    freqs, _ = harmonics(x, fs=fs, band=(5.0, 15.0), nperseg=170)
    assert 5.0 <= freqs[0] <= 15.0


def test_fundamental_nan_without_bins_in_band() -> None:
    f, P = welch_psd(np.random.default_rng(0).normal(size=64), fs=10.0, nperseg=64)
    f1, d1 = find_fundamental(f, P, band=(6.0, 9.0))
    assert np.isnan(f1) and np.isnan(d1)


def test_band_power_of_white_noise_and_nyquist() -> None:
    fs, sigma = 200.0, 0.3
    x = np.random.default_rng(2).normal(0.0, sigma, 20000)
    f, P = welch_psd(x, fs=fs, nperseg=400)
    bp = band_power_db(f, P, bands=[(0.0, 100.0), (0.0, 50.0), (50.0, 150.0)], fs=fs)
    # The whole band (up to, not including, Nyquist) holds the variance.
    assert bp[0] == pytest.approx(10 * np.log10(sigma**2), abs=0.2)
    assert bp[1] == pytest.approx(10 * np.log10(sigma**2 / 2), abs=0.3)
    assert np.isnan(bp[2])


def test_current_psd_level_of_white_noise() -> None:
    fs, sigma = 100.0, 0.5
    rng = np.random.default_rng(3)
    il, ir = rng.normal(20.0, sigma, 4000), rng.normal(21.0, sigma, 4000)
    db = current_psd_db(il, ir, fs=fs, nperseg=200)
    # One-sided density of white noise: sigma^2 / (fs / 2).
    assert db == pytest.approx(10 * np.log10(sigma**2 / (fs / 2)), abs=0.5)
    both = current_psd_db(np.stack([il, il]), np.stack([ir, ir]), fs=fs, nperseg=200)
    np.testing.assert_allclose(both, [db, db], rtol=1e-12)


def test_band_ending_on_nyquist_survives_a_rate_measured_a_hair_low() -> None:
    # float seconds since 1970 quantise each 2.5 ms interval to ~0.24 us: a 400 Hz IMU is
    # measured at 399.96 Hz, and a band ending on the nominal Nyquist (200 Hz) misses no bin
    # (less than half a bin width), so it keeps its power; a band truly above does not.
    x = np.random.default_rng(3).normal(0.0, 0.3, 4096)
    for fs in (400.0, 399.96, 400.04):
        f, P = welch_psd(x, fs=fs, nperseg=1024)
        bp = band_power_db(f, P, bands=[(100.0, 200.0), (100.0, 201.0)], fs=fs)
        assert np.isfinite(bp[0]), fs
        assert np.isnan(bp[1]), fs


def test_welch_psd_equals_scipy_welch_on_any_shape_axis_and_length():
    from scipy.signal import welch

    rng = np.random.default_rng(5)
    for shape, axis, nperseg in (
        ((4000,), -1, 800),
        ((6, 3, 4001), -1, 801),
        ((2, 1000, 3), 1, 200),
        ((5, 37), -1, 64),  # clipped to the signal
        ((7,), -1, 1),
    ):
        x = rng.normal(size=shape) + 3.0
        n = min(nperseg, shape[axis])
        f0, p0 = welch(x, fs=123.4, nperseg=n, noverlap=n // 2, axis=axis, detrend="constant")
        f, p = welch_psd(x, fs=123.4, nperseg=nperseg, axis=axis)
        np.testing.assert_allclose(f, f0, rtol=1e-14)
        np.testing.assert_allclose(p, p0, rtol=1e-12, atol=1e-14 * np.abs(p0).max())
