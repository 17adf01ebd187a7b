"""ROS 1 and ROS 2 bags (MCAP, sqlite3, bag folders, split files) read through ``rosbags``.

What a bag can be (``open_bag``): a ROS 2 bag folder (``metadata.yaml`` and its storage
files, split or not, MCAP or sqlite3), one ROS 2 storage file (``.mcap``, ``.db3``), a
ROS 1 ``.bag``, or a folder of ROS 1 ``.bag`` files (a split ROS 1 recording).

Which topic plays which role comes from the vehicle config's ``[ros]`` table
(:class:`tracksense.config.RosConfig`; the old ``[ros2]`` keys imu, motors, label,
motors_fields, motors_speed_unit are read when ``[ros]`` is absent). A role left empty goes
to the single topic of its message type, when there is exactly one.

- IMU: ``sensor_msgs/Imu``: accelerations, angular rates and (unless
  ``orientation_covariance[0] == -1``, ROS's "no orientation") the quaternion.
- Motors, per role (current_left, current_right, speed_left, speed_right, voltage), the first
  of: ``[ros.fields]`` ("/topic:field.path", any numeric field, unit in
  ``[ros.field_units]``); ``sensor_msgs/JointState`` (velocity and effort of the joints named
  in ``joints_left`` / ``joints_right``, or, when not named, of the joints whose names hold
  "left" / "right"; a side is the mean of its joints; messages of other joints on the topic,
  from another publisher, are left out; effort x ``effort_to_current_a`` is the
  current; velocity in ``joint_velocity_unit``); ``std_msgs/Float32MultiArray`` (or
  Float64MultiArray) values in ``motors_fields`` order; ``nav_msgs/Odometry`` (speeds only:
  v -+ yaw_rate x gauge / 2).
- Labels: ``std_msgs/String`` terrain labels at their log time.

Times: a message's header stamp (``time_source = "header"``, when it has a header and the
stamps are not all zero), else the bag's log time; :mod:`.bagclock` refuses stamps that mix
clocks, repeat or go back, spans that do not overlap, and header and log clocks that
disagree. The motor samples are those of the topic
that gives ``current_left``; a role from another topic is interpolated linearly onto them
(NaN outside that topic's time span). Speeds come out both as sprocket rad/s and track m/s,
converted with ``drivetrain.sprocket_radius_m``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.config import RosConfig, VehicleConfig
from tracksense.drivers.recording.blocks import ImportedRun
from tracksense.drivers.recording.rosmsg import Path_, parse_path
from tracksense.drivers.samples import ImuBlock, MotorBlock
from tracksense.errors import RecordingError

__all__ = [
    "IMU_TYPE",
    "BagRead",
    "MotorRole",
    "TopicMap",
    "bag_kind",
    "check_sequential_bags",
    "imu_block",
    "motor_block",
    "open_bag",
    "read_bag",
    "ros_config",
]

IMU_TYPE = "sensor_msgs/msg/Imu"
JOINT_TYPE = "sensor_msgs/msg/JointState"
ODOM_TYPE = "nav_msgs/msg/Odometry"
ARRAY_TYPES = ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray")
LABEL_TYPE = "std_msgs/msg/String"
MOTOR_ROLES = ("current_left", "current_right", "speed_left", "speed_right", "voltage")
REQUIRED_MOTOR_ROLES = MOTOR_ROLES[:4]
SKIP_FIELD = "_"
BATCH = 1 << 16  # messages of one topic decoded at a time
SIDES = ("left", "right")
# field unit -> (factor to SI, speed kind: "track" m/s or "sprocket" rad/s)
FIELD_UNITS: dict[str, tuple[float, str]] = {
    "A": (1.0, ""),
    "mA": (1e-3, ""),
    "V": (1.0, ""),
    "m/s": (1.0, "track"),
    "rad/s": (1.0, "sprocket"),
    "rpm": (2.0 * np.pi / 60.0, "sprocket"),
    "rev/s": (2.0 * np.pi, "sprocket"),
}


def ros_config(config: VehicleConfig | None) -> RosConfig:
    """The topic map: ``[ros]``, else the old ``[ros2]`` keys, else all automatic."""
    if config is None:
        return RosConfig()
    if config.ros.configured() or not config.ros2:
        return config.ros
    old = config.ros2
    kwargs: dict[str, Any] = {k: old[k] for k in ("imu", "motors", "label") if k in old}
    if "motors_fields" in old:
        kwargs["motors_fields"] = old["motors_fields"]
    unit = old.get("motors_speed_unit", "m/s")
    if unit not in ("m/s", "rad/s"):
        raise RecordingError(f"ros2.motors_speed_unit = {unit!r}: must be one of m/s, rad/s")
    return RosConfig(motors_speed_unit=unit, **kwargs)  # type: ignore[arg-type]


# -- opening -----------------------------------------------------------------------------
def bag_kind(path: str | Path) -> str | None:
    """What kind of bag ``path`` is ("ROS 2 bag folder", "ROS 1 bag", ...), None if none."""
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "ROS 2 bag folder"
        return "ROS 1 bag folder" if any(p.glob("*.bag")) else None
    if p.name == "metadata.yaml":
        return "ROS 2 bag folder"
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError:
        return None
    if head.startswith(b"#ROSBAG V2.0"):
        return "ROS 1 bag"
    if head.startswith(b"SQLite format 3\x00"):
        return "ROS 2 sqlite3 bag"
    if head.startswith(b"\x89MCAP0\r\n"):
        from tracksense.drivers.recording.ros2 import is_ros2_bag

        return "ROS 2 MCAP bag" if is_ros2_bag(p) else None  # else a tracksense recording
    return None


def _bag_paths(path: Path, kind: str) -> list[Path]:
    if kind == "ROS 2 bag folder":
        return [path.parent if path.name == "metadata.yaml" else path]
    if kind == "ROS 1 bag folder":
        return sorted(path.glob("*.bag"))
    wanted = {"ROS 1 bag": ".bag", "ROS 2 sqlite3 bag": ".db3", "ROS 2 MCAP bag": ".mcap"}[kind]
    if path.suffix != wanted:
        raise RecordingError(f"{path}: a {kind} must be named *{wanted} for rosbags to read it")
    return [path]


def open_bag(path: str | Path) -> tuple[Any, str]:
    """An opened ``rosbags.highlevel.AnyReader`` on the bag at ``path`` and its kind."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    kind = bag_kind(p)
    if kind is None:
        raise RecordingError(f"{p}: not a ROS bag (no ROS 1/2 bag header, no metadata.yaml)")
    store = Stores.ROS1_NOETIC if kind.startswith("ROS 1") else Stores.ROS2_HUMBLE
    try:
        # standard messages decode without definitions in the bag (old sqlite3 bags have none)
        reader = AnyReader(_bag_paths(p, kind), default_typestore=get_typestore(store))
        reader.open()
    except RecordingError:
        raise
    except Exception as err:  # rosbags raises many types on damaged bags
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RecordingError(f"{p}: not a readable {kind}: {text}") from err
    return reader, kind


