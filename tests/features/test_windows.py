"""Windowed extraction: validity flags, streaming == batch, low-rate data, real data."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracksense.config import SensorsConfig, load_vehicle_config
from tracksense.errors import FeatureError
from tracksense.features.resistance import STANDARD_GRAVITY
from tracksense.features.table import CONTRACT_COLUMNS, FEATURE_COLUMNS, rows_to_frame
from tracksense.features.windows import (
    IMU_COLUMNS,
    MOTOR_COLUMNS,
    StreamingExtractor,
    extract_windows,
)

BOREAL = Path(__file__).resolve().parents[3] / "shared" / "datasets" / "borealtc"
CFG = load_vehicle_config()
# Husky-like rates; like the husky config, harmonics of the in-band peak (its synthetic
# vibration is not locked to track speed / pitch).
LOW_RATE = dataclasses.replace(
    CFG,
    sensors=SensorsConfig(imu_rate_hz=100.0, motor_rate_hz=6.5),
    features=dataclasses.replace(CFG.features, harmonic_base="fundamental"),
)
B_S, MU, F1 = 1.25, 0.4, 10.0


def synth(
    duration: float = 40.0,
    *,
    fs_imu: float = 400.0,
    fs_mot: float = 100.0,
    segment_s: float = 10.0,
    jitter: float = 0.0,
    quantum: float = 0.0,
    f1: float = F1,
    seed: int = 0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Straight runs and 45 deg/s turns alternating; equivalent track B_S, resistance MU."""
    rng = np.random.default_rng(seed)
    tm = np.arange(0.0, duration, 1 / fs_mot)
    tm = tm + rng.uniform(-jitter, jitter, tm.size) / fs_mot
    ti = np.arange(0.0, duration, 1 / fs_imu)
    turn = ((tm // segment_s).astype(int) % 2) == 1
    w = np.where(turn, np.deg2rad(45.0), 0.0)
    dv = w * B_S
    v = 0.75
    vl, vr = v - dv / 2, v + dv / 2
    if quantum:
        vl, vr = np.round(vl / quantum) * quantum, np.round(vr / quantum) * quantum
    d, m = CFG.drivetrain, CFG.vehicle.mass_kg
    gain = d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a / d.sprocket_radius_m
    i_straight = MU * m * STANDARD_GRAVITY / 2 / gain + d.no_load_current_a
    il = i_straight + 3.0 * turn + rng.normal(0.0, 0.5, tm.size)
    ir = i_straight + 1.0 * turn + rng.normal(0.0, 0.5, tm.size)
    motors = pd.DataFrame(dict(zip(MOTOR_COLUMNS, (tm, il, ir, vl, vr), strict=True)))
    wi = np.interp(ti, tm, w)
    az = STANDARD_GRAVITY + sum(
        a * np.sin(2 * np.pi * k * f1 * ti) for k, a in ((1, 1.0), (3, 0.5), (5, 0.3), (7, 0.2))
    )
    noise = rng.normal(0.0, 0.02, (6, ti.size))
    imu = pd.DataFrame(
        dict(
            zip(
                IMU_COLUMNS,
                (ti, *noise[:2], az + noise[2], *noise[3:5], wi + noise[5]),
                strict=True,
            )
        )
    )
    return imu, motors


def test_features_on_a_synthetic_run() -> None:
    imu, motors = synth()
    df = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0, recording="r", label="x")
    assert list(df.columns) == list(CONTRACT_COLUMNS)
    assert len(df) == 7 and df.valid.all() and (df.invalid_reason == "").all()
    assert (df.recording == "r").all() and (df.label == "x").all()
    turning = df[df.t_start == 10.0].iloc[0]
    assert turning.maneuver == "turning"
    assert abs(turning.equivalent_track - B_S) / B_S < 0.01
    straight = df[df.maneuver == "straight"]
    assert len(straight) >= 2 and straight.equivalent_track.isna().all()
    assert straight.nan_reasons.str.contains("equivalent_track:not_turning").all()
    assert np.allclose(straight.mu_r, MU, atol=0.02)
    for k in (1, 3, 5, 7):
        assert np.allclose(df[f"acc_h{k}_hz"], k * F1, atol=0.2)
    assert np.isfinite(df.current_psd_db).all() and np.isfinite(df.current_peak_rate).all()
    assert np.allclose(df.speed_mean, 0.75)


def _damage(imu: pd.DataFrame, motors: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    imu, motors = imu.copy(), motors.copy()
    imu.loc[(imu.t > 3.0) & (imu.t < 3.01), "az"] = np.nan  # NaN in window 0
    imu = imu[(imu.t < 12.0) | (imu.t > 12.5)]  # 0.5 s IMU gap in windows 1-2
    motors = motors[(motors.t < 31.0) | (motors.t > 33.5)]  # too few motor samples
    return imu, motors


def test_nan_gaps_and_drops_are_flagged_not_raised() -> None:
    imu, motors = _damage(*synth())
    df = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0)
    first = df.iloc[0]
    assert not first.valid and first.invalid_reason == "imu:nan"
    assert np.isnan(first.acc_h1_db) and np.isnan(first.equivalent_track)
    # The motors of that window are fine: currents are still computed.
    assert np.isfinite(first.current_mean)
    gap = df[df.t_start.isin([5.0, 10.0])]
    assert gap.invalid_reason.str.startswith("imu:gap").all()
    drop = df[df.t_start.isin([25.0, 30.0])]
    assert drop.invalid_reason.str.contains("motors:too_few_samples").all()
    assert drop.current_mean.isna().all() and np.isfinite(drop.acc_h1_hz).all()
    assert df.valid.sum() == len(df) - 5
    invalid = df[~df.valid]
    assert (invalid.invalid_reason != "").all()


def test_constant_short_and_empty_recordings() -> None:
    imu, motors = synth(20.0)
    for c in IMU_COLUMNS[1:]:
        imu[c] = 0.0
    imu["az"] = STANDARD_GRAVITY
    for c in MOTOR_COLUMNS[1:]:
        motors[c] = 0.0
    df = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0)
    assert len(df) == 3 and df.valid.all() and (df.maneuver == "stopped").all()
    assert df.acc_h1_hz.isna().all() and df.current_mean.isna().all()
    assert df.nan_reasons.str.contains("currents:stopped").all()
    assert (df.acc_z_std == 0).all()
    # Shorter than one window: an empty table with every column.
    short = extract_windows(*synth(3.0), CFG, window_s=10.0, hop_s=5.0)
    assert list(short.columns) == list(CONTRACT_COLUMNS) and len(short) == 0
    # A stream missing altogether: windows flagged, not an exception.
    imu, motors = synth(20.0)
    none = extract_windows(imu, motors.iloc[:0], CFG, window_s=10.0, hop_s=5.0)
    assert len(none) == 3 and not none.valid.any()
    assert none.invalid_reason.str.contains("motors:too_few_samples").all()
    assert none.current_mean.isna().all() and np.isfinite(none.acc_h1_hz).all()


