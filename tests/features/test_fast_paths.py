"""The fast paths of the live loop equal the code they replace: the IMU Welch stacked over
axes vs one call per axis and at unit rate vs each window's rate, the per-row
equivalent-track filter vs the lock-step one (bit for bit), band powers of many bands."""

from __future__ import annotations

import warnings

import numpy as np
import pytest


def test_welch_psd_clips_the_segment_to_a_short_signal() -> None:
    from tracksense.features.spectra import welch_psd

    x = np.random.default_rng(2).normal(size=17)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # scipy warns when nperseg exceeds the signal
        f, P = welch_psd(x, fs=123.4, nperseg=64)
    # one segment as long as the signal: its resolution, its one-sided bins
    assert f.shape == P.shape == (17 // 2 + 1,)
    np.testing.assert_allclose(np.diff(f), 123.4 / 17, rtol=1e-12)
    assert np.all(np.isfinite(P)) and np.all(P >= 0)


def _imu_windows(nw: int, n: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """IMU axes of ``nw`` back-to-back windows of ``n`` samples, and each window's rate [Hz].

    The rates jitter by less than a sample per Welch segment, as a real IMU's do, so that
    every window shares one segment length (one group of the vectorised path).
    """
    from tracksense.features.table import IMU_AXES

    rng = np.random.default_rng(seed)
    fs = 400.0 + rng.uniform(-0.05, 0.05, nw)
    t = np.concatenate([np.arange(n) / f for f in fs])
    imu = {a: rng.normal(0.0, 0.3, nw * n) for a in IMU_AXES}
    imu["az"] += 9.81 + 2.0 * np.sin(2 * np.pi * 11.0 * t)  # gravity and a pad-impact line
    return imu, fs


def _imu_feature_columns(imu, fs, n, chunks, config) -> dict[str, np.ndarray]:
    """IMU features of every window, computed ``chunks`` (arrays of window indices) at a time."""
    from tracksense.features.table import CONTRACT_COLUMNS, IMU_AXES
    from tracksense.features.window_features import _imu_features

    nw = fs.size
    out = {c: np.full(nw, np.nan) for c in CONTRACT_COLUMNS}
    i0, lengths = np.arange(nw) * n, np.full(nw, n)
    data = np.stack([imu[a] for a in IMU_AXES])
    for rows in chunks:
        _imu_features(data, i0, lengths, fs, rows, out, config=config, base_hz=np.full(nw, np.nan))
    return out


def test_imu_welch_stacked_for_few_windows_equals_per_axis_for_many() -> None:
    """The live loop's path (all axes in one Welch call, <= _STACK_WINDOWS windows) gives
    the features of the offline path (one call per axis over many windows)."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.window_features import _STACK_WINDOWS

    config = load_vehicle_config()
    nw, n = 3 * _STACK_WINDOWS, 2000
    imu, fs = _imu_windows(nw, n, seed=7)
    many = _imu_feature_columns(imu, fs, n, [np.arange(nw)], config)
    few_at_a_time = np.array_split(np.arange(nw), 6)
    assert max(len(c) for c in few_at_a_time) <= _STACK_WINDOWS < nw
    few = _imu_feature_columns(imu, fs, n, few_at_a_time, config)
    # one at a time (the live loop: views of the samples, no gathered copy)
    one = _imu_feature_columns(imu, fs, n, [np.array([w]) for w in range(nw)], config)
    filled = [c for c, v in many.items() if np.isfinite(v).all()]
    assert "acc_z_std" in filled and any("_bp_" in c for c in filled)
    for c in many:
        np.testing.assert_allclose(few[c], many[c], rtol=1e-12, atol=0, equal_nan=True)
        np.testing.assert_allclose(one[c], many[c], rtol=1e-12, atol=0, equal_nan=True)


def test_imu_welch_at_unit_rate_rescaled_equals_welch_at_each_window_rate() -> None:
    """Welch at fs = 1 rescaled per window (f * fs, Pxx / fs) gives the band powers of a
    Welch at the window's own jittered rate."""
    from scipy.signal import welch

    from tracksense.config import load_vehicle_config
    from tracksense.features.spectra import band_power_db
    from tracksense.features.table import IMU_AXES, IMU_BANDS_HZ, band_column

    config = load_vehicle_config()
    nw, n = 5, 2000
    imu, fs = _imu_windows(nw, n, seed=8)
    out = _imu_feature_columns(imu, fs, n, [np.arange(nw)], config)
    nperseg = round(config.features.welch_segment_s * 400.0)
    for w in range(nw):
        for axis in IMU_AXES:
            x = imu[axis][w * n : (w + 1) * n]
            f, P = welch(x, fs=fs[w], nperseg=nperseg, noverlap=nperseg // 2)
            want = band_power_db(f, P, bands=IMU_BANDS_HZ, fs=fs[w])
            got = [out[band_column(f"imu_{axis}", b)][w] for b in IMU_BANDS_HZ]
            assert np.isfinite(want).any()
            np.testing.assert_allclose(got, want, rtol=1e-9, equal_nan=True)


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
