"""Bags and CAN logs made from a tracksense recording by the formats' own libraries.

ROS 2 bags through ``rosbags.rosbag2.Writer`` (MCAP or sqlite3 storage), ROS 1 bags through
``rosbags.rosbag1.Writer``, with the message classes of rosbags' typestores; CAN logs through
python-can's writers. Used by the import tests and ``benchmarks/bench_import.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.drivers.recording.reader import read_raw_can, read_recording

IMU_TOPIC, JOINT_TOPIC, LABEL_TOPIC = "/imu/data", "/joint_states", "/terrain"
ARRAY_TOPIC, STATUS_TOPIC, ODOM_TOPIC = "/motors", "/status", "/odom"
JOINTS = ("left_sprocket_joint", "right_sprocket_joint")
CAN_WRITERS = {
    ".log": "CanutilsLogWriter",
    ".asc": "ASCWriter",
    ".blf": "BLFWriter",
    ".trc": "TRCWriter",
}


def typestore(ros1: bool = False) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def streams(path: Path) -> tuple[Any, Any, list[tuple[int, str]]]:
    """(imu, motors, labels) of a recording: DataFrames with absolute ``t_ns`` columns."""
    rec = read_recording(path)
    imu, motors = rec.imu.copy(), rec.motors.copy()
    for df in (imu, motors):
        df["t_ns"] = np.rint(df["t"].to_numpy() * 1e9).astype(np.int64) + rec.start_ns
    labels = [
        (round(t * 1e9) + rec.start_ns, lab)
        for t, lab in zip(rec.labels["t"], rec.labels["label"], strict=True)
    ]
    return imu, motors, labels


def _stamp(ts: Any, t_ns: int) -> Any:
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def _header(ts: Any, t_ns: int, frame: str, ros1: bool) -> Any:
    Header = ts.types["std_msgs/msg/Header"]
    if ros1:
        return Header(seq=0, stamp=_stamp(ts, t_ns), frame_id=frame)
    return Header(stamp=_stamp(ts, t_ns), frame_id=frame)


def imu_types(ts: Any) -> tuple[Any, Any, Any]:
    """The typestore's Imu, Vector3 and Quaternion message classes."""
    return tuple(
        ts.types[k]
        for k in (
            "sensor_msgs/msg/Imu",
            "geometry_msgs/msg/Vector3",
            "geometry_msgs/msg/Quaternion",
        )
    )


def imu_messages(ts: Any, imu: Any, ros1: bool) -> list[tuple[int, Any]]:
    Imu, V, Q = imu_types(ts)
    cov = np.zeros(9)
    has_q = "qw" in imu
    out = []
    for row in imu.itertuples(index=False):
        q = Q(x=row.qx, y=row.qy, z=row.qz, w=row.qw) if has_q else Q(x=0.0, y=0.0, z=0.0, w=1.0)
        qcov = cov if has_q else np.array([-1.0] + [0.0] * 8)
        msg = Imu(
            header=_header(ts, row.t_ns, "imu_link", ros1),
            orientation=q,
            orientation_covariance=qcov,
            angular_velocity=V(x=row.gx, y=row.gy, z=row.gz),
            angular_velocity_covariance=cov,
            linear_acceleration=V(x=row.ax, y=row.ay, z=row.az),
            linear_acceleration_covariance=cov,
        )
        out.append((int(row.t_ns), msg))
    return out


def joint_messages(ts: Any, motors: Any, ros1: bool) -> list[tuple[int, Any]]:
    """JointState: velocity = sprocket speed [rad/s], effort = current [A]."""
    JointState = ts.types["sensor_msgs/msg/JointState"]
    out = []
    for row in motors.itertuples(index=False):
        msg = JointState(
            header=_header(ts, row.t_ns, "base_link", ros1),
            name=list(JOINTS),
            position=np.zeros(2),
            velocity=np.array([row.sprocket_speed_left, row.sprocket_speed_right]),
            effort=np.array([row.current_left, row.current_right]),
        )
        out.append((int(row.t_ns), msg))
    return out


def label_messages(ts: Any, labels: list[tuple[int, str]]) -> list[tuple[int, Any]]:
    String = ts.types["std_msgs/msg/String"]
    return [(t, String(data=lab)) for t, lab in labels]


def write_ros2_bag(
    out: Path, topics: dict[str, tuple[str, list[tuple[int, Any]]]], ts: Any, *, storage: str
) -> Path:
    """A ROS 2 bag folder; ``topics``: name -> (msgtype, [(t_ns, message)])."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    merged = sorted(
        ((t, name, msg) for name, (_, msgs) in topics.items() for t, msg in msgs),
        key=lambda x: x[0],
    )
    with Writer(out, version=9, storage_plugin=plugin) as w:
        conns = {name: w.add_connection(name, ty, typestore=ts) for name, (ty, _) in topics.items()}
        for t, name, msg in merged:
            w.write(conns[name], t, ts.serialize_cdr(msg, topics[name][0]))
    return out


def write_ros1_bag(
    out: Path, topics: dict[str, tuple[str, list[tuple[int, Any]]]], ts: Any
) -> Path:
    from rosbags.rosbag1 import Writer

    merged = sorted(
        ((t, name, msg) for name, (_, msgs) in topics.items() for t, msg in msgs),
        key=lambda x: x[0],
    )
    with Writer(out) as w:
        conns = {name: w.add_connection(name, ty, typestore=ts) for name, (ty, _) in topics.items()}
        for t, name, msg in merged:
            w.write(conns[name], t, ts.serialize_ros1(msg, topics[name][0]))
    return out


def bag_from_recording(rec: Path, out: Path, *, kind: str = "mcap", imu_only: bool = False) -> Path:
    """A bag of a recording's IMU, motors (JointState) and labels: kind mcap, sqlite3, ros1."""
    ros1 = kind == "ros1"
    ts = typestore(ros1)
    imu, motors, labels = streams(rec)
    topics = {IMU_TOPIC: ("sensor_msgs/msg/Imu", imu_messages(ts, imu, ros1))}
    if not imu_only:
        topics[JOINT_TOPIC] = ("sensor_msgs/msg/JointState", joint_messages(ts, motors, ros1))
        topics[LABEL_TOPIC] = ("std_msgs/msg/String", label_messages(ts, labels))
    if ros1:
        return write_ros1_bag(out, topics, ts)
    return write_ros2_bag(out, topics, ts, storage=kind)


def can_messages(frames: Any, channel: str = "can0") -> list[Any]:
    """``frames`` (a CanFrameBlock) as python-can messages on ``channel``."""
    import can

    return [
        can.Message(
            timestamp=f.t_ns / 1e9,
            arbitration_id=f.arbitration_id,
            is_extended_id=f.is_extended,
            data=f.data,
            channel=channel,
        )
        for f in frames.frames()
    ]


def write_can_log(out: Path, frames: Any, extra: Sequence[Any] = ()) -> Path:
    """``frames`` (a CanFrameBlock) and ``extra`` python-can messages, in time order, written
    by python-can's writer for ``out``'s suffix."""
    import can

    msgs = can_messages(frames)
    with getattr(can, CAN_WRITERS[out.suffix])(str(out)) as w:
        for m in sorted([*msgs, *extra], key=lambda m: m.timestamp):
            w.on_message_received(m)
    return out


def can_log_from_recording(rec: Path, out: Path) -> Path:
    """The recording's raw CAN frames written by python-can's writer for ``out``'s suffix."""
    return write_can_log(out, read_raw_can(rec))