def test_missing_column_raises_one_line() -> None:
    imu, motors = synth(12.0)
    with pytest.raises(FeatureError, match="motors table is missing columns: speed_right"):
        extract_windows(imu, motors.drop(columns="speed_right"), CFG)


def _stream(imu: pd.DataFrame, motors: pd.DataFrame, seed: int, **kw: object) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    ex = StreamingExtractor(**kw)  # type: ignore[arg-type]
    streams = {
        "imu": (imu.to_numpy().T, ex.push_imu),
        "motors": (motors.to_numpy().T, ex.push_motors),
    }
    pos = dict.fromkeys(streams, 0)
    rows: list[dict] = []
    early = 0
    while any(pos[s] < streams[s][0].shape[1] for s in streams):
        s = str(rng.choice([k for k in streams if pos[k] < streams[k][0].shape[1]]))
        data, push = streams[s]
        n = int(rng.integers(1, 700))
        got = push(*data[:, pos[s] : pos[s] + n])
        rows += got
        early += len(got)
        pos[s] += n
    rows += ex.flush()
    assert early > 0  # windows come out while the data streams in
    return rows_to_frame(rows)


@pytest.mark.parametrize("seed", [0, 1])
def test_streaming_equals_batch(seed: int) -> None:
    imu, motors = _damage(*synth(45.0, seed=seed))
    batch = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=3.0)
    stream = _stream(imu, motors, seed, config=CFG, window_s=10.0, hop_s=3.0)
    pd.testing.assert_frame_equal(stream, batch, check_exact=False, rtol=1e-12, atol=0.0)


