"""Reading ROS 2 bags stored as MCAP (``ros2msg`` schemas, CDR messages).

Which topic plays which role comes from the vehicle config's ``[ros2]`` table:

- ``imu``: a ``sensor_msgs/msg/Imu`` topic. ``t`` is the header stamp; the orientation
  quaternion is ignored (the pipeline uses accelerations and angular rates only).
- ``motors``: a ``std_msgs/msg/Float32MultiArray`` topic whose ``data`` holds, by default,
  ``[current_left, current_right, speed_left, speed_right]`` (A, A, track speeds in m/s).
  ``motors_fields`` (comma-separated) reorders or renames them; a field ``_`` is skipped.
  ``motors_speed_unit = "rad/s"`` says the speeds are sprocket speeds, converted to track
  speeds with the config's sprocket radius. The message has no header: ``t`` is the log time.
- ``label`` (optional): a ``std_msgs/msg/String`` topic of terrain labels (log time).

Without a config (or a ``[ros2]`` table), each role goes to the single topic of its message
type, if there is exactly one.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.errors import RecordingError

if TYPE_CHECKING:
    from mcap.reader import McapReader

    from tracksense.config import VehicleConfig

__all__ = [
    "DEFAULT_MOTOR_FIELDS",
    "ROLE_TYPES",
    "is_ros2_bag",
    "read_ros2_bag",
]

ROLE_IMU = "imu"
ROLE_MOTORS = "motors"
ROLE_LABEL = "label"
KEY_MOTOR_FIELDS = "motors_fields"
KEY_SPEED_UNIT = "motors_speed_unit"
SKIP_FIELD = "_"

IMU_TYPE = "sensor_msgs/msg/Imu"
MOTORS_TYPE = "std_msgs/msg/Float32MultiArray"
LABEL_TYPE = "std_msgs/msg/String"
ROLE_TYPES = {ROLE_IMU: IMU_TYPE, ROLE_MOTORS: MOTORS_TYPE, ROLE_LABEL: LABEL_TYPE}
REQUIRED_ROLES = (ROLE_IMU, ROLE_MOTORS)

IMU_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz")
MOTOR_VALUES = ("current_left", "current_right", "speed_left", "speed_right")
MOTOR_COLUMNS = ("t", *MOTOR_VALUES)
DEFAULT_MOTOR_FIELDS = ",".join(MOTOR_VALUES)
SPEED_UNITS = ("m/s", "rad/s")
METADATA_SOURCE = "ros2_bag"


def _make_reader(stream: Any) -> McapReader:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    return make_reader(stream, decoder_factories=[DecoderFactory()])


def is_ros2_bag(path: str | Path) -> bool:
    """True when an MCAP file has ROS 2 channels (``ros2msg`` schema, CDR messages)."""
    from mcap.reader import make_reader

    try:
        # the summary alone answers this: no CDR decoder, no message read
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # not MCAP, truncated, unreadable: simply not a ROS 2 bag
        return False
    if summary is None:
        return False
    return any(
        ch.message_encoding == topics.MESSAGE_ENCODING_CDR
        and ch.schema_id in summary.schemas
        and summary.schemas[ch.schema_id].encoding == topics.SCHEMA_ENCODING_ROS2
        for ch in summary.channels.values()
    )


def _topic_counts(summary: Any) -> dict[str, int]:
    """topic -> number of messages, from the summary's statistics (empty without them)."""
    stats = summary.statistics
    if stats is None:
        return {}
    out: dict[str, int] = {}
    for cid, n in stats.channel_message_counts.items():
        ch = summary.channels.get(cid)
        if ch is not None:
            out[ch.topic] = out.get(ch.topic, 0) + int(n)
    return out


def _topic_types(summary: Any) -> dict[str, str]:
    """topic -> message type name of every channel in the bag."""
    out = {}
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = schema.name if schema is not None else ""
    return out


