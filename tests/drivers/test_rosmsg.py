"""Column-wise decoding (drivers.recording.rosmsg) equals rosbags' own per-message decoding."""

from __future__ import annotations

import numpy as np
import pytest

from tracksense.drivers.recording.rosmsg import MIN_FAST, ColumnDecoder, get_path, parse_path

N = 3 * MIN_FAST


def _store(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _joint_states(ts, ros1: bool, rng) -> list:
    """JointStates of three layouts: two joint orders, and a frame_id of another length."""
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    J = ts.types["sensor_msgs/msg/JointState"]
    out = []
    for i in range(N):
        names = ["left", "right"] if i % 3 else ["right", "left"]
        frame = "base" if i % 5 else "base_link"
        stamp = T(sec=1_700_000_000 + i, nanosec=int(rng.integers(0, 10**9)))
        header = H(seq=i, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp, frame_id=frame)
        out.append(
            J(
                header=header,
                name=names,
                position=rng.normal(size=2),
                velocity=rng.normal(size=2),
                effort=np.array([np.nan, rng.normal()]) if i == 7 else rng.normal(size=2),
            )
        )
    return out


def _resolve(msg) -> dict:
    names = list(msg.name)
    return {
        "sec": ("header", "stamp", "sec"),
        "nsec": ("header", "stamp", "nanosec"),
        "v_left": ("velocity", names.index("left")),
        "e_right": ("effort", names.index("right")),
        "e_left": ("effort", names.index("left")),
    }


@pytest.mark.parametrize("ros1", [False, True])
def test_column_wise_equals_per_message(ros1: bool) -> None:
    ts = _store(ros1)
    typ = "sensor_msgs/msg/JointState"
    msgs = _joint_states(ts, ros1, np.random.default_rng(1))
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    raws = [bytes(ser(m, typ)) for m in msgs]
    dec = ColumnDecoder(ts, typ, ros1=ros1, resolve=_resolve)
    cols = dec.decode(raws)
    # two joint orders of one length (two layouts, each found through rosbags) column-wise;
    # the longer frame_id only when its length group reaches MIN_FAST (not in ROS 1)
    assert dec.fast + dec.slow == N and dec.fast >= N - (N + 4) // 5
    for name in ("v_left", "e_right", "e_left", "sec", "nsec"):
        expected = np.array([float(get_path(m, _resolve(m)[name])) for m in msgs])
        np.testing.assert_array_equal(cols[name].astype(float), expected)  # NaN at the same place


def test_few_messages_and_foreign_bytes_go_through_rosbags() -> None:
    ts = _store(False)
    typ = "sensor_msgs/msg/JointState"
    msgs = _joint_states(ts, False, np.random.default_rng(2))
    raws = [bytes(ts.serialize_cdr(m, typ)) for m in msgs]
    # big-endian CDR of the same messages: rosbags reads it, the column path does not try
    raws_be = [bytes(ts.serialize_cdr(m, typ, little_endian=False)) for m in msgs]
    dec = ColumnDecoder(ts, typ, ros1=False, resolve=_resolve)
    few = dec.decode(raws[: MIN_FAST - 1])
    assert dec.slow == MIN_FAST - 1 and dec.fast == 0
    be = dec.decode(raws_be)
    assert dec.slow == MIN_FAST - 1 + N
    np.testing.assert_array_equal(be["v_left"][: MIN_FAST - 1], few["v_left"])


def test_parse_path() -> None:
    assert parse_path("twist.twist.linear.x") == ("twist", "twist", "linear", "x")
    assert parse_path("data[3]") == ("data", 3)
    assert parse_path("a[1][2].b") == ("a", 1, 2, "b")
    for bad in ("", "a..b", "a[x]", "[1]"):
        with pytest.raises(ValueError, match="bad field path"):
            parse_path(bad)
