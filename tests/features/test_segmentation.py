"""Manoeuvre labels from track speeds and yaw rate."""

from __future__ import annotations

import numpy as np

from tracksense.config import SegmentationConfig
from tracksense.features.segmentation import (
    MANEUVERS,
    UNKNOWN,
    majority,
    resample_onto,
    segment,
)

CFG = SegmentationConfig(min_segment_s=1.0)
FS = 100.0


def _run() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[tuple[float, str]]]:
    """5 s each: stopped, accelerating (0 -> 1.5 m/s), straight, turning in place."""
    t = np.arange(0.0, 20.0, 1 / FS)
    v = np.where(t < 5, 0.0, np.where(t < 10, 0.3 * (t - 5), 1.5))
    v = np.where(t >= 15, 0.0, v)
    w = np.where(t >= 15, 0.8, 0.0)
    dv = w * 1.2
    truth = [(2.5, "stopped"), (7.5, "accelerating"), (12.5, "straight"), (17.5, "turning")]
    return t, v - dv / 2, v + dv / 2, w, truth


def test_labels_match_the_manoeuvres() -> None:
    t, vl, vr, w, truth = _run()
    labels = segment(t, vl, vr, w, config=CFG)
    for when, name in truth:
        # Away from the transitions (smoothing) every sample is right.
        near = np.abs(t - when) < 2.0
        assert (labels[near] == name).all(), name
    codes = segment(t, vl, vr, w, config=CFG, as_codes=True)
    assert np.array_equal(np.array((*MANEUVERS, UNKNOWN), dtype=object)[codes], labels)


def test_short_blips_are_merged() -> None:
    t, vl, vr, w, _ = _run()
    w = w.copy()
    w[(t > 12.0) & (t < 12.3)] = 1.0  # a 0.3 s yaw spike on the straight part
    labels = segment(t, vl, vr, w, config=CFG)
    assert (labels[(t > 11.5) & (t < 13.5)] == "straight").all()


def test_nan_samples_are_unknown_and_empty_is_fine() -> None:
    t, vl, vr, w, _ = _run()
    vl = vl.copy()
    vl[100] = np.nan
    labels = segment(t, vl, vr, w, config=CFG)
    assert labels[100] == UNKNOWN and labels[99] != UNKNOWN
    empty = segment(np.empty(0), np.empty(0), np.empty(0), np.empty(0), config=CFG)
    assert empty.size == 0
    assert majority(np.array([-1, -1])) == UNKNOWN
    assert majority(np.array([2, 2, 1, -1])) == "turning"


def test_resample_onto() -> None:
    t = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(resample_onto([0.5, 1.5, 3.0], t, [0.0, 2.0, 4.0]), [1, 3, 4])
    assert np.isnan(resample_onto([0.5], np.empty(0), np.empty(0))).all()


def _pivot(fs: float = 6.5, duration: float = 10.0) -> tuple[np.ndarray, ...]:
    """A pivot in snow: sides counter-rotating at 0.15 m/s, the yaw rate kept at 0.04 rad/s
    (below the turn threshold) by slip, then a true stop."""
    t = np.arange(0.0, 2 * duration, 1 / fs)
    pivot = t < duration
    vl = np.where(pivot, -0.15, 0.0)
    vr = np.where(pivot, 0.15, 0.0)
    w = np.where(pivot, 0.04, 0.0)
    return t, vl, vr, w, pivot


def test_a_pivot_with_a_small_yaw_rate_is_a_turn_and_a_true_stop_is_stopped() -> None:
    # Husky thresholds: stop below 0.03 m/s on each side, turns from 0.15 rad/s.
    cfg = SegmentationConfig(stop_speed_m_s=0.03, min_segment_s=1.7)
    t, vl, vr, w, pivot = _pivot()
    assert (np.abs(w) < cfg.turn_rate_rad_s).all() and (np.abs(0.5 * (vl + vr)) == 0).all()
    labels = segment(t, vl, vr, w, config=cfg)
    away = np.abs(t - 10.0) > 1.0  # clear of the smoothed transition
    assert (labels[pivot & away] == "turning").all()
    assert (labels[~pivot & away] == "stopped").all()
    # Sides still within the stop speed (noise of opposite signs) remain a stop.
    quiet = segment(t, np.full(t.size, -0.01), np.full(t.size, 0.01), w * 0, config=cfg)
    assert (quiet == "stopped").all()
    # One side still, the other moving: not a stop (the mean speed alone said stopped).
    one = segment(t, np.zeros(t.size), np.full(t.size, 0.05), w * 0, config=cfg)
    assert not (one == "stopped").any()


