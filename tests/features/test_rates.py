"""Rates are a property of the recording: a run recorded at other rates than the vehicle
file's nominal ones is judged, and its features computed, at the rates its timestamps show.

The runs are real recordings: a simulated run written through the real decoders, decimated
(scipy.signal.decimate, anti-aliased) and written again through the recording writer, then
read back and extracted as ``tracksense extract`` does; and one BorealTC run resampled and
imported through the CSV importer.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.errors import ConfigError, FeatureError
from tracksense.features.rates import RATE_INTERVALS, StreamRate, measure_rate
from tracksense.features.spectra import band_power_db
from tracksense.features.table import ACC_BANDS_HZ, IMU_AXES, IMU_BANDS_HZ, band_column
from tracksense.features.windows import IMU_COLUMNS, MOTOR_COLUMNS, StreamingExtractor

BOREAL = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "borealtc"
Q = 2  # decimation factor: maxxii's 400 Hz IMU and 100 Hz motors -> 200 Hz and 50 Hz
_MOTOR_FIELDS = (
    "current_left",
    "current_right",
    "speed_left",
    "speed_right",
    "sprocket_speed_left",
    "sprocket_speed_right",
    "voltage",
)

# Features that do not depend on the sample rate, and how closely they must agree between
# the nominal-rate run and its decimated copy (each windows' values, all valid windows).
# Means and integrals of band-limited quantities: the decimation filter leaves them.
REL_TOL = {
    "current_mean": 5e-3,
    "current_left_mean": 5e-3,
    "current_right_mean": 5e-3,
    "current_rms": 5e-3,
    "current_per_speed": 5e-3,
    "current_per_motion": 5e-3,
    "equivalent_track": 1e-2,
    # normalised: the EKF noises are set per second (see WindowSettings)
    "equivalent_track_var": 2e-2,
}
ABS_TOL = {
    "speed_mean": 1e-3,  # m/s
    "dv_mean": 1e-3,  # m/s
    "yaw_rate_mean": 1e-3,  # rad/s
    "pitch_mean": 1e-4,  # rad
    "roll_mean": 1e-4,  # rad
    "acc_x_mean": 1e-3,  # m/s^2
    "mu_r": 2e-3,  # -
    # a few motor samples of a 10 s window change label at half the rate
    "turning_fraction": 0.01,
    "straight_fraction": 0.01,
    # normalised: band power per Hz of the nominal band; what differs is the current's
    # power above the slower run's Nyquist frequency (measured: median 0.4 dB, max 1.8 dB)
    "current_psd_db": 2.0,
    # harmonic frequencies [Hz]: the same peak, refined between bins of the same width
    **{f"acc_h{k}_hz": 0.05 for k in (1, 3, 5, 7)},
    # PSD levels [dB re (m/s^2)^2/Hz]: a density per Hz at a resolution of 1/welch_segment_s
    # whatever the rate (Welch statistical spread on shifted samples: measured <= 0.3 dB)
    **{f"acc_h{k}_db": 0.5 for k in (1, 3, 5, 7)},
}
# Rate-dependent over all samples (they integrate the spectrum up to the Nyquist frequency:
# over the samples, measured median -10 % for ax_std, -7 % for gz_std and
# yaw_rate_abs_mean, -2.5 % for current_std), normalised by taking them on the signal
# band-limited to features.imu_statistics_hz / current_statistics_hz (features.band_limit).
# Per column: the median window's difference (relative, or absolute for the shape
# statistics and the peak rate, which cross zero) and the bound on every window
# (rtol, atol). Measured on seeds 3-5: IMU <= 0.3 % in every window; currents <= 0.05 %
# (std, crest) to 1.6 % (skew) in the median window. The worst window starts as the vehicle
# sets off from standstill: a current step at its first samples, which half the rate
# samples with a half-sample offset at the window edge (measured up to 13 % for std, 26 %
# for the peak height, 31 % for skew and 26 % for kurtosis); the peak rate differs by at
# most one peak per 10 s window.
NORMALISED_REL = {
    **{c: 3e-3 for c in ("ax_std", "ay_std", "acc_z_std", "gx_std", "gy_std", "gz_std")},
    "yaw_rate_abs_mean": 3e-3,
    "acc_z_std_per_motion": 3e-3,
    "gz_std_per_motion": 3e-3,
    "current_std": 3e-3,
    "current_crest": 3e-3,
    "current_peak_height": 1e-2,
}
NORMALISED_ABS = {"current_skew": 0.03, "current_kurtosis": 0.03, "current_peak_rate": 0.02}
EVERY_WINDOW = {
    **{c: (1e-2, 0.0) for c in NORMALISED_REL},
    "current_std": (0.2, 0.0),
    "current_peak_height": (0.3, 0.0),
    "current_skew": (0.4, 0.05),
    "current_kurtosis": (0.4, 0.05),
    "current_peak_rate": (0.0, 0.15),  # peaks/s: one peak in a 10 s window
}


def _comparable_bands(nyquist_hz: float) -> list[str]:
    """Band-power columns [dB re unit^2] below 0.8 of the slower run's Nyquist frequency
    (above that, the anti-alias filter of the decimation rolls off)."""
    cols = [band_column("acc", b) for b in ACC_BANDS_HZ if b[1] <= 0.8 * nyquist_hz]
    for axis in IMU_AXES:
        cols += [band_column(f"imu_{axis}", b) for b in IMU_BANDS_HZ if b[1] <= 0.8 * nyquist_hz]
    return cols


def _write_recording(path: Path, config: Any, imu: dict, motors: dict, start_ns: int) -> None:
    """Write decoded streams through the project's recording writer, 0.5 s blocks."""
    from tracksense.drivers.recording.writer import RecordingWriter
    from tracksense.drivers.samples import ImuBlock, MotorBlock

    ti = start_ns + np.round(imu["t"] * 1e9).astype(np.int64)
    tm = start_ns + np.round(motors["t"] * 1e9).astype(np.int64)
    step = 500_000_000
    with RecordingWriter(path, vehicle=config, label="gravel") as w:
        for e in range(int(min(ti[0], tm[0])), int(max(ti[-1], tm[-1])) + 1, step):
            s = (ti >= e) & (ti < e + step)
            if s.any():
                acc = np.column_stack([imu[a][s] for a in ("ax", "ay", "az")])
                gyro = np.column_stack([imu[a][s] for a in ("gx", "gy", "gz")])
                w.write_imu_block(ImuBlock(t_ns=ti[s], acc=acc, gyro=gyro))
            s = (tm >= e) & (tm < e + step)
            if s.any():
                cols = {c: motors[c][s] for c in _MOTOR_FIELDS}
                cols["track_speed_left"] = cols.pop("speed_left")
                cols["track_speed_right"] = cols.pop("speed_right")
                w.write_motor_block(MotorBlock(t_ns=tm[s], **cols))


