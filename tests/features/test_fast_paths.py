"""The fast paths of the live loop equal the code they replace: Welch vs scipy, the per-row
equivalent-track filter vs the lock-step one (bit for bit), band powers of many bands."""

from __future__ import annotations

import warnings

import numpy as np
import pytest


@pytest.mark.parametrize(
    ("shape", "nperseg"),
    [((64,), 64), ((4000,), 800), ((3, 1001), 200), ((2, 5, 999), 201), ((17,), 8), ((5,), 2)],
)
def test_welch_equals_scipy(shape: tuple[int, ...], nperseg: int) -> None:
    from scipy.signal import welch

    from tracksense.features.spectra import welch_psd

    x = 5.0 + 3.0 * np.random.default_rng(sum(shape)).normal(size=shape)
    f, P = welch_psd(x, fs=123.4, nperseg=nperseg)
    m = min(nperseg, shape[-1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's "nperseg greater than length" notice
        f_ref, P_ref = welch(x, fs=123.4, window="hann", nperseg=m, noverlap=m // 2)
    np.testing.assert_array_equal(f, f_ref)
    assert P.shape == P_ref.shape
    np.testing.assert_allclose(P, P_ref, rtol=1e-12, atol=1e-12 * np.abs(P_ref).max())


def test_welch_on_another_axis_equals_scipy() -> None:
    from scipy.signal import welch

    from tracksense.features.spectra import welch_psd

    x = np.random.default_rng(1).normal(size=(1000, 3))
    f, P = welch_psd(x, fs=2.0, nperseg=100, axis=0)
    f_ref, P_ref = welch(x, fs=2.0, nperseg=100, noverlap=50, axis=0)
    np.testing.assert_array_equal(f, f_ref)
    np.testing.assert_allclose(P, P_ref, rtol=1e-12)


def test_per_row_equivalent_track_filter_is_bit_identical_to_lock_step() -> None:
    from tracksense.features.equivalent_track import _lock_step, _per_row

    rng = np.random.default_rng(4)
    n, m = 7, 900
    H = rng.uniform(-1.2, 1.2, (n, m))
    z = H / 1.25 + rng.normal(0.0, 0.03, (n, m))
    z[rng.random((n, m)) < 0.01] = np.nan
    mask = (np.abs(H) > 0.3) & np.isfinite(z)
    mask[3] = False  # a row that never turns keeps its prior
    kw = {"Q": 1e-8, "R": 1e-3, "x0": 1 / 0.95, "P0": (0.5 / 0.95) ** 2}
    kf = _lock_step(z, H, mask, **kw)
    x, P = _per_row(z, H, mask, **kw)
    np.testing.assert_array_equal(x, kf.x)
    np.testing.assert_array_equal(P, kf.P)
    assert x[3] == kw["x0"] and P[3] == kw["P0"]


def test_equivalent_track_of_one_window_equals_it_inside_a_batch() -> None:
    from tracksense.features.equivalent_track import estimate_equivalent_track

    rng = np.random.default_rng(5)
    H = rng.uniform(-1.0, 1.0, (9, 400))
    z = H / 1.3 + rng.normal(0.0, 0.02, H.shape)
    mask = np.abs(H) > 0.25
    kw = {"Q": 1e-8, "R": 1e-3, "x0": 1 / 0.95, "P0": (0.5 / 0.95) ** 2}
    batch = estimate_equivalent_track(z, H, turning_mask=mask, **kw)  # lock step
    for r in range(H.shape[0]):
        one = estimate_equivalent_track(z[r], H[r], turning_mask=mask[r], **kw)  # per row
        assert one[0] == batch[0][r] and one[1] == batch[1][r]


def _band_power_one_by_one(f, Pxx, bands, fs):
    """The band-by-band definition of band_power_db (the reference)."""
    from tracksense.features.spectra import EDGE_BIN_FRACTION

    fb = np.broadcast_to(f, Pxx.shape)
    nyq = 0.5 * np.broadcast_to(np.asarray(fs, dtype=float), Pxx.shape[:-1])
    df = np.abs(fb[..., 1] - fb[..., 0])
    # a bin within a hundredth of a bin width of an edge lies on it (the band above)
    fe = fb + EDGE_BIN_FRACTION * df[..., None]
    out = np.full((*Pxx.shape[:-1], len(bands)), np.nan)
    for j, (lo, hi) in enumerate(bands):
        mask = (fe >= lo) & (fe < hi)
        power = np.where(mask, Pxx, 0.0).sum(axis=-1) * df
        ok = mask.any(axis=-1) & (hi <= nyq + EDGE_BIN_FRACTION * df) & (power > 1e-30)
        out[..., j] = np.where(ok, 10.0 * np.log10(power + 1e-30), np.nan)
    return out


@pytest.mark.parametrize("windows", [None, 1, 5])
def test_band_powers_of_all_bands_at_once_equal_band_by_band(windows: int | None) -> None:
    from tracksense.features.spectra import band_power_db
    from tracksense.features.table import ACC_BANDS_HZ, IMU_BANDS_HZ

    rng = np.random.default_rng(6)
    shape = (401,) if windows is None else (windows, 401)
    Pxx = rng.exponential(1e-3, shape)
    fs = 400.0 if windows is None else rng.uniform(395.0, 405.0, windows)
    f = np.fft.rfftfreq(800, 1.0)
    f = f * (fs if windows is None else fs[:, None])
    Pxx[..., 50:60] = 0.0  # a silent band
    for bands in (ACC_BANDS_HZ, IMU_BANDS_HZ, ((0.0, 300.0),), ((50.5, 51.0),)):
        got = band_power_db(f, Pxx, bands=bands, fs=fs)
        np.testing.assert_array_equal(got, _band_power_one_by_one(f, Pxx, bands, fs))