# A split's boundary is fuzzy by rosbag record's write queue: a message a few periods past
# it may land in the bag before (samples, not seconds: any IMU rate).
_SPLIT_SLACK_PERIODS = 4


def _topic_times(readers: list[Any], topics: set[str]) -> dict[str, list[tuple[str, Any]]]:
    """topic -> [(bag name, sorted log times)] of the mapped topics' non-latched connections
    (``--repeat-latched`` writes a latched message again, at its old time, in each bag)."""
    out: dict[str, list[tuple[str, Any]]] = {}
    for r in readers:
        for conn in r.connections:
            if conn.topic not in topics or getattr(conn.ext, "latching", None) == 1:
                continue
            t = np.fromiter((x.time for x in r.indexes.get(conn.id, ())), dtype=np.int64)
            if len(t):
                out.setdefault(conn.topic, []).append((Path(r.path).name, t))
    return out


def check_sequential_bags(folder: Path, readers: list[Any], topics: set[str]) -> None:
    """A folder of ROS 1 bags is one recording split in time: RecordingError (one line
    naming the two bags and the overlap) when one of the mapped ``topics`` (IMU, motors)
    has messages in two bags over the same time, beyond a few of its sample periods, e.g.
    two recordings of the same run or a bag copied twice. Other topics (and latched
    messages repeated in each bag) are not compared; bags of disjoint topics (recorded side
    by side) merge in time order."""
    worst: tuple[int, str, str, tuple[int, int], tuple[int, int], str] | None = None
    for topic, parts in sorted(_topic_times(readers, topics).items()):
        gaps = np.concatenate([np.diff(t) for _, t in parts])
        slack = _SPLIT_SLACK_PERIODS * int(np.median(gaps)) if len(gaps) else 0
        spans = sorted((int(t[0]), int(t[-1]), name) for name, t in parts)
        for i, (a0, a1, a_name) in enumerate(spans):
            for b0, b1, b_name in spans[i + 1 :]:
                over = min(a1, b1) - b0
                if over > slack and (worst is None or over > worst[0]):
                    worst = (over, a_name, b_name, (a0, a1), (b0, b1), topic)
    if worst is not None:
        over, a_name, b_name, (a0, a1), (b0, b1), topic = worst
        raise RecordingError(
            f"{folder}: bags {a_name} ({a0 / 1e9:.3f}-{a1 / 1e9:.3f} s) and {b_name} "
            f"({b0 / 1e9:.3f}-{b1 / 1e9:.3f} s) overlap by {over / 1e9:.3f} s on {topic}: a "
            "folder holds one recording's bags in sequence; import each bag on its own"
        )


