"""StreamingExtractor.push_columns (one (columns, samples) block) and look_ahead=False: the
same rows as push_imu / push_motors with the look-ahead, in small pushes and in large ones."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tests.features.test_windows import CFG, synth
from tracksense.errors import FeatureError
from tracksense.features.held_blocks import HeldBlocks
from tracksense.features.table import rows_to_frame
from tracksense.features.windows import (
    IMU_COLUMNS,
    MOTOR_COLUMNS,
    StreamingExtractor,
    extract_windows,
)


def _data(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    imu, motors = synth(45.0, seed=seed)
    # damage: a NaN time, a repeated stretch (the clock jumping back), a duplicate sample
    imu.loc[700, "t"] = np.nan
    imu = pd.concat([imu.iloc[:6000], imu.iloc[5200:6400], imu.iloc[6000:]], ignore_index=True)
    motors = pd.concat([motors.iloc[:900], motors.iloc[899:]], ignore_index=True)
    # a device clock (a few samples without one) a little slower than the host times
    clock = imu["t"].to_numpy() * (1 - 2e-5) + 3.0
    clock[::97] = np.nan
    return imu.to_numpy().T, motors.to_numpy().T, clock


def _run(seed: int, *, columns: bool, look_ahead: bool, most: int) -> pd.DataFrame:
    """Both streams pushed in random turns of 1..most samples; with ``columns``, blocks of
    push_columns: fresh arrays, or filled in column_block's (some reserved before the other
    stream's push, which may close windows and so change the samples held)."""
    imu, mot, clock = _data(seed)
    rng = np.random.default_rng(seed)
    ex = StreamingExtractor(CFG, 10.0, 3.0, look_ahead=look_ahead)
    data = {"imu": imu, "motors": mot}
    pos = dict.fromkeys(data, 0)
    rows: list[dict] = []
    reserved: dict[str, tuple[np.ndarray, int]] = {}  # a block and its size
    while any(pos[s] < data[s].shape[1] for s in data):
        s = str(rng.choice([k for k in data if pos[k] < data[k].shape[1]]))
        block, n = reserved.pop(s, (None, int(rng.integers(1, most))))
        sl = slice(pos[s], min(pos[s] + n, data[s].shape[1]))
        ck = clock[sl] if s == "imu" else None
        if columns:
            n = sl.stop - sl.start
            way = int(rng.integers(3))
            other = "imu" if s == "motors" else "motors"
            if way == 2 and other not in reserved and pos[other] < data[other].shape[1]:
                # reserved before this push (which may close windows, changing what is held)
                m = min(int(rng.integers(1, most)), data[other].shape[1] - pos[other])
                reserved[other] = (ex.column_block(other, m), m)
            if block is None or block.shape[1] != n:
                block = ex.column_block(s, n) if way else np.empty((data[s].shape[0], n))
            block[...] = data[s][:, sl]
            rows += ex.push_columns(s, block, ck)
        elif s == "imu":
            rows += ex.push_imu(*data[s][:, sl], clock=ck)
        else:
            rows += ex.push_motors(*data[s][:, sl])
        pos[s] = sl.stop
    rows += ex.flush()
    assert sum(ex.late.values()) > 0  # the damage (a NaN, repeats) went through the rule
    return rows_to_frame(rows)


@pytest.mark.parametrize("seed", [0, 1])
def test_push_columns_without_look_ahead_gives_the_same_rows(seed: int) -> None:
    ref = _run(seed, columns=False, look_ahead=True, most=60)  # live-sized pushes
    assert len(ref) >= 10 and ref.valid.sum() >= 5
    for columns, look_ahead, most in ((True, True, 60), (True, False, 60), (True, False, 4000)):
        got = _run(seed, columns=columns, look_ahead=look_ahead, most=most)
        pd.testing.assert_frame_equal(got, ref, check_exact=True)


