"""The fast paths equal the code they replace: a window's features alone, among a few or
among many (stacked or per-axis band terms, Welch segments shared between windows), Welch
at unit rate vs each window's rate, the per-row equivalent-track filter vs the lock-step
one (bit for bit), band powers of many bands, numpy's gradient and median."""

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


def _imu_blocks(
    nw: int, seed: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """A stream of ``nw`` back-to-back 10 s blocks, each at its own IMU rate (400 Hz
    jittered by less than a sample per Welch segment, as a real IMU's, so that the windows
    share one segment length), motors at 100 Hz, and each block's start [s]."""
    from tracksense.features.table import IMU_AXES
    from tracksense.features.window_features import IMU_COLUMNS, MOTOR_COLUMNS

    rng = np.random.default_rng(seed)
    fs = 400.0 + rng.uniform(-0.05, 0.05, nw)
    n = np.ceil(10.0 * fs).astype(int)  # every sample of a block inside its 10 s window
    starts = np.concatenate(([0.0], np.cumsum(n / fs)[:-1]))
    t = np.concatenate([s + np.arange(k) / f for s, k, f in zip(starts, n, fs, strict=True)])
    imu = {"t": t, **{a: rng.normal(0.0, 0.3, t.size) for a in IMU_AXES}}
    imu["az"] += 9.81 + 2.0 * np.sin(2 * np.pi * 11.0 * t)  # gravity and a pad-impact line
    tm = np.arange(0.0, t[-1], 0.01)
    motors = {"t": tm, **{c: np.full(tm.size, 0.75) for c in MOTOR_COLUMNS[1:]}}
    motors["current_left"] = 20.0 + rng.normal(0.0, 1.0, tm.size)
    motors["current_right"] = 20.0 + rng.normal(0.0, 1.0, tm.size)
    assert set(imu) == set(IMU_COLUMNS)
    return imu, motors, starts


def _columns(imu, motors, starts, chunks) -> dict[str, np.ndarray]:
    """compute_windows over the windows at ``starts``, ``chunks`` (index arrays) at a time."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.window_features import compute_windows
    from tracksense.features.window_settings import WindowSettings

    config, settings = load_vehicle_config(), WindowSettings()
    parts = [
        compute_windows(imu, motors, starts[c], config=config, window_s=10.0, settings=settings)
        for c in chunks
    ]
    return {
        k: np.concatenate([np.asarray(p[k]) for p in parts])
        for k in parts[0]
        if np.asarray(parts[0][k]).dtype.kind == "f"
    }


def test_imu_features_of_few_windows_equal_those_of_many() -> None:
    """The live loop's path (one window, or a few: all axes stacked in one call) gives the
    features of the offline path (many windows, the band terms axis by axis)."""
    nw = 24
    imu, motors, starts = _imu_blocks(nw, seed=7)
    many = _columns(imu, motors, starts, [np.arange(nw)])
    few = _columns(imu, motors, starts, np.array_split(np.arange(nw), 6))
    one = _columns(imu, motors, starts, [np.array([w]) for w in range(nw)])
    filled = [c for c, v in many.items() if np.isfinite(v).all()]
    assert {"acc_z_std", "yaw_rate_abs_mean", "current_std", "acc_h1_hz"} <= set(filled)
    assert any("_bp_" in c for c in filled)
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

    nw = 5
    imu, motors, starts = _imu_blocks(nw, seed=8)
    out = _columns(imu, motors, starts, [np.arange(nw)])
    nperseg = round(load_vehicle_config().features.welch_segment_s * 400.0)
    for w in range(nw):
        inside = (imu["t"] >= starts[w]) & (imu["t"] < starts[w] + 10.0)
        fs = 1.0 / np.median(np.diff(imu["t"][inside]))  # the window's own rate
        for axis in IMU_AXES:
            f, P = welch(imu[axis][inside], fs=fs, nperseg=nperseg, noverlap=nperseg // 2)
            want = band_power_db(f, P, bands=IMU_BANDS_HZ, fs=fs)
            got = [out[band_column(f"imu_{axis}", b)][w] for b in IMU_BANDS_HZ]
            assert np.isfinite(want).any()
            np.testing.assert_allclose(got, want, rtol=1e-9, equal_nan=True)


def test_welch_of_windows_sharing_segments_equals_welch_of_each_window() -> None:
    from tracksense.features.spectra import welch_psd, welch_psd_windows

    x = np.random.default_rng(3).normal(size=(6, 30000))
    # aligned on the Welch step (segments shared), off by one sample, and far apart
    starts = np.array([0, 2000, 4000, 6000, 8001, 12000, 20000])
    f, P = welch_psd_windows(x, starts, length=4000, fs=400.0, nperseg=800)
    for j, s in enumerate(starts):
        f1, want = welch_psd(x[:, s : s + 4000], fs=400.0, nperseg=800)
        np.testing.assert_array_equal(f, f1)
        np.testing.assert_array_equal(P[:, j], want)
    _, one = welch_psd_windows(x, starts[3:4], length=4000, fs=400.0, nperseg=800)
    np.testing.assert_array_equal(one[:, 0], P[:, 3])


def test_gradient_and_median_equal_numpy_s() -> None:
    from tracksense.features.rates import median
    from tracksense.features.segmentation import gradient

    rng = np.random.default_rng(9)
    for t in (np.arange(1000) * 0.01, np.cumsum(rng.uniform(0.009, 0.011, 999)), np.arange(2.0)):
        x = rng.normal(size=t.size)
        np.testing.assert_array_equal(gradient(x, t), np.gradient(x, t))
        assert median(np.diff(t)) == np.median(np.diff(t)) and median(x) == np.median(x)


def test_per_row_equivalent_track_filter_is_bit_identical_to_lock_step() -> None:
    """Up to a few rows the filters run as float loops, above as one lock-step numpy
    filter: the same states to the bit, NaN samples skipped, a row that never turns NaN."""
    from tracksense.features.equivalent_track import estimate_equivalent_track

    rng = np.random.default_rng(4)
    n, m = 7, 900
    H = rng.uniform(-1.2, 1.2, (n, m))
    z = H / 1.25 + rng.normal(0.0, 0.03, (n, m))
    z[rng.random((n, m)) < 0.01] = np.nan
    mask = np.abs(H) > 0.3
    mask[3] = False  # a row that never turns
    kw = {"Q": 1e-8, "R": 1e-3, "x0": 1 / 0.95, "P0": (0.5 / 0.95) ** 2}
    lock_b, lock_v = estimate_equivalent_track(z, H, turning_mask=mask, **kw)  # 7 rows
    for r in range(n):
        b, v = estimate_equivalent_track(
            z[r : r + 1], H[r : r + 1], turning_mask=mask[r : r + 1], **kw
        )
        np.testing.assert_array_equal(b, lock_b[r : r + 1])
        np.testing.assert_array_equal(v, lock_v[r : r + 1])
    assert np.isnan(lock_b[3]) and np.isfinite(np.delete(lock_b, 3)).all()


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
        want = _band_power_one_by_one(f, Pxx, bands, fs)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        # the bins' sums as slices, not over the masked row: round-off apart
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=0, equal_nan=True)


def test_segment_spectra_of_a_batch_keep_only_what_a_later_window_can_reuse() -> None:
    """A whole recording's windows in one call (the in-memory extract of a bag) keep only
    the last window's segments, as copies: the store does not grow with the recording
    (it held every segment, +141 MB an hour), and the values are those without a store."""
    from tracksense.features.welch import SegmentSpectra, welch_psd_windows

    x = np.random.default_rng(12).normal(size=(3, 60_000))
    t = np.arange(x.shape[1]) / 100.0
    starts = np.arange(0, 59_000, 500)  # 118 windows of 1000 samples, hop 500
    memo = SegmentSpectra()
    _, kept = welch_psd_windows(x, starts, length=1000, fs=100.0, nperseg=200, t=t, spectra=memo)
    _, bare = welch_psd_windows(x, starts, length=1000, fs=100.0, nperseg=200)
    np.testing.assert_array_equal(kept, bare)
    assert len(memo) == 9  # the last window's 9 segments, not the recording's 591
    # and the next window reuses the 4 it shares, to the bit
    nxt = np.array([starts[-1] + 500])
    _, again = welch_psd_windows(x, nxt, length=1000, fs=100.0, nperseg=200, t=t, spectra=memo)
    _, alone = welch_psd_windows(x, nxt, length=1000, fs=100.0, nperseg=200)
    np.testing.assert_array_equal(again, alone)


def test_segment_spectra_are_reused_and_computed_ahead_with_the_same_values() -> None:
    """Welch segments kept between windows (shared with the window before, or transformed
    ahead while a window fills, as in the live loop's small pushes) give the rows of the
    whole recording pushed at once, to the bit."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.welch import SegmentSpectra, welch_psd_windows
    from tracksense.features.window_features import IMU_COLUMNS, MOTOR_COLUMNS
    from tracksense.features.windows import StreamingExtractor

    x = np.random.default_rng(10).normal(size=(2, 9000))
    t = np.arange(x.shape[1]) / 100.0
    memo = SegmentSpectra()
    _, first = welch_psd_windows(
        x, np.array([0]), length=1000, fs=1.0, nperseg=200, t=t, spectra=memo
    )
    assert len(memo) == 9
    memo.forget_before(t[500])  # the next window starts at 5 s: 4 of its 9 segments kept
    assert len(memo) == 4
    _, both = welch_psd_windows(
        x, np.array([0, 500]), length=1000, fs=1.0, nperseg=200, t=t, spectra=memo
    )
    np.testing.assert_array_equal(both[:, 0], first[:, 0])  # recomputed: the same bits
    _, alone = welch_psd_windows(x, np.array([500]), length=1000, fs=1.0, nperseg=200)
    np.testing.assert_array_equal(both[:, 1], alone[:, 0])

    imu, motors, _ = _imu_blocks(8, seed=11)
    config = load_vehicle_config()
    whole = StreamingExtractor(config, 10.0, 5.0, on_warning=lambda _line: None)
    rows = whole.push_imu(*(imu[c] for c in IMU_COLUMNS))
    rows += whole.push_motors(*(motors[c] for c in MOTOR_COLUMNS)) + whole.flush()
    live = StreamingExtractor(config, 10.0, 5.0, on_warning=lambda _line: None)
    got = []
    edges = np.arange(0.0, imu["t"][-1] + 0.1, 0.05)  # 50 ms pushes
    ii, mi = np.searchsorted(imu["t"], edges), np.searchsorted(motors["t"], edges)
    for k in range(edges.size - 1):
        got += live.push_motors(*(motors[c][mi[k] : mi[k + 1]] for c in MOTOR_COLUMNS))
        got += live.push_imu(*(imu[c][ii[k] : ii[k + 1]] for c in IMU_COLUMNS))
    got += live.flush()
    assert len(got) == len(rows) >= 10 and sum(r["valid"] for r in rows) >= 10
    for a, b in zip(rows, got, strict=True):
        assert a.keys() == b.keys()
        for k, v in a.items():
            assert v == b[k] or (isinstance(v, float) and np.isnan(v) and np.isnan(b[k])), k


def test_harmonics_of_one_spectrum_equal_those_found_in_a_batch() -> None:
    """The one-spectrum path of harmonics_from_psd (the live loop) finds and refines the
    same peaks as the vectorised one over many windows, to the bit: random PSDs with a
    line and its odd harmonics, a zero PSD, NaN bins, NaN and off-band bases, a base whose
    higher orders pass Nyquist, and a fixed tolerance."""
    from tracksense.features.spectra import harmonics_from_psd

    rng = np.random.default_rng(21)
    nw = 40
    fs = rng.uniform(395.0, 405.0, nw)
    f = np.fft.rfftfreq(800, 1.0)[None, :] * fs[:, None]
    Pxx = rng.exponential(1e-3, (nw, 401))
    line = rng.uniform(5.0, 15.0, nw)
    for k in (1, 3, 5, 7):
        Pxx += 0.05 / k * np.exp(-0.5 * ((f - k * line[:, None]) / 0.6) ** 2)
    Pxx[3] = 0.0  # a constant signal
    Pxx[4, 20:30] = np.nan
    base = line * rng.uniform(0.97, 1.03, nw)
    base[5:8] = np.nan
    base[8] = 60.0  # 5th and 7th order beyond Nyquist
    base[9] = 0.0
    for tolerance in (None, 0.7):
        kw = dict(band=(5.0, 15.0), orders=(1, 3, 5, 7), tolerance_hz=tolerance)
        many = harmonics_from_psd(f, Pxx, fs=fs, base_hz=base, **kw)
        assert np.isfinite(many[0]).sum() > nw
        for w in range(nw):
            one = harmonics_from_psd(f[w : w + 1], Pxx[w : w + 1], fs=fs[w : w + 1],
                                     base_hz=base[w : w + 1], **kw)  # fmt: skip
            flat = harmonics_from_psd(f[w], Pxx[w], fs=fs[w], base_hz=base[w], **kw)
            for got in (one, (flat[0][None], flat[1][None])):
                np.testing.assert_array_equal(got[0], many[0][w : w + 1])
                np.testing.assert_array_equal(got[1], many[1][w : w + 1])


def test_band_powers_of_one_frequency_row_equal_the_batch_path_to_the_bit() -> None:
    """band_power_db's one-row path (a binary search per edge) gives the bits of the
    general path (the same spectrum as one row of a batch of windows)."""
    from tracksense.features.spectra import band_power_db
    from tracksense.features.table import ACC_BANDS_HZ, IMU_BANDS_HZ

    rng = np.random.default_rng(22)
    finite = 0
    for fs in (400.0, 399.97, 200.0, 100.0):
        f = np.fft.rfftfreq(800, 1.0) * fs
        Pxx = rng.exponential(1e-3, (6, 1, 401))
        Pxx[1, 0, 40:90] = 0.0
        for bands in ((*IMU_BANDS_HZ, *ACC_BANDS_HZ), ((0.0, 300.0),), ((50.5, 51.0),)):
            one = band_power_db(f[None], Pxx, bands=bands, fs=np.array([fs]))
            two = band_power_db(
                np.stack([f, 1.01 * f]), np.concatenate([Pxx, Pxx], axis=1), bands=bands,
                fs=np.array([fs, 1.01 * fs]),
            )  # fmt: skip
            finite += int(np.isfinite(one).sum())
            np.testing.assert_array_equal(one, two[:, :1])
            flat = band_power_db(f, Pxx[0, 0], bands=bands, fs=fs)
            np.testing.assert_array_equal(flat, one[0, 0])
    assert finite > 100


def test_filter_memo_resumes_where_the_inputs_agree_to_the_bit() -> None:
    """The equivalent-track filter run ahead on a window's first samples and resumed at its
    close gives the state of one run over all of them, to the bit, however much of the
    early run's inputs still agree (all, part, none, a longer early run)."""
    from tracksense.features.equivalent_track import FilterMemo, _per_row

    rng = np.random.default_rng(30)
    z, h = rng.normal(0.4, 0.05, 1000), rng.normal(0.5, 0.05, 1000)
    kw = dict(Q=1e-8, R=1e-3, x0=0.8, P0=0.16)

    def whole(zz: np.ndarray, hh: np.ndarray) -> tuple[float, float]:
        x, P = _per_row(zz[None], hh[None], np.ones((1, zz.size), bool), **kw)
        return float(x[0]), float(P[0])

    changed = z.copy()
    changed[700:] += 1e-3  # the early run's last inputs changed by the close
    for early, final, resumed in (
        ((z[:900], h[:900]), (z, h), 900),
        ((changed[:900], h[:900]), (z, h), 700),
        ((z + 1e-3, h), (z, h), 0),
        ((z, h), (z[:800], h[:800]), 800),
    ):
        memo = FilterMemo()
        memo.run(*early, **kw)
        assert memo.run(*final, **kw) == whole(*final)
        assert memo.resumed == resumed
    other = FilterMemo()
    other.run(z, h, **kw)
    x, P = _per_row(z[None], h[None], np.ones((1, z.size), bool), **{**kw, "R": 2e-3})
    assert other.run(z, h, **{**kw, "R": 2e-3}) == (float(x[0]), float(P[0]))
    assert other.resumed == 0  # other noises: nothing taken from the kept run


def test_segment_powers_of_a_large_batch_stream_by_stream_equal_those_of_each_segment() -> None:
    from tracksense.features.welch import segment_powers, segment_views

    # six IMU axes x 69 segments of 800 samples: above the cache size, so transformed one
    # axis at a time; every segment's powers as those of the segment alone, to the bit
    x = np.random.default_rng(5).normal(size=(6, 69 * 400 + 400)) + 9.81
    segs = segment_views(x, np.arange(69) * 400, 800)
    assert segs.nbytes > 1 << 20
    big = segment_powers(segs, "hann", 800)
    assert big.shape == (6, 69, 401)
    for k, j in ((0, 0), (2, 33), (5, 68)):
        np.testing.assert_array_equal(big[k, j], segment_powers(segs[k, j : j + 1], "hann", 800)[0])
    # and as a small batch of all axes at once (one call)
    np.testing.assert_array_equal(big[:, :4], segment_powers(segs[:, :4], "hann", 800))


def test_welch_of_evenly_hopping_windows_equals_welch_of_each_window() -> None:
    from tracksense.features.spectra import welch_psd, welch_psd_windows

    # a steady stream's windows (10 s at a 5 s hop, 400 Hz): summed through a strided view
    # of the shared segments' powers, the same bits as each window alone
    x = np.random.default_rng(4).normal(size=(6, 30000)) + 9.81
    starts = np.arange(13) * 2000
    _, P = welch_psd_windows(x, starts, length=4000, fs=400.0, nperseg=800)
    for j in (0, 6, 12):
        _, want = welch_psd(x[:, starts[j] : starts[j] + 4000], fs=400.0, nperseg=800)
        np.testing.assert_array_equal(P[:, j], want)