# -- mapping -----------------------------------------------------------------------------
@dataclass
class _Topic:
    """One topic to read and the columns wanted from it."""

    name: str
    msgtype: str
    resolvers: list[Callable[[Any], dict[str, Path_]]] = field(default_factory=list)
    stamped: bool = False  # has a header stamp to time it by

    def resolve(self, msg: Any) -> dict[str, Path_]:
        out: dict[str, Path_] = {}
        if self.stamped:
            out["_sec"], out["_nsec"] = ("header", "stamp", "sec"), ("header", "stamp", "nanosec")
        for r in self.resolvers:
            out.update(r(msg))
        return out


@dataclass
class MotorRole:
    """A motor role: a linear combination of columns of one topic, and its speed kind."""

    topic: str
    terms: list[tuple[str, float]]
    kind: str  # "track", "sprocket" (speeds) or ""
    what: str  # for the metadata: where it came from


def _listing(types: dict[str, str]) -> str:
    return ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"


def _topic_for(
    types: dict[str, str], configured: str, msgtypes: tuple[str, ...], key: str, where: str
) -> str | None:
    """The configured topic (checked), else the single topic of one of ``msgtypes``."""
    if configured:
        if configured not in types:
            raise RecordingError(
                f"{where}: topic {configured!r} (ros.{key}) not in the bag; "
                f"topics: {_listing(types)}"
            )
        if types[configured] not in msgtypes:
            raise RecordingError(
                f"{where}: topic {configured!r} (ros.{key}) is {types[configured]}, "
                f"expected {' or '.join(msgtypes)}"
            )
        return configured
    found = [t for t, ty in types.items() if ty in msgtypes]
    return found[0] if len(found) == 1 else None


def _imu_resolver(msg: Any) -> dict[str, Path_]:
    out: dict[str, Path_] = {}
    for axis in "xyz":
        out[f"acc_{axis}"] = ("linear_acceleration", axis)
        out[f"gyro_{axis}"] = ("angular_velocity", axis)
    for axis in "wxyz":
        out[f"quat_{axis}"] = ("orientation", axis)
    out["quat_cov0"] = ("orientation_covariance", 0)
    return out


def _joints(names: list[str], wanted: list[str], side: str) -> list[int]:
    """Indices of a side's joints in a message's ``names``; empty if it lacks them."""
    if wanted:
        return [names.index(j) for j in wanted] if all(j in names for j in wanted) else []
    return [i for i, n in enumerate(names) if side in n.lower()]


_WHEEL_MARK = "_wheels"  # a column of the wheel JointState messages only (NaN ones kept)


def _joints_problem(names: list[str], wanted: list[str], side: str) -> str:
    from tracksense.drivers.recording.chunks import shown_name

    more = f" and {len(names) - 8} more" if len(names) > 8 else ""
    shown = ", ".join(shown_name(n) for n in names[:8]) + more  # the bag's names: one line
    if wanted:
        missing = ", ".join(j for j in wanted if j not in names)
        return f"JointState has no joint {missing} (ros.joints_{side}); its joints: {shown}"
    return f"no JointState joint name holds {side!r}; name them in ros.joints_{side} ({shown})"


