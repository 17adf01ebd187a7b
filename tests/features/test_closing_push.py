"""What keeps a live loop's closing push cheap changes no value: held samples copied into
the room after them (earlier views intact), Welch segments summed ahead, the median by a
sort, and a live-like feed (small pushes, early close on both streams, the IMU's clock
slew) giving the rows of the whole recording pushed at once, to the bit."""

from __future__ import annotations

import numpy as np


def test_held_blocks_fill_their_room_without_touching_what_was_handed_out() -> None:
    from tracksense.features.held_blocks import HeldBlocks

    rng = np.random.default_rng(3)
    parts = [rng.normal(size=(3, n)) for n in (5, 7, 2000, 4, 9)]
    held = HeldBlocks(3)
    held.add(parts[0])
    held.add(parts[1])
    first = held.merged()  # joined into a buffer with room after it
    snapshot = first.copy()
    held.add(parts[2])  # into the room (or a new buffer): `first` is not written
    held.add(parts[3])
    np.testing.assert_array_equal(first, snapshot)
    np.testing.assert_array_equal(held.merged(), np.concatenate(parts[:4], axis=1))
    held.keep_from(10)
    held.make_room(4096)  # a new buffer: the same samples
    held.add(parts[4])
    np.testing.assert_array_equal(held.merged(), np.concatenate(parts, axis=1)[:, 10:])
    assert len(held.blocks) == 1


def test_segments_summed_ahead_give_the_window_s_welch_to_the_bit() -> None:
    from tracksense.features.welch import SegmentSpectra, welch_psd_windows

    x = np.random.default_rng(4).normal(size=(6, 4000))
    t = np.arange(x.shape[1]) / 400.0 + 12.5
    alone = welch_psd_windows(x, np.array([0]), length=4000, fs=1.0, nperseg=800)[1]
    memo = SegmentSpectra()
    first = 400 * np.arange(8)  # all but the last of the window's 9 segments
    memo.powers(x[:, :3600], t[:3600], first, 800, "hann")
    memo.sum_ahead(t[:3600], first, 800, "hann")
    got = welch_psd_windows(x, np.array([0]), length=4000, fs=1.0, nperseg=800, t=t, spectra=memo)
    np.testing.assert_array_equal(got[1], alone)


def test_median_of_a_clock_s_few_distinct_intervals_equals_numpy_s() -> None:
    from tracksense.features.rates import median

    rng = np.random.default_rng(5)
    for n in (3999, 4000, 1):
        dt = 0.0025 + 1e-9 * rng.integers(-2, 3, n)
        assert median(dt) == np.median(dt)


def test_live_like_feed_with_early_close_equals_the_whole_recording_to_the_bit() -> None:
    from tracksense.config import load_vehicle_config
    from tracksense.features.window_features import IMU_COLUMNS, MOTOR_COLUMNS
    from tracksense.features.windows import StreamingExtractor

    config = load_vehicle_config()
    rng = np.random.default_rng(6)
    ti = np.arange(1, 16001) * 0.0025  # 40 s at 400 Hz
    imu = {"t": ti, **{c: rng.normal(0.0, 0.3, ti.size) for c in IMU_COLUMNS[1:]}}
    imu["az"] += 9.81
    imu["gz"] += np.where((ti // 7.0) % 2 == 1, 0.6, 0.0)  # turns every other 7 s
    tm = np.arange(1, 4001) * 0.01 + 0.0004
    motors = {"t": tm, **{c: 0.7 + rng.normal(0.0, 0.01, tm.size) for c in MOTOR_COLUMNS[3:]}}
    motors["current_left"] = 20.0 + rng.normal(0.0, 1.0, tm.size)
    motors["current_right"] = 21.0 + rng.normal(0.0, 1.0, tm.size)

    def quiet() -> StreamingExtractor:
        return StreamingExtractor(
            config, 10.0, 5.0, on_warning=lambda _l: None, close_early=("imu", "motors"),
            clock_slew={"imu": 0.25},
        )  # fmt: skip

    whole = quiet()
    rows = whole.push_imu(*(imu[c] for c in IMU_COLUMNS))
    rows += whole.push_motors(*(motors[c] for c in MOTOR_COLUMNS)) + whole.flush()
    live = quiet()
    got = []
    edges = np.arange(0.0, 40.1, 0.02)  # 20 ms pushes, in time order
    ii, mi = np.searchsorted(ti, edges), np.searchsorted(tm, edges)
    for k in range(edges.size - 1):
        got += live.push_imu(*(imu[c][ii[k] : ii[k + 1]] for c in IMU_COLUMNS))
        got += live.push_motors(*(motors[c][mi[k] : mi[k + 1]] for c in MOTOR_COLUMNS))
    got += live.flush()
    assert len(got) == len(rows) >= 6 and sum(r["valid"] for r in rows) >= 6
    assert any(r["maneuver"] == "turning" for r in rows)
    for a, b in zip(rows, got, strict=True):
        assert a.keys() == b.keys()
        for k, v in a.items():
            assert v == b[k] or (isinstance(v, float) and np.isnan(v) and np.isnan(b[k])), k
