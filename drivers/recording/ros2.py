"""ROS 2 bags stored as one MCAP file, read in place by ``read_recording`` and ``extract``.

A thin case of :mod:`tracksense.drivers.recording.bags` (rosbags): the same topic map
(``[ros]``, or the old ``[ros2]`` keys), the same message types, returned as the DataFrames
``read_recording`` builds a :class:`~tracksense.drivers.recording.reader.Recording` from.
``tracksense import`` turns any bag (MCAP, sqlite3, folders, ROS 1) into a recording.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.drivers.recording import topics

if TYPE_CHECKING:
    from tracksense.config import VehicleConfig

__all__ = ["DEFAULT_MOTOR_FIELDS", "has_ros2_channels", "is_ros2_bag", "read_ros2_bag"]

DEFAULT_MOTOR_FIELDS = "current_left,current_right,speed_left,speed_right"
IMU_COLUMNS = ("ax", "ay", "az", "gx", "gy", "gz")


def is_ros2_bag(path: str | Path) -> bool:
    """True when an MCAP file has ROS 2 channels (``ros2msg`` schema, CDR messages)."""
    from tracksense.drivers.recording.chunks import ChunkWalk
    from tracksense.errors import RecordingError

    try:
        # the summary alone answers this, read compactly (no object per chunk index)
        info = ChunkWalk(path).read_summary()
    except RecordingError:  # not MCAP, empty, unreadable: simply not a ROS 2 bag
        return False
    return has_ros2_channels(info.schemas, info.channels)


def has_ros2_channels(schemas: dict[int, Any], channels: dict[int, Any]) -> bool:
    """Whether any channel carries CDR messages of a ``ros2msg`` schema (mcap records)."""
    return any(
        ch.message_encoding == topics.MESSAGE_ENCODING_CDR
        and ch.schema_id in schemas
        and schemas[ch.schema_id].encoding == topics.SCHEMA_ENCODING_ROS2
        for ch in channels.values()
    )


def read_ros2_bag(path: str | Path, *, config: VehicleConfig | None = None) -> dict[str, Any]:
    """Read the IMU, motor and label topics of a ROS 2 bag (MCAP) into DataFrames.

    Returns
    -------
    dict
        ``imu`` (t, ax, ay, az, gx, gy, gz; s, m/s^2, rad/s), ``motors`` (t, current_left,
        current_right, speed_left, speed_right; s, A, m/s track speeds), ``labels`` (t, label),
        ``metadata`` (str -> str), ``start_ns`` (int), ``counts`` (topic -> messages): ``t``
        is seconds from ``start_ns``, the earliest IMU/motor time.

    Raises
    ------
    RecordingError
        As :func:`tracksense.drivers.recording.bags.read_bag`.
    """
    import pandas as pd

    from tracksense.drivers.recording.bags import read_bag

    got = read_bag(path, config=config)
    run = got.run
    imu, motors = run.imu, run.motors
    assert imu is not None and motors is not None
    start_ns = run.start_ns()
    if start_ns is None:
        start_ns = run.labels[0][0] if run.labels else 0
    imu_df = pd.DataFrame({"t": (imu.t_ns - start_ns) / 1e9})
    for i, col in enumerate(IMU_COLUMNS):
        imu_df[col] = (imu.acc if i < 3 else imu.gyro)[:, i % 3]
    motor_df = pd.DataFrame(
        {
            "t": (motors.t_ns - start_ns) / 1e9,
            "current_left": motors.current_left,
            "current_right": motors.current_right,
            "speed_left": motors.track_speed_left,
            "speed_right": motors.track_speed_right,
        }
    )
    label_df = pd.DataFrame(
        {
            "t": np.array([(t - start_ns) / 1e9 for t, _, _ in run.labels], dtype=np.float64),
            "label": pd.Series([lab for _, lab, _ in run.labels], dtype=object),
        }
    )
    metadata = {**run.metadata, topics.META_SOURCE: "ros2_bag"}
    metadata.update({f"ros2_topic_{role}": topic for role, topic in got.roles.items()})
    if got.missing:
        metadata["ros2_missing_topics"] = ",".join(got.missing)
    return {
        "imu": imu_df,
        "motors": motor_df,
        "labels": label_df,
        "metadata": metadata,
        "start_ns": start_ns,
        "counts": got.counts,
    }