def test_low_rate_windows() -> None:
    f1 = 11.0
    imu, motors = synth(
        34.0, fs_imu=100.0, fs_mot=6.5, segment_s=8.5, jitter=0.2, quantum=1 / 127, f1=f1
    )
    df = extract_windows(imu, motors, LOW_RATE, window_s=1.7, hop_s=1.7)
    assert len(df) == 20
    assert df.valid.mean() >= 0.9
    ok = df[df.valid]
    assert np.allclose(ok.acc_h1_hz, f1, atol=0.5)
    assert np.allclose(ok.acc_h3_hz, 3 * f1, atol=0.5)
    # 55 and 77 Hz are above the 50 Hz Nyquist: not searched.
    assert ok.acc_h5_hz.isna().all() and ok.acc_h7_db.isna().all()
    assert ok.nan_reasons.str.contains("acc_h5,acc_h7:above_nyquist").all()
    assert np.isfinite(ok.current_mean).all() and np.isfinite(ok.current_psd_db).all()
    assert set(ok.maneuver) <= {"straight", "turning"}
    stream = _stream(imu, motors, 3, config=LOW_RATE, window_s=1.7, hop_s=1.7)
    pd.testing.assert_frame_equal(stream, df, check_exact=False, rtol=1e-12, atol=0.0)


@pytest.mark.realdata
@pytest.mark.skipif(not BOREAL.is_dir(), reason="needs ../shared/datasets/borealtc")
def test_borealtc_run() -> None:
    raw_imu = pd.read_csv(BOREAL / "ASPHALT" / "imu_00.csv")
    raw_pro = pd.read_csv(BOREAL / "ASPHALT" / "pro_00.csv")
    imu = raw_imu.rename(columns={"time": "t", "wx": "gx", "wy": "gy", "wz": "gz"})
    motors = raw_pro.rename(
        columns={
            "time": "t",
            "curL": "current_left",
            "curR": "current_right",
            "velL": "speed_left",
            "velR": "speed_right",
        }
    )
    df = extract_windows(imu, motors, LOW_RATE, window_s=1.7, hop_s=1.7, label="ASPHALT")
    assert len(df) >= 25 and df.valid.mean() > 0.8
    ok = df[df.valid]
    for k in (1, 3, 5, 7):
        hz = ok[f"acc_h{k}_hz"].dropna()
        assert (hz < 50.0).all()
    lo, hi = LOW_RATE.features.fundamental_band_hz
    assert ok.acc_h1_hz.between(lo - 0.3, hi + 0.3).all()
    moving = ok[ok.maneuver != "stopped"]
    assert np.isfinite(moving.current_mean).mean() > 0.9
    assert np.isfinite(ok[list(FEATURE_COLUMNS)].to_numpy()).mean() > 0.5


def test_bad_timestamps_are_dropped_the_same_way_in_both_paths() -> None:
    imu, motors = synth(25.0)
    # A NaN time (at 0.25 s, window 0 only), a repeated block (clock jump back), a duplicate.
    imu.loc[100, "t"] = np.nan
    imu = pd.concat([imu.iloc[:2000], imu.iloc[1500:2500], imu.iloc[2000:]], ignore_index=True)
    motors = pd.concat([motors.iloc[:300], motors.iloc[299:]], ignore_index=True)
    batch = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0)
    clean = extract_windows(*synth(25.0), CFG, window_s=10.0, hop_s=5.0)
    assert len(batch) == len(clean) == 4 and batch.valid.all()
    assert (batch.n_imu == clean.n_imu - np.array([1, 0, 0, 0])).all()
    stream = _stream(imu, motors, 5, config=CFG, window_s=10.0, hop_s=5.0)
    pd.testing.assert_frame_equal(stream, batch, check_exact=False, rtol=1e-12, atol=0.0)


def test_block_with_ragged_columns_raises() -> None:
    ex = StreamingExtractor(CFG, 10.0, 5.0)
    with pytest.raises(FeatureError, match="different lengths"):
        ex.push_motors(np.arange(3.0), np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))