def _decimated(df: pd.DataFrame, columns: tuple[str, ...], q: int) -> dict[str, np.ndarray]:
    from scipy.signal import decimate

    out = {c: decimate(df[c].to_numpy(float), q, ftype="fir", zero_phase=True) for c in columns}
    out["t"] = df["t"].to_numpy(float)[::q]
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 120 s simulated gravel run at maxxii's nominal rates and its copy at half the rates."""
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.simulate.run import simulate_recording

    config = load_vehicle_config("maxxii")
    folder = tmp_path_factory.mktemp("rates")
    nominal = simulate_recording(config, "gravel", 120.0, folder / "nominal.mcap", seed=3)
    rec = read_recording(nominal)
    imu = _decimated(rec.imu, IMU_COLUMNS[1:], Q)
    motors = _decimated(rec.motors, _MOTOR_FIELDS, Q)
    slow = folder / "half_rate.mcap"
    _write_recording(slow, config, imu, motors, rec.start_ns)
    return {"config": config, "nominal": nominal, "slow": slow, "folder": folder}


def _extract(path: Path, caplog: pytest.LogCaptureFixture, **kw: Any) -> tuple[Any, list[str]]:
    from tracksense.pipeline.extract_recording import extract_recording

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="tracksense.features"):
        table = extract_recording(path, **kw)
    return table, [r.getMessage() for r in caplog.records]