class TopicMap:
    """The topics to read and how each motor role is made of their columns."""

    def __init__(
        self,
        types: dict[str, str],
        fielddefs: dict[str, Any],
        config: VehicleConfig | None,
        where: str,
        *,
        imu_only: bool = False,
    ) -> None:
        ros = ros_config(config)
        self.ros, self.types, self.where = ros, types, where
        self.fielddefs = fielddefs
        self.gauge = config.vehicle.gauge_m if config is not None else None
        self.topics: dict[str, _Topic] = {}
        self.roles: dict[str, MotorRole] = {}
        self.missing: list[str] = []
        self.joint_topic: str | None = None
        # JointState layouts seen (joint names) -> whether their messages hold the joints
        self.joint_layouts: dict[tuple[str, ...], bool] = {}
        imu = _topic_for(types, ros.imu, (IMU_TYPE,), "imu", where)
        if imu is None:
            n = sum(ty == IMU_TYPE for ty in types.values())
            raise RecordingError(
                f"{where}: {'no' if not n else 'more than one'} {IMU_TYPE} topic and no ros.imu "
                f"in the vehicle config; topics in the bag: {_listing(types)}"
            )
        self.imu = imu
        self._add(imu, _imu_resolver)
        self.label: str | None = None
        if ros.label and ros.label not in types:
            self.missing.append(ros.label)  # optional: a run without labels
        else:
            self.label = _topic_for(types, ros.label, (LABEL_TYPE,), "label", where)
        if imu_only:  # the IMU of a CAN-log import: no motor role wanted
            return
        for role, spec in ros.fields.items():
            self._field_role(role, spec)
        self._joint_roles()
        self._array_roles()
        self._odometry_roles()
        absent = [r for r in REQUIRED_MOTOR_ROLES if r not in self.roles]
        if absent:
            raise RecordingError(
                f"{where}: no source for motor role(s) {', '.join(absent)}: map them in the "
                f"vehicle config [ros] (motors, joint_states, odometry or fields); "
                f"topics in the bag: {_listing(types)}"
            )

    def _add(self, topic: str, resolver: Callable[[Any], dict[str, Path_]]) -> None:
        entry = self.topics.get(topic)
        if entry is None:
            msgtype = self.types[topic]
            fields = self.fielddefs.get(msgtype, ((), ()))[1]
            stamped = bool(fields) and fields[0][0] == "header"  # std_msgs/Header first
            entry = self.topics[topic] = _Topic(topic, msgtype, stamped=stamped)
        entry.resolvers.append(resolver)

    def _field_role(self, role: str, spec: str) -> None:
        topic, _, text = spec.partition(":")
        if topic not in self.types:
            raise RecordingError(
                f"{self.where}: topic {topic!r} (ros.fields.{role}) not in the bag; "
                f"topics: {_listing(self.types)}"
            )
        try:
            path = parse_path(text)
        except ValueError as err:
            raise RecordingError(f"ros.fields.{role} = {spec!r}: {err}") from err
        default = "m/s" if role.startswith("speed") else "V" if role == "voltage" else "A"
        unit = self.ros.field_units.get(role, default)
        if unit not in FIELD_UNITS:
            raise RecordingError(
                f"ros.field_units.{role} = {unit!r}: must be one of {', '.join(FIELD_UNITS)}"
            )
        factor, kind = FIELD_UNITS[unit]
        name = f"{role}:field"
        self._add(topic, lambda _msg, name=name, path=path: {name: path})
        self.roles[role] = MotorRole(topic, [(name, factor)], kind, spec)

    def _joint_roles(self) -> None:
        ros = self.ros
        auto = not ros.joint_states and not ros.motors
        topic = _topic_for(self.types, ros.joint_states, (JOINT_TYPE,), "joint_states", self.where)
        if topic is None or (auto and self._auto_array()):
            return  # automatic mapping prefers the Float32MultiArray path of old
        wanted = {"left": ros.joints_left, "right": ros.joints_right}
        self.joint_topic = topic

        def resolve(msg: Any) -> dict[str, Path_]:
            names = list(msg.name)
            out: dict[str, Path_] = {}
            found = {side: _joints(names, wanted[side], side) for side in SIDES}
            self.joint_layouts[tuple(names)] = all(found.values())
            if not all(found.values()):
                return out  # another publisher's joints (an arm): the message is left out
            out[_WHEEL_MARK] = ("header", "stamp", "sec")  # int: 0 in the others' rows
            for side in SIDES:
                for k, i in enumerate(found[side]):
                    for what in ("velocity", "effort"):
                        if len(getattr(msg, what)) != len(names):
                            raise RecordingError(
                                f"{topic}: JointState has {len(getattr(msg, what))} {what} "
                                f"values for {len(names)} joints; map the role in [ros.fields]"
                            )
                        out[f"{what}_{side}:{k}"] = (what, i)
            return out

        self._add(topic, resolve)
        velocity_kind = "sprocket" if ros.joint_velocity_unit == "rad/s" else "track"
        for side in SIDES:
            for role, what, factor, kind in (
                (f"current_{side}", "effort", ros.effort_to_current_a, ""),
                (f"speed_{side}", "velocity", 1.0, velocity_kind),
            ):
                if role not in self.roles:
                    # columns "<what>_<side>:<k>", one per joint of the side: their mean
                    self.roles[role] = MotorRole(topic, [(f"{what}_{side}", factor)], kind, topic)

    def kept_rows(self, topic: str, cols: dict[str, np.ndarray], n: int) -> np.ndarray | None:
        """Which of a batch's messages hold the JointState joints (None: all of them)."""
        mark = cols.pop(_WHEEL_MARK, None)
        if topic != self.joint_topic or all(self.joint_layouts.values()):
            return None
        keep = np.zeros(n, bool) if mark is None else mark != 0
        for name, col in cols.items():  # ros2_control's NaN until the hardware reports: kept
            if name.startswith(("velocity_", "effort_")):
                keep |= ~np.isnan(col)
        return keep

    def check_joints(self, skipped: int) -> None:
        """RecordingError when every message of the JointState topic was left out."""
        if self.joint_topic is None or not skipped or any(self.joint_layouts.values()):
            return
        wanted = {"left": self.ros.joints_left, "right": self.ros.joints_right}
        names = list(next(iter(self.joint_layouts)))
        side = next(s for s in SIDES if not _joints(names, wanted[s], s))
        raise RecordingError(
            f"{self.joint_topic}: none of its {skipped} messages holds the wheel joints: "
            + _joints_problem(names, wanted[side], side)
        )

    def _auto_array(self) -> str | None:
        """The single array topic, unless a [ros.fields] role reads it or the roles it
        would give are all mapped already."""
        topic = _topic_for(self.types, "", ARRAY_TYPES, "", "")
        if topic is None or any(r.topic == topic for r in self.roles.values()):
            return None
        fields = [f.strip() for f in self.ros.motors_fields.split(",")]
        wanted = [f for f in fields if f in MOTOR_ROLES]
        return None if wanted and all(f in self.roles for f in wanted) else topic

    def _array_roles(self) -> None:
        ros = self.ros
        if ros.motors:
            topic = _topic_for(self.types, ros.motors, ARRAY_TYPES, "motors", self.where)
        else:
            topic = self._auto_array()
        if topic is None:
            return
        fields = [f.strip() for f in ros.motors_fields.split(",")]
        named = [f for f in fields if f != SKIP_FIELD]
        if (
            any(f not in MOTOR_ROLES for f in named)
            or len(set(named)) != len(named)
            or any(r not in named for r in REQUIRED_MOTOR_ROLES)
        ):
            raise RecordingError(
                f"ros.motors_fields = {ros.motors_fields!r}: must name each of "
                f"{', '.join(REQUIRED_MOTOR_ROLES)} once (voltage optional, '{SKIP_FIELD}' "
                "skips a value)"
            )

        def resolve(msg: Any) -> dict[str, Path_]:
            if len(msg.data) != len(fields):
                raise RecordingError(
                    f"{topic}: a message has {len(msg.data)} values, expected {len(fields)} "
                    f"(ros.motors_fields = {ros.motors_fields!r})"
                )
            return {f"{f}:array": ("data", i) for i, f in enumerate(fields) if f != SKIP_FIELD}

        self._add(topic, resolve)
        kind = "track" if ros.motors_speed_unit == "m/s" else "sprocket"
        for f in named:
            if f not in self.roles:
                speed = kind if f.startswith("speed") else ""
                self.roles[f] = MotorRole(topic, [(f"{f}:array", 1.0)], speed, f"{topic}:data")

    def _odometry_roles(self) -> None:
        if all(f"speed_{s}" in self.roles for s in SIDES):
            return
        topic = _topic_for(self.types, self.ros.odometry, (ODOM_TYPE,), "odometry", self.where)
        if topic is None:
            return
        if self.gauge is None:
            raise RecordingError(f"{topic}: track speeds from Odometry need a vehicle config")
        twist = {"v": ("twist", "twist", "linear", "x"), "w": ("twist", "twist", "angular", "z")}
        self._add(topic, lambda _msg: twist)
        half = 0.5 * self.gauge
        for side, sign in (("left", -1.0), ("right", 1.0)):
            role = f"speed_{side}"
            if role not in self.roles:
                self.roles[role] = MotorRole(
                    topic, [("v", 1.0), ("w", sign * half)], "track", topic
                )