def _topic_map(
    types: dict[str, str], config: VehicleConfig | None, path: str | Path
) -> dict[str, str]:
    """role -> topic, from ``config.ros2`` or by message type."""
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"
    configured = dict(config.ros2) if config is not None else {}
    roles: dict[str, str] = {}
    for role, msg_type in ROLE_TYPES.items():
        topic = configured.get(role)
        if topic is None and not configured:
            candidates = [t for t, ty in types.items() if ty == msg_type]
            if len(candidates) == 1:
                topic = candidates[0]
            elif role in REQUIRED_ROLES:
                what = "no" if not candidates else "more than one"
                raise RecordingError(
                    f"{path}: {what} {msg_type} topic for role {role!r} and no [ros2] topic "
                    f"map in the vehicle config; topics in the bag: {listing}"
                )
        if topic is None:
            if role in REQUIRED_ROLES:
                raise RecordingError(
                    f"{path}: vehicle config [ros2] has no {role!r} topic; "
                    f"topics in the bag: {listing}"
                )
            continue
        if topic not in types:
            if role not in REQUIRED_ROLES:
                continue  # optional role absent: no labels (read_ros2_bag notes it)
            raise RecordingError(
                f"{path}: topic {topic!r} (role {role!r}) not in the bag; topics: {listing}"
            )
        if types[topic] != msg_type:
            raise RecordingError(
                f"{path}: topic {topic!r} (role {role!r}) is {types[topic]}, expected {msg_type}"
            )
        roles[role] = topic
    return roles


def _motor_fields(config: VehicleConfig | None) -> tuple[list[str], str]:
    ros2 = config.ros2 if config is not None else {}
    fields = [f.strip() for f in ros2.get(KEY_MOTOR_FIELDS, DEFAULT_MOTOR_FIELDS).split(",")]
    unknown = [f for f in fields if f not in (*MOTOR_VALUES, SKIP_FIELD)]
    missing = [f for f in MOTOR_VALUES if f not in fields]
    if unknown or missing or len(set(fields) - {SKIP_FIELD}) != len(MOTOR_VALUES):
        raise RecordingError(
            f"ros2.{KEY_MOTOR_FIELDS} = {ros2.get(KEY_MOTOR_FIELDS)!r}: must name each of "
            f"{', '.join(MOTOR_VALUES)} once ('{SKIP_FIELD}' skips a value)"
        )
    unit = ros2.get(KEY_SPEED_UNIT, SPEED_UNITS[0])
    if unit not in SPEED_UNITS:
        raise RecordingError(
            f"ros2.{KEY_SPEED_UNIT} = {unit!r}: must be one of {', '.join(SPEED_UNITS)}"
        )
    return fields, unit


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _collect(
    decoded: Iterable[Any], roles: dict[str, str], n_fields: int, path: str | Path
) -> tuple[list[tuple[Any, ...]], list[tuple[int, list[float]]], list[tuple[int, str]]]:
    by_topic = {topic: role for role, topic in roles.items()}
    imu: list[tuple[Any, ...]] = []
    motors: list[tuple[int, list[float]]] = []
    labels: list[tuple[int, str]] = []
    for _schema, channel, message, msg in decoded:
        role = by_topic[channel.topic]
        if role == ROLE_IMU:
            a, w = msg.linear_acceleration, msg.angular_velocity
            imu.append((_stamp_ns(msg.header.stamp), a.x, a.y, a.z, w.x, w.y, w.z))
        elif role == ROLE_MOTORS:
            data = list(msg.data)
            if len(data) != n_fields:
                raise RecordingError(
                    f"{path}: {channel.topic}: message at log time {message.log_time} ns has "
                    f"{len(data)} values, expected {n_fields} ({KEY_MOTOR_FIELDS})"
                )
            motors.append((int(message.log_time), data))
        else:
            labels.append((int(message.log_time), str(msg.data)))
    return imu, motors, labels