def test_a_watermark_closes_the_windows_a_silent_stream_held_open() -> None:
    # the IMU falls silent at 12 s: without a watermark the windows ending at 13 and 16 s
    # wait for it; advance("imu", 17) closes them (flagged: no IMU data in their tail), and
    # IMU samples stamped before 17 s that still come are left out and counted
    imu, motors = synth(30.0)
    ex = StreamingExtractor(CFG, window_s=10.0, hop_s=3.0)
    quiet = imu[imu.t < 12.0]
    rows = ex.push_imu(*(quiet[c].to_numpy() for c in IMU_COLUMNS))
    rows += ex.push_motors(*(motors[c].to_numpy() for c in MOTOR_COLUMNS))
    assert [r["t_end"] for r in rows] == [10.0]
    assert ex.next_window_end == 13.0
    closed = ex.advance("imu", 17.0)
    assert [r["t_end"] for r in closed] == [13.0, 16.0]
    assert not any(r["valid"] for r in closed)
    late = imu[(imu.t >= 12.0) & (imu.t < 17.0)]
    assert ex.push_imu(*(late[c].to_numpy() for c in IMU_COLUMNS)) == []
    assert ex.late["imu"] == len(late) and ex.late["motors"] == 0
    assert ex.advance("imu", 5.0) == []  # a watermark never moves back
    with pytest.raises(FeatureError, match="unknown stream"):
        ex.advance("gps", 20.0)


def test_a_watermark_earns_no_early_close_lead() -> None:
    # advance("imu", t) promises only that no IMU sample stamped before t is still to come:
    # a window ending just after t waits for the samples stamped in [t, end), close_early or not
    imu, motors = synth(30.0, seed=1)
    for close_early in [(), ("imu", "motors")]:
        ex = StreamingExtractor(CFG, 10.0, 5.0, close_early=close_early)
        m = motors[motors.t < 12.0]
        ex.push_motors(*(m[c].to_numpy() for c in MOTOR_COLUMNS))
        a = imu[imu.t < 9.99]
        ex.push_imu(*(a[c].to_numpy() for c in IMU_COLUMNS))
        assert ex.advance("imu", 9.9995) == []
        b = imu[imu.t >= 9.9975].copy()
        b.iloc[0, 0] = 9.9997  # after the watermark, before the end: allowed, and kept
        rows = ex.push_imu(*(b[c].to_numpy() for c in IMU_COLUMNS))
        assert [r["t_end"] for r in rows][:1] == [10.0]
        assert ex.late == {"imu": 0, "motors": 0}


def test_close_early_on_the_last_sample_before_the_end() -> None:
    # motors at 100 Hz with +-1 ms jitter: with close_early, the window [0, 10) closes on the
    # motor sample just before 10 s (within the smallest interval seen) instead of waiting
    # for the next one; streamed in random blocks, rows equal the batch's
    imu, motors = synth(30.0, jitter=0.1, seed=2)
    motors.loc[[0, 1000], "t"] = [0.0, 9.9995]  # the cycle due at 10 s, stamped just before
    batch = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0)
    both = ("imu", "motors")
    early = _stream(imu, motors, 3, config=CFG, window_s=10.0, hop_s=5.0, close_early=both)
    pd.testing.assert_frame_equal(early, batch, check_exact=False, rtol=1e-12, atol=0.0)

    def run(close_early: tuple[str, ...]) -> tuple[StreamingExtractor, list[dict]]:
        ex = StreamingExtractor(CFG, 10.0, 5.0, close_early=close_early)
        rows = ex.push_imu(*(imu[imu.t <= 10.0][c].to_numpy() for c in IMU_COLUMNS))
        m = motors[motors.t < 10.0]
        rows += ex.push_motors(*(m[c].to_numpy() for c in MOTOR_COLUMNS))
        return ex, rows

    ex, rows = run(both)
    assert [r["t_end"] for r in rows] == [10.0]
    smallest = float(np.diff(motors[motors.t < 10.0].t.to_numpy()).min())
    assert ex.lead_s("motors") == pytest.approx(smallest, rel=1e-8) and smallest > 0.008
    assert not ex.measuring("motors")
    assert run(())[1] == []  # the first rule: a motor sample at or after 10 s
    assert StreamingExtractor(CFG, 10.0, 5.0, close_early=both).lead_s("imu") == 0.0
    # a motor sample stamped before 10 s that still comes: left out of [0, 10) (counted),
    # kept for the windows after
    last = float(motors[motors.t < 10.0].t.iloc[-1])
    t = np.array([(last + 10.0) / 2, 10.005])
    assert ex.push_motors(t, *np.ones((4, 2))) == []
    assert ex.late == {"imu": 0, "motors": 1}
    with pytest.raises(FeatureError, match="unknown stream"):
        StreamingExtractor(CFG, close_early=("gps",))