# -- reading -----------------------------------------------------------------------------
@dataclass
class BagRead:
    """What :func:`read_bag` read: the run to write, and where each role came from."""

    run: ImportedRun
    kind: str
    roles: dict[str, str]  # role -> topic (or topic:field)
    counts: dict[str, int]  # topic -> messages in the bag
    missing: list[str]  # configured optional topics absent from the bag
    decoded_fast: int = 0
    decoded_slow: int = 0


def _stacked(cols: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """(n, k) of the named columns, each let go from ``cols`` once copied."""
    n = len(cols[names[0]])
    out = np.empty((n, len(names)))
    for j, name in enumerate(names):
        out[:, j] = cols.pop(name)
    return out


def imu_block(t: np.ndarray, cols: dict[str, np.ndarray]) -> ImuBlock:
    if not len(t):
        return ImuBlock(t_ns=t, acc=np.zeros((0, 3)), gyro=np.zeros((0, 3)))
    acc = _stacked(cols, [f"acc_{a}" for a in "xyz"])
    gyro = _stacked(cols, [f"gyro_{a}" for a in "xyz"])
    quat = _stacked(cols, [f"quat_{a}" for a in "wxyz"])
    if (cols.pop("quat_cov0") == -1.0).all():  # ROS: covariance[0] = -1, no orientation
        quat = np.zeros((0, 4))
    return ImuBlock(t_ns=t, acc=acc, gyro=gyro, quaternion=quat)


def _role_values(role: MotorRole, cols: dict[str, np.ndarray], n: int) -> np.ndarray:
    """Sum of coefficient x column; a JointState side is the mean of its joints."""
    total = np.zeros(n)
    for name, coef in role.terms:
        joint_cols = sorted(k for k in cols if k.startswith(f"{name}:"))
        if joint_cols and name not in cols:  # one column per joint of a side
            total += coef * np.mean([cols[k] for k in joint_cols], axis=0)
        else:
            total += coef * cols[name].astype(np.float64)
    return total


def motor_block(mapping: TopicMap, data: dict, radius: float | None) -> MotorBlock:
    base = mapping.roles["current_left"].topic
    t = data[base][0]
    values: dict[str, np.ndarray] = {}
    for role_name, role in mapping.roles.items():
        t_src, cols = data[role.topic]
        v = _role_values(role, cols, len(t_src))
        if role.topic != base:  # another topic's samples, put on the motor stream's times
            v = np.interp(t, t_src, v, left=np.nan, right=np.nan) if len(t_src) else t * np.nan
        values[role_name] = v
    speeds = {}
    for side in SIDES:
        role = mapping.roles[f"speed_{side}"]
        v = values[f"speed_{side}"]
        if radius is None:  # no vehicle config: track speeds only (checked by read_bag)
            speeds[side] = (np.full(len(v), np.nan), v)
        elif role.kind == "sprocket":
            speeds[side] = (v, v * radius)  # v = w r
        else:
            speeds[side] = (v / radius, v)
    return MotorBlock(
        t_ns=t,
        current_left=values["current_left"],
        current_right=values["current_right"],
        sprocket_speed_left=speeds["left"][0],
        sprocket_speed_right=speeds["right"][0],
        track_speed_left=speeds["left"][1],
        track_speed_right=speeds["right"][1],
        voltage=values.get("voltage", np.full(len(t), np.nan)),
    )


def read_bag(
    path: str | Path, *, config: VehicleConfig | None = None, imu_only: bool = False
) -> BagRead:
    """Read a bag's IMU, motor and label topics into one :class:`ImportedRun` in memory.

    ``imu_only``: the IMU (and label) topics alone; ``run.motors`` is None. ``tracksense
    import`` streams instead (:class:`~tracksense.drivers.recording.bagstream.BagStream`).

    Raises
    ------
    RecordingError
        Not a bag, unreadable, a configured topic absent or of another type (the message
        lists the bag's topics), a role without a source, messages that do not match the map.
    """
    from tracksense.drivers.recording.bagstream import BagStream
    from tracksense.drivers.recording.blocks import concat_runs

    with BagStream(path, config=config, imu_only=imu_only) as stream:
        run = concat_runs(list(stream.rounds()))
        run.metadata = dict(stream.metadata)
        if imu_only:
            run.motors = None
        return BagRead(
            run, stream.kind, stream.roles, stream.counts, stream.missing, stream.fast, stream.slow
        )