def test_push_columns_equals_batch() -> None:
    imu, mot, _ = _data(2)
    ex = StreamingExtractor(CFG, 10.0, 3.0, look_ahead=False)
    rows = ex.push_columns("motors", mot) + ex.push_columns("imu", imu) + ex.flush()
    batch = extract_windows(
        pd.DataFrame(dict(zip(IMU_COLUMNS, imu, strict=True))),
        pd.DataFrame(dict(zip(MOTOR_COLUMNS, mot, strict=True))),
        CFG,
        window_s=10.0,
        hop_s=3.0,
    )
    pd.testing.assert_frame_equal(rows_to_frame(rows), batch, check_exact=True)


@pytest.mark.parametrize(
    ("stream", "block", "clock", "match"),
    [
        ("gps", np.zeros((5, 3)), None, "unknown stream 'gps'"),
        ("motors", np.zeros((4, 3)), None, r"motors block must be \(t, current_left"),
        ("imu", np.zeros(7), None, r"imu block must be .* got \(7,\)"),
        ("imu", np.zeros((7, 3)), np.zeros(2), "with 2 clock times"),
    ],
)
def test_a_malformed_block_raises_one_line(
    stream: str, block: np.ndarray, clock: np.ndarray | None, match: str
) -> None:
    ex = StreamingExtractor(CFG, 10.0, 5.0)
    with pytest.raises(FeatureError, match=match) as err:
        ex.push_columns(stream, block, clock)
    assert "\n" not in str(err.value)


def test_a_block_reserved_before_windows_close_is_still_joined_right() -> None:
    """column_block for the IMU, then a motor push that closes windows, or an IMU push
    through push_imu (the samples held change): the IMU block pushed after is added to what
    is held now."""
    imu, mot, clock = _data(3)
    cut_i, cut_m = (int(np.searchsorted(x[0], 12.0)) for x in (imu, mot))
    runs = []
    for reserve in (False, True):
        ex = StreamingExtractor(CFG, 10.0, 3.0, look_ahead=False)
        rows = ex.push_columns("imu", imu[:, :cut_i], clock[:cut_i])
        rows += ex.push_columns("motors", mot[:, : cut_m // 2])
        block = ex.column_block("imu", 400) if reserve else np.empty((imu.shape[0], 400))
        closed = ex.push_columns("motors", mot[:, cut_m // 2 :])
        assert closed  # windows closed between the reservation and its push
        block[...] = imu[:, cut_i : cut_i + 400]
        rows += closed + ex.push_columns("imu", block, clock[cut_i : cut_i + 400])
        # and one reserved before a push of its own stream by the other entry point
        block = ex.column_block("imu", 400) if reserve else np.empty((imu.shape[0], 400))
        a, b = cut_i + 400, cut_i + 800
        rows += ex.push_imu(*imu[:, a:b], clock=clock[a:b])
        block[...] = imu[:, b : b + 400]
        rows += ex.push_columns("imu", block, clock[b : b + 400])
        rows += ex.push_columns("imu", imu[:, b + 400 :], clock[b + 400 :])
        runs.append(rows_to_frame(rows + ex.flush()))
    assert len(runs[0]) >= 10
    pd.testing.assert_frame_equal(runs[1], runs[0], check_exact=True)


def test_held_blocks_join_a_reserved_block_only_while_what_is_held_is_unchanged() -> None:
    held = HeldBlocks(2)
    held.add(np.arange(6.0).reshape(2, 3))
    held.add(np.arange(6.0, 10.0).reshape(2, 2))
    tail = held.reserve(2)
    tail[...] = [[10.0, 11.0], [12.0, 13.0]]
    whole = held.claim(tail)
    assert whole is not None
    assert whole.tolist() == [[0, 1, 2, 6, 7, 10, 11], [3, 4, 5, 8, 9, 12, 13]]
    held.add(tail, whole)
    assert held.merged() is whole and held.claim(tail) is None  # one claim a reservation
    stale = held.reserve(1)
    held.keep(whole[:, 5:])  # windows closed: the samples held changed
    assert held.claim(stale) is None
    other = held.reserve(1)
    assert held.claim(np.zeros((2, 1))) is None and held.claim(other) is None