def _grid(imu: pd.DataFrame, motors: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The streams on exact whole-ns grids (400 Hz and 100 Hz from 0): both share the
    window ends, as a simulated run's do."""
    imu, motors = imu.copy(), motors.copy()
    imu["t"] = np.arange(len(imu)) * 2_500_000 / 1e9
    motors["t"] = np.arange(len(motors)) * 10_000_000 / 1e9
    return imu, motors


def _push_until(ex: StreamingExtractor, df: pd.DataFrame, cols, push, t_hi: float, **kw):
    part = df[df.t < t_hi]
    return push(*(part[c].to_numpy() for c in cols), **kw)


def test_a_grid_sharing_the_window_ends_closes_one_period_early() -> None:
    # the samples one period before 10 s complete [0, 10): the next ones come a period
    # later, at 10 s, outside the half-open window; the row is the batch's, nothing late
    imu, motors = _grid(*synth(30.0, seed=3))
    batch = extract_windows(imu, motors, CFG, window_s=10.0, hop_s=5.0)
    for early, want in (((), []), (("imu", "motors"), [10.0])):
        ex = StreamingExtractor(CFG, 10.0, 5.0, close_early=early)
        rows = _push_until(ex, motors, MOTOR_COLUMNS, ex.push_motors, 10.0)
        rows += _push_until(ex, imu, IMU_COLUMNS, ex.push_imu, 10.0)
        assert [r["t_end"] for r in rows] == want
        assert ex.lead_s("imu") == (pytest.approx(0.0025, rel=1e-8) if early else 0.0)
    both = ("imu", "motors")
    stream = _stream(imu, motors, 5, config=CFG, window_s=10.0, hop_s=5.0, close_early=both)
    pd.testing.assert_frame_equal(stream, batch, check_exact=False, rtol=1e-12, atol=0.0)


def test_an_end_an_ulp_above_a_grid_sample_waits_for_it() -> None:
    # 1.7 s windows (the Husky's): the float end origin + k hop + window can lie an ulp
    # above the sample stamped at the real end, which is then inside the window; the
    # close is decided on whole ns (the next sample's earliest float time), so no sample
    # comes late and every row is the batch's. Fails with a lead of g (1 + slack)
    # (e507038: 3 late samples per stream in 60 s)
    imu, motors = _grid(*synth(60.0, seed=3))
    batch = extract_windows(imu, motors, CFG, window_s=1.7, hop_s=1.7)
    ex = StreamingExtractor(CFG, 1.7, 1.7, close_early=("imu", "motors"))
    ti, tm = imu.t.to_numpy(), motors.t.to_numpy()
    edges = (np.arange(-1, 6101) * 10_000_000 + 8_000_000) / 1e9  # reads every 10 ms
    ii, mm = np.searchsorted(ti, edges), np.searchsorted(tm, edges)
    rows: list = []
    for a in range(len(edges) - 1):
        if mm[a + 1] > mm[a]:
            rows += ex.push_motors(
                *(motors[c].to_numpy()[mm[a] : mm[a + 1]] for c in MOTOR_COLUMNS)
            )
        if ii[a + 1] > ii[a]:
            rows += ex.push_imu(*(imu[c].to_numpy()[ii[a] : ii[a + 1]] for c in IMU_COLUMNS))
    rows += ex.flush()
    assert ex.late == {"imu": 0, "motors": 0}
    got = rows_to_frame(rows)
    assert got.n_imu.tolist() == batch.n_imu.tolist()
    assert got.n_motor.tolist() == batch.n_motor.tolist()
    pd.testing.assert_frame_equal(got, batch, check_exact=False, rtol=1e-12, atol=0.0)


def _slewed_imu() -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """IMU host times = device times + an offset that drops a quarter step at the sample
    due at 10 s (a read with a new latency floor, taken in as StreamLogger slews): that
    sample is stamped 0.625 ms before the end of [0, 10)."""
    imu, motors = _grid(*synth(30.0, seed=4))
    device_ns = np.arange(len(imu), dtype=np.int64) * 2_500_000
    host_ns = device_ns - np.where(device_ns >= 10_000_000_000, 625_000, 0)
    imu["t"] = host_ns / 1e9
    return imu, motors, imu.assign(device_t_ns=device_ns)


def test_slewed_host_times_bound_the_lead_by_the_device_clock() -> None:
    # the slew on the IMU's device clock (a quarter step) bounds its lead to 3/4 of a
    # period: the sample 2.5 ms before 10 s does not close [0, 10), the slewed one (inside)
    # does; no sample is late and the rows are the batch's
    imu, motors, with_clock = _slewed_imu()
    clock = with_clock.device_t_ns.to_numpy() / 1e9
    batch = extract_windows(with_clock, motors, CFG, window_s=10.0, hop_s=5.0)
    ex = StreamingExtractor(CFG, 10.0, 5.0, close_early=("imu",), clock_slew={"imu": 0.25})
    ex.push_motors(*(motors[c].to_numpy() for c in MOTOR_COLUMNS))
    n = int(np.searchsorted(imu.t.to_numpy(), 9.999))
    cols = [imu[c].to_numpy() for c in IMU_COLUMNS]
    assert ex.push_imu(*(c[:n] for c in cols), clock=clock[:n]) == []
    assert ex.lead_s("imu") == pytest.approx(0.75 * 0.0025, rel=1e-8)
    rows = ex.push_imu(*(c[n : n + 1] for c in cols), clock=clock[n : n + 1])
    assert [r["t_end"] for r in rows] == [10.0]  # closed on the slewed sample, inside
    rows += ex.push_imu(*(c[n + 1 :] for c in cols), clock=clock[n + 1 :]) + ex.flush()
    assert ex.late == {"imu": 0, "motors": 0}
    pd.testing.assert_frame_equal(
        rows_to_frame(rows), batch, check_exact=False, rtol=1e-12, atol=0.0
    )


def test_a_sample_under_the_bound_comes_late_counted_and_kept() -> None:
    # judged on its host intervals alone (no clock slew given), the IMU's lead is a full
    # period: [0, 10) closes on the sample 2.5 ms before its end, and the slewed sample
    # stamped inside it comes late: counted, left out of [0, 10) only, every later
    # window's row the batch's
    imu, motors, with_clock = _slewed_imu()
    batch = extract_windows(with_clock, motors, CFG, window_s=10.0, hop_s=5.0)
    ex = StreamingExtractor(CFG, 10.0, 5.0, close_early=("imu",))
    rows = ex.push_motors(*(motors[c].to_numpy() for c in MOTOR_COLUMNS))
    rows += _push_until(ex, imu, IMU_COLUMNS, ex.push_imu, 9.999)
    assert [r["t_end"] for r in rows] == [10.0]
    rest = imu[imu.t >= 9.999]
    rows += ex.push_imu(*(rest[c].to_numpy() for c in IMU_COLUMNS)) + ex.flush()
    assert ex.late == {"imu": 1, "motors": 0}
    got = rows_to_frame(rows)
    assert got.t_end.tolist() == batch.t_end.tolist()
    assert got.n_imu.iloc[0] == batch.n_imu.iloc[0] - 1
    pd.testing.assert_frame_equal(
        got.iloc[1:].reset_index(drop=True),
        batch.iloc[1:].reset_index(drop=True),
        check_exact=False,
        rtol=1e-12,
        atol=0.0,
    )


def test_the_spacing_bound_of_host_times_and_of_a_slewed_clock() -> None:
    from tracksense.features.early_close import SpacingBound

    t = np.arange(10) * 0.0025
    plain, slewed = SpacingBound(), SpacingBound(slew=0.25)
    for b in (plain, slewed):
        assert b.lead_s() == 0.0  # nothing seen: a sample at or after the end closes
        b.add(t[:5], np.diff(t[:5]), t[:5])
        b.add(t[5:], np.diff(t[5:]), np.where(np.arange(5) == 2, np.nan, t[5:]))
    assert plain.lead_s() == pytest.approx(0.0025, rel=1e-8)  # host intervals only
    assert slewed.lead_s() == pytest.approx(0.75 * 0.0025, rel=1e-8)  # the clock, less slew
    # a clock that repeats a time (no spacing to rely on) gives no lead at all
    slewed.add(t[-1:] + 0.0025, np.zeros(0), np.array([t[-1]]))
    assert slewed.lead_s() == 0.0 and plain.min_dt == pytest.approx(0.0025)