def read_ros2_bag(path: str | Path, *, config: VehicleConfig | None = None) -> dict[str, Any]:
    """Read the IMU, motor and label topics of a ROS 2 bag (MCAP) into DataFrames.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file of a ROS 2 bag.
    config : VehicleConfig, optional
        ``config.ros2`` maps roles to topics (see the module docstring); without it each role
        goes to the single topic of its message type.

    Returns
    -------
    dict
        ``imu`` (t, ax, ay, az, gx, gy, gz; s, m/s^2, rad/s), ``motors`` (t, current_left,
        current_right, speed_left, speed_right; s, A, m/s track speeds), ``labels`` (t, label),
        ``metadata`` (str -> str), ``start_ns`` (int): ``t`` is seconds from ``start_ns``, the
        earliest IMU/motor time.

    Raises
    ------
    RecordingError
        Unreadable file, a configured topic absent (the message lists the bag's topics), a
        topic of the wrong type, or motor arrays of the wrong length.
    """
    import pandas as pd

    fields, speed_unit = _motor_fields(config)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below; reader streams from it
    except OSError as err:
        raise RecordingError(f"{path}: cannot read: {err.strerror}") from err
    with f:
        try:
            reader = _make_reader(f)
            summary = reader.get_summary()
        except Exception as err:  # mcap raises several types for damaged files
            raise RecordingError(f"{path}: not a readable MCAP file: {err}") from err
        if summary is None:
            raise RecordingError(f"{path}: MCAP file without a summary (unfinished bag?)")
        roles = _topic_map(_topic_types(summary), config, path)
        metadata = {k: v for rec in reader.iter_metadata() for k, v in rec.metadata.items()}
        counts = _topic_counts(summary)
        try:
            decoded = reader.iter_decoded_messages(topics=list(roles.values()))
            imu, motors, labels = _collect(decoded, roles, len(fields), path)
        except RecordingError:
            raise
        except Exception as err:  # CDR decode errors, bad schemas
            raise RecordingError(f"{path}: cannot decode ROS 2 messages: {err}") from err

    imu_arr = np.array(imu, dtype=np.float64).reshape(-1, 7)
    t_imu = np.array([row[0] for row in imu], dtype=np.int64)
    order = np.argsort(t_imu, kind="stable")  # header stamps need not follow log order
    t_imu, imu_arr = t_imu[order], imu_arr[order]
    t_mot = np.array([t for t, _ in motors], dtype=np.int64)
    mot_arr = np.array([v for _, v in motors], dtype=np.float64).reshape(-1, len(fields))
    starts = [int(t[0]) for t in (t_imu, t_mot) if len(t)]
    start_ns = min(starts) if starts else (labels[0][0] if labels else 0)

    imu_df = pd.DataFrame({"t": (t_imu - start_ns) / 1e9})
    for i, col in enumerate(IMU_COLUMNS[1:], start=1):
        imu_df[col] = imu_arr[:, i]
    motor_df = pd.DataFrame({"t": (t_mot - start_ns) / 1e9})
    for col in MOTOR_VALUES:
        motor_df[col] = mot_arr[:, fields.index(col)]
    if speed_unit == "rad/s":
        if config is None:
            raise RecordingError(f"ros2.{KEY_SPEED_UNIT} = 'rad/s' needs a vehicle config")
        for side in ("speed_left", "speed_right"):
            motor_df[side] *= config.drivetrain.sprocket_radius_m  # v = w r
    label_df = pd.DataFrame(
        {
            "t": np.array([(t - start_ns) / 1e9 for t, _ in labels], dtype=np.float64),
            "label": pd.Series([lab for _, lab in labels], dtype=object),
        }
    )
    metadata.update(
        {topics.META_SOURCE: METADATA_SOURCE}
        | {f"ros2_topic_{role}": topic for role, topic in roles.items()}
    )
    wanted_label = config.ros2.get(ROLE_LABEL) if config is not None else None
    if wanted_label and ROLE_LABEL not in roles:
        metadata["ros2_missing_topics"] = wanted_label  # optional label topic not in the bag
    return {
        "imu": imu_df,
        "motors": motor_df,
        "labels": label_df,
        "metadata": metadata,
        "start_ns": start_ns,
        "counts": counts,
    }