def test_a_run_at_half_the_rates_keeps_every_window_valid_with_one_warning_per_stream(
    runs: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    nominal, quiet = _extract(runs["nominal"], caplog)
    slow, lines = _extract(runs["slow"], caplog)
    assert quiet == []  # at the nominal rates: no warning
    assert nominal["valid"].sum() >= 20
    assert list(slow["t_start"]) == list(nominal["t_start"])
    lost = nominal["valid"] & ~slow["valid"]
    assert not lost.any(), slow.loc[lost, "invalid_reason"].tolist()
    assert len(lines) == 2
    imu_line, motor_line = sorted(lines)
    for line, stream, measured, nominal_hz in (
        (imu_line, "imu", "200.00", "400"),
        (motor_line, "motors", "50.00", "100"),
    ):
        assert line.startswith(str(runs["slow"]))
        assert f"{stream} stream measured at {measured} Hz, nominal {nominal_hz} Hz" in line


def test_features_of_the_same_run_agree_at_half_the_rates(
    runs: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    nominal, _ = _extract(runs["nominal"], caplog)
    slow, _ = _extract(runs["slow"], caplog)
    both = nominal["valid"].to_numpy() & slow["valid"].to_numpy()
    nyquist = 0.5 * runs["config"].sensors.imu_rate_hz / Q
    bands = _comparable_bands(nyquist)
    assert len(bands) > 30
    checked = 0
    for col in (*REL_TOL, *ABS_TOL, *bands):
        a, b = nominal.loc[both, col].to_numpy(float), slow.loc[both, col].to_numpy(float)
        # a feature defined at one rate is defined at the other
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=col)
        ok = np.isfinite(a)
        if col in REL_TOL:
            np.testing.assert_allclose(b[ok], a[ok], rtol=REL_TOL[col], atol=0, err_msg=col)
        else:
            np.testing.assert_allclose(
                b[ok], a[ok], rtol=0, atol=ABS_TOL.get(col, 0.5), err_msg=col
            )
        checked += int(ok.sum())
    assert checked > 1000


def test_rate_dependent_statistics_agree_at_half_the_rates_in_their_band(
    runs: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    nominal, _ = _extract(runs["nominal"], caplog)
    slow, _ = _extract(runs["slow"], caplog)
    both = nominal["valid"].to_numpy() & slow["valid"].to_numpy()
    for col, (rtol, atol) in EVERY_WINDOW.items():
        a, b = nominal.loc[both, col].to_numpy(float), slow.loc[both, col].to_numpy(float)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=col)
        ok = np.isfinite(a)
        assert ok.sum() >= 15, col
        d = np.abs(b[ok] - a[ok])
        typical = np.median(d / np.abs(a[ok])) if col in NORMALISED_REL else np.median(d)
        assert typical <= {**NORMALISED_REL, **NORMALISED_ABS}[col], (col, typical)
        np.testing.assert_allclose(b[ok], a[ok], rtol=rtol, atol=atol, err_msg=col)


def test_a_statistics_band_above_a_streams_nyquist_leaves_its_columns_nan_with_the_reason(
    runs: dict[str, Any], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from tracksense.features.window_features import statistics_band_warning

    text = (
        runs["config"]
        .toml_text.replace("imu_statistics_hz = 80.0", "imu_statistics_hz = 150.0")
        .replace("current_statistics_hz = 20.0", "current_statistics_hz = 30.0")
    )
    assert "imu_statistics_hz = 150.0" in text and "current_statistics_hz = 30.0" in text
    toml = tmp_path / "band.toml"
    toml.write_text(text)
    config = load_vehicle_config(toml)
    nominal, quiet = _extract(runs["nominal"], caplog, config=config)
    slow, lines = _extract(runs["slow"], caplog, config=config)
    assert quiet == []
    # one line per stream, its rate and the key of the band above its Nyquist frequency
    imu_line, motor_line = sorted(lines)
    assert "imu stream measured at 200.00 Hz" in imu_line
    assert imu_line.endswith(
        "; features.imu_statistics_hz = 150 Hz lies above its 100 Hz Nyquist: "
        "the IMU *_std and yaw_rate_abs_mean are NaN"
    )
    assert "motors stream measured at 50.00 Hz" in motor_line
    assert "; features.current_statistics_hz = 30 Hz lies above its 25 Hz Nyquist" in motor_line
    imu_cols = ["ax_std", "acc_z_std", "gz_std", "yaw_rate_abs_mean", "gz_std_per_motion"]
    current_cols = ["current_std", "current_peak_rate", "current_crest", "current_kurtosis"]
    moving = nominal["valid"] & nominal["current_mean"].notna()
    assert moving.sum() >= 15 and (slow["valid"] == nominal["valid"]).all()
    # below the nominal Nyquist frequencies (200 and 50 Hz) computed, above the half-rate
    # run's (100 and 25 Hz) NaN, each window saying why; the rate-free columns stay
    assert nominal.loc[moving, imu_cols + current_cols].notna().all().all()
    assert slow.loc[moving, imu_cols + current_cols].isna().all().all()
    assert slow.loc[moving, ["current_mean", "speed_mean", "acc_h1_hz"]].notna().all().all()
    reasons = slow.loc[moving, "nan_reasons"]
    assert reasons.str.contains("imu_std,yaw_rate_abs_mean:band_above_nyquist").all()
    assert reasons.str.contains("current_std,current_shape:band_above_nyquist").all()
    assert not nominal["nan_reasons"].str.contains("band_above_nyquist").any()
    # the clause a stream's rate warning line carries
    assert statistics_band_warning(config, "imu", 200.0) == (
        "features.imu_statistics_hz = 150 Hz lies above its 100 Hz Nyquist: "
        "the IMU *_std and yaw_rate_abs_mean are NaN"
    )
    assert "features.current_statistics_hz = 30 Hz" in statistics_band_warning(
        config, "motors", 50.0
    )
    assert statistics_band_warning(config, "imu", 400.0) is None


def test_a_band_above_the_nyquist_of_a_stream_near_its_nominal_rate_gets_its_own_line(
    runs: dict[str, Any], tmp_path: Path
) -> None:
    # 190 Hz is below the nominal 400 Hz IMU's Nyquist (a valid config), above that of an
    # IMU at 370 Hz, which is within the 10 % tolerance (no rate line of its own)
    text = runs["config"].toml_text.replace("imu_statistics_hz = 80.0", "imu_statistics_hz = 190.0")
    toml = tmp_path / "edge.toml"
    toml.write_text(text)
    lines: list[str] = []
    ex = StreamingExtractor(load_vehicle_config(toml), source="edge.mcap", on_warning=lines.append)
    ti, tm = np.arange(0.0, 25.0, 1 / 370.0), np.arange(0.0, 25.0, 1 / 100.0)
    rows = ex.push_imu(ti, *np.zeros((6, ti.size))) + ex.push_motors(tm, *np.ones((4, tm.size)))
    rows += ex.flush()
    want = (
        "edge.mcap: imu stream measured at 370.00 Hz: features.imu_statistics_hz = 190 Hz "
        "lies above its 185 Hz Nyquist: the IMU *_std and yaw_rate_abs_mean are NaN"
    )
    assert lines == ex.warnings == [want]
    valid = [r for r in rows if r["valid"]]
    assert valid and all(np.isnan(r["ax_std"]) for r in valid)
    assert all("imu_std,yaw_rate_abs_mean:band_above_nyquist" in r["nan_reasons"] for r in valid)


def test_statistics_bands_are_checked_and_travel_with_the_table(
    runs: dict[str, Any], tmp_path: Path
) -> None:
    from tracksense.features.table import (
        TableSettings,
        merge_settings,
        read_table_settings,
        statistics_mismatch,
    )
    from tracksense.pipeline.cli import main

    text = runs["config"].toml_text
    for key, bad, problem in (
        ("imu_statistics_hz = 80.0", "imu_statistics_hz = 200.0", "below the Nyquist"),
        ("current_statistics_hz = 20.0", "current_statistics_hz = -1.0", "must be > 0"),
    ):
        with pytest.raises(ConfigError, match=rf"features\.{key.split()[0]} = .*{problem}"):
            parse_vehicle_config(text.replace(key, bad), "copy.toml")
    # unset: 0.2 of the nominal rate (0.4 of its Nyquist frequency)
    bare = text.replace("imu_statistics_hz = 80.0", "").replace("current_statistics_hz = 20.0", "")
    assert parse_vehicle_config(bare).statistics_hz() == (80.0, 20.0)
    out = tmp_path / "f.parquet"
    assert main(["extract", str(runs["slow"]), "-o", str(out), "--quiet"]) == 0
    settings = read_table_settings(out)
    assert settings is not None and settings.statistics() == (80.0, 20.0)
    assert TableSettings.from_dict(settings.to_dict()) == settings  # -> the model file
    assert statistics_mismatch(settings, runs["config"]) is None
    husky = load_vehicle_config("husky")
    assert "trained on statistics bands IMU 80 Hz, currents 20 Hz" in str(
        statistics_mismatch(settings, husky)
    )
    before = dataclasses.replace(settings, imu_statistics_hz=None, current_statistics_hz=None)
    assert "statistics over all samples" in str(statistics_mismatch(before, runs["config"]))
    assert statistics_mismatch(None, runs["config"]) is None  # no settings: nothing known
    other = dataclasses.replace(settings, imu_statistics_hz=40.0)
    with pytest.raises(FeatureError, match="different statistics bands: a IMU 80 Hz"):
        merge_settings([settings, other], ["a", "b"])
    assert merge_settings([settings, settings]) == settings


def test_streaming_at_another_rate_equals_batch_however_the_data_is_cut(
    runs: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.features.windows import extract_windows

    config = runs["config"]
    rec = read_recording(runs["slow"])
    batch_lines: list[str] = []
    batch = extract_windows(rec.imu, rec.motors, config, on_warning=batch_lines.append)
    rng = np.random.default_rng(1)
    live_lines: list[str] = []
    ex = StreamingExtractor(config, on_warning=live_lines.append)
    rows: list[dict[str, Any]] = []
    imu = [rec.imu[c].to_numpy(float) for c in IMU_COLUMNS]
    mot = [rec.motors[c].to_numpy(float) for c in MOTOR_COLUMNS]
    i = m = 0
    while i < imu[0].size or m < mot[0].size:  # random block sizes, streams interleaved
        if i < imu[0].size:
            j = i + int(rng.integers(1, 120))
            rows += ex.push_imu(*(a[i:j] for a in imu))
            i = j
        if m < mot[0].size:
            k = m + int(rng.integers(1, 30))
            rows += ex.push_motors(*(a[m:k] for a in mot))
            m = k
    rows += ex.flush()
    assert ex.rates["imu"].frozen and ex.rates["motors"].frozen
    live = pd.DataFrame(rows)
    assert len(live) == len(batch)
    for col in batch.columns:
        np.testing.assert_array_equal(live[col].to_numpy(), batch[col].to_numpy(), err_msg=col)
    assert live_lines == batch_lines and len(live_lines) == 2


def test_a_band_above_nyquist_is_refused_in_one_line_naming_the_key(
    runs: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tracksense.pipeline.cli import main

    text = runs["config"].toml_text.replace(
        "fundamental_band_hz = [5.0, 15.0]", "fundamental_band_hz = [110.0, 150.0]"
    )
    assert "[110.0, 150.0]" in text
    toml = tmp_path / "band.toml"
    toml.write_text(text)
    # below the nominal 200 Hz Nyquist, the band is a valid config ...
    assert load_vehicle_config(toml).features.fundamental_band_hz == (110.0, 150.0)
    out = tmp_path / "f.parquet"
    # ... and at the nominal rate it extracts, but the half-rate run's Nyquist is 100 Hz
    assert main(["extract", str(runs["slow"]), "--config", str(toml), "-o", str(out), "--quiet"])
    err = [line for line in capsys.readouterr().err.splitlines() if line]
    assert len(err) == 1, err
    assert "features.fundamental_band_hz = [110, 150] Hz" in err[0]
    assert "Nyquist frequency 100 Hz" in err[0] and str(runs["slow"]) in err[0]
    # the live path refuses it at its first window
    ex = StreamingExtractor(load_vehicle_config(toml), source="live")
    ti, tm = np.arange(0.0, 12.0, 1 / 200.0), np.arange(0.0, 12.0, 1 / 50.0)
    ex.push_imu(ti, *np.zeros((6, ti.size)))
    with pytest.raises(FeatureError, match=r"^live: features\.fundamental_band_hz = \[110, 150\]"):
        ex.push_motors(tm, *np.ones((4, tm.size)))


def test_a_config_band_wholly_above_the_nominal_nyquist_is_refused() -> None:
    text = load_vehicle_config("husky").toml_text
    bad = text.replace("fundamental_band_hz = [4.0, 30.0]", "fundamental_band_hz = [60.0, 80.0]")
    with pytest.raises(ConfigError, match=r"features\.fundamental_band_hz = \[60, 80\]: lies"):
        parse_vehicle_config(bad, "husky-copy.toml")
    flipped = text.replace("fundamental_band_hz = [4.0, 30.0]", "fundamental_band_hz = [30.0, 4.0]")
    with pytest.raises(ConfigError, match=r"features\.fundamental_band_hz = \[30, 4\]"):
        parse_vehicle_config(flipped, "husky-copy.toml")


def test_stream_rate_is_the_median_interval_robust_to_gaps_and_block_cuts() -> None:
    t = np.arange(0.0, 10.0, 0.02)  # 50 Hz
    t = np.concatenate((t[:100], t[150:]))  # a 1 s gap among the first intervals
    assert measure_rate(t) == pytest.approx(50.0)
    assert np.isnan(measure_rate(t[:1]))
    whole, cut = StreamRate("imu", 100.0, "k"), StreamRate("imu", 100.0, "k")
    whole.add(t)
    for a, b in zip([0, 7, 8, 90, 300], [7, 8, 90, 300, t.size], strict=True):
        cut.add(t[a:b])
    ends = np.array([0.01, 0.5, 2.0, 5.0, 9.0, 100.0])
    np.testing.assert_array_equal(whole.at(ends), cut.at(ends))
    assert np.isnan(whole.at(ends)[0])  # one sample before the end: no rate yet
    assert whole.frozen and whole.hz == pytest.approx(50.0)
    assert whole.at(np.array([100.0]))[0] == whole.hz  # fixed after RATE_INTERVALS
    assert whole.warning("run.mcap") == (
        "run.mcap: imu stream measured at 50.00 Hz, nominal 100 Hz (k): "
        "processed at its measured rate"
    )
    near = StreamRate("imu", 52.0, "k")
    near.add(t[: RATE_INTERVALS + 1])
    assert near.warning("run.mcap") is None  # within 10 %


def test_the_rate_of_jittered_or_bunched_host_times_is_the_sample_rate() -> None:
    """Host receive times of a 400 Hz sensor: jittered by +-1.25 periods (sorted, as a
    log holds them) or read 4 at a time. One interval's median took the short intervals
    such times have (426 Hz here; ~1e6 Hz for the bunches); baselines of 8 intervals do not,
    and a gap or 5 % dropped samples still do not move the median."""
    rng = np.random.default_rng(3)
    k = np.arange(RATE_INTERVALS + 1)
    period = 1 / 400
    jittered = np.sort(k * period + rng.uniform(-1.25, 1.25, k.size) * period)
    bunched = (k // 4) * 4 * period + (k % 4) * 1e-6
    gap = k * period + np.where(k >= 128, 2.0, 0.0)
    dropped = np.arange(2 * k.size)[rng.uniform(size=2 * k.size) > 0.05][: k.size] * period
    for t in (jittered, bunched, gap, dropped):
        assert measure_rate(t) == pytest.approx(400.0, rel=0.02)
    # the old single-interval median, for the record of what it measured
    assert 1 / np.median(np.diff(jittered)) > 420


def test_the_imu_rate_is_measured_on_its_device_clock_not_on_slewed_host_times(vehicle):
    """A busy start: the first serial reads come 0.15 s late, and the logger's alignment
    takes that latency drop in at a quarter of each device step (drivers/logger.py), so
    most of the first RATE_INTERVALS host intervals are 3/4 of the device's: their median
    says 533 Hz. The device clock says 400 Hz, and so does the stream's measured rate."""
    from tracksense.drivers.logger import SLEW_DIVISOR

    n, step = 4000, 2_500_000  # 10 s at 400 Hz [ns]
    device = np.arange(n, dtype=np.int64) * step
    offset = np.maximum(150_000_000 - np.arange(n) * (step // SLEW_DIVISOR), 0)
    t = (device + offset) / 1e9
    assert measure_rate(t[: RATE_INTERVALS + 1]) == pytest.approx(400 * 4 / 3)
    rate = StreamRate("imu", 400.0, "k")
    rate.add(t, device / 1e9)
    assert rate.hz == pytest.approx(400.0) and rate.warning("run") is None
    ex = StreamingExtractor(vehicle, window_s=10.0, hop_s=5.0)
    zeros = np.zeros(n)
    for a in range(0, n, 40):  # the live loop's blocks
        b = a + 40
        ex.push_imu(t[a:b], *(zeros[a:b],) * 6, clock=device[a:b] / 1e9)
    assert ex.rates["imu"].hz == pytest.approx(400.0) and not ex.warnings
    # a clock that does not advance (repeated device times), or none: the host times
    stuck = StreamRate("imu", 400.0, "k")
    stuck.add(t, np.zeros(n))
    assert stuck.hz == pytest.approx(400 * 4 / 3)
    half = StreamRate("imu", 400.0, "k")  # a clock in some blocks only
    half.add(t[:100])
    half.add(t[100:], device[100:] / 1e9)
    assert half.hz == pytest.approx(400.0)


def test_band_powers_do_not_depend_on_the_last_digit_of_the_measured_rate() -> None:
    rng = np.random.default_rng(2)
    Pxx = rng.exponential(1.0, 26)
    for fs in (99.99999, 100.0, 100.00001):  # 2 Hz bins; 0.5-2 Hz holds none of them
        f = np.arange(26) * fs / 50
        got = band_power_db(f, Pxx, bands=((0.5, 2.0), (2.0, 5.0), (40.0, 50.0)), fs=fs)
        assert np.isnan(got[0])
        assert got[1] == pytest.approx(10 * np.log10((Pxx[1] + Pxx[2]) * fs / 50))
        assert np.isfinite(got[2])  # ends on Nyquist


def _borealtc_copy(dst: Path, run: str, *, imu_hz: float | None, motor_hz: float | None) -> None:
    """One BorealTC run in its CSV layout, optionally resampled (anti-aliased)."""
    from csv_resample import resample_table

    src = BOREAL / "ASPHALT"
    (dst / "ASPHALT").mkdir(parents=True)
    for name, rate in ((f"imu_{run}.csv", imu_hz), (f"pro_{run}.csv", motor_hz)):
        df = pd.read_csv(src / name)
        if rate is not None:
            df = resample_table(df, rate)
        df.to_csv(dst / "ASPHALT" / name, index=False)


@pytest.mark.skipif(not BOREAL.is_dir(), reason="../shared/datasets/borealtc not present")
def test_a_borealtc_run_at_imu_50_hz_and_motors_15_hz_keeps_its_windows_valid(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from tracksense.pipeline.import_csv import import_csv

    tables = {}
    for name, imu_hz, motor_hz in (("nominal", None, None), ("other", 50.0, 15.0)):
        src = tmp_path / f"src_{name}"
        _borealtc_copy(src, "00", imu_hz=imu_hz, motor_hz=motor_hz)
        report = import_csv(src, vehicle="husky", out_dir=tmp_path / name, progress=False)
        assert len(report.imported) == 1 and not report.skipped, str(report)
        tables[name] = _extract(report.imported[0].output, caplog, window_s=1.7, hop_s=1.7)
    (nominal, quiet), (other, lines) = tables["nominal"], tables["other"]
    assert quiet == [] and nominal["valid"].sum() >= 20
    assert sorted(line.split(": ")[1].split(" stream")[0] for line in lines) == ["imu", "motors"]
    assert any("50.00 Hz, nominal 100 Hz" in x for x in lines)
    assert any("15.00 Hz, nominal 6.5 Hz" in x for x in lines)
    common = nominal.merge(other, on="t_start", suffixes=("", "_other"))
    assert len(common) >= len(nominal) - 1
    lost = common["valid"] & ~common["valid_other"]
    assert not lost.any(), common.loc[lost, "invalid_reason_other"].tolist()