def test_a_pivot_window_keeps_its_motor_currents() -> None:
    import dataclasses

    import pandas as pd

    from tracksense.config import SensorsConfig, load_vehicle_config
    from tracksense.features.windows import IMU_COLUMNS, MOTOR_COLUMNS, extract_windows

    cfg = load_vehicle_config("husky")
    cfg = dataclasses.replace(cfg, sensors=SensorsConfig(imu_rate_hz=100.0, motor_rate_hz=6.5))
    rng = np.random.default_rng(0)
    tm, vl, vr, w, pivot = _pivot(duration=10.2)
    il = np.where(pivot, -6.0, 0.0) + rng.normal(0.0, 0.3, tm.size)  # left side backwards
    ir = np.where(pivot, 6.0, 0.0) + rng.normal(0.0, 0.3, tm.size)
    motors = pd.DataFrame(dict(zip(MOTOR_COLUMNS, (tm, il, ir, vl, vr), strict=True)))
    ti = np.arange(0.0, tm[-1], 0.01)
    noise = rng.normal(0.0, 0.02, (6, ti.size))
    noise[2] += 9.80665
    noise[5] += np.interp(ti, tm, w)
    imu = pd.DataFrame(dict(zip(IMU_COLUMNS, (ti, *noise), strict=True)))
    df = extract_windows(imu, motors, cfg, window_s=5.0, hop_s=5.0)
    assert len(df) == 4, df.t_start.tolist()
    piv, stop = df[df.t_start == 0.0].iloc[0], df[df.t_start == 15.0].iloc[0]
    assert piv.valid and piv.maneuver == "turning"
    assert abs(piv.current_mean - 6.0) < 0.5
    assert "currents:stopped" not in piv.nan_reasons
    assert stop.valid and stop.maneuver == "stopped" and np.isnan(stop.current_mean)
    assert "currents:stopped" in stop.nan_reasons


def test_without_the_imu_a_pivot_window_still_counts_as_moving() -> None:
    """No yaw rate to segment with (the IMU's samples NaN there): the motors alone decide,
    by the same rule: stopped only with both sides still, not by the ~0 mean speed."""
    import dataclasses

    import pandas as pd

    from tracksense.config import SensorsConfig, load_vehicle_config
    from tracksense.features.windows import IMU_COLUMNS, MOTOR_COLUMNS, extract_windows

    cfg = load_vehicle_config("husky")
    cfg = dataclasses.replace(cfg, sensors=SensorsConfig(imu_rate_hz=100.0, motor_rate_hz=6.5))
    rng = np.random.default_rng(1)
    tm, vl, vr, _w, pivot = _pivot(duration=10.2)
    il = np.where(pivot, -6.0, 0.0) + rng.normal(0.0, 0.3, tm.size)
    ir = np.where(pivot, 6.0, 0.0) + rng.normal(0.0, 0.3, tm.size)
    motors = pd.DataFrame(dict(zip(MOTOR_COLUMNS, (tm, il, ir, vl, vr), strict=True)))
    ti = np.arange(0.0, tm[-1], 0.01)
    noise = rng.normal(0.0, 0.02, (6, ti.size))
    noise[2] += 9.80665
    noise[:, ti < 5.0] = np.nan  # the pivot window's IMU unusable
    imu = pd.DataFrame(dict(zip(IMU_COLUMNS, (ti, *noise), strict=True)))
    df = extract_windows(imu, motors, cfg, window_s=5.0, hop_s=5.0)
    piv, stop = df[df.t_start == 0.0].iloc[0], df[df.t_start == 15.0].iloc[0]
    assert "imu_invalid" in piv.nan_reasons and "currents:stopped" not in piv.nan_reasons
    assert abs(piv.current_mean - 6.0) < 0.5
    assert np.isnan(stop.current_mean) and "currents:stopped" in stop.nan_reasons
