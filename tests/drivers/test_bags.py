"""Bags of every storage read through drivers.recording.bags, with the [ros] topic map.

Every bag is written by rosbags' own writers with the message classes of its typestores
(a vendor status message is registered from its .msg text, as a bag recorded on the robot
carries it).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import RosConfig, load_vehicle_config, parse_vehicle_config
from tracksense.drivers.recording.bags import bag_kind, read_bag
from tracksense.errors import ConfigError, RecordingError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import imu_types, typestore, write_ros1_bag, write_ros2_bag

T0 = 1_700_000_000_000_000_000
N = 120  # more than rosmsg.MIN_FAST: the column-wise path runs
DT_IMU, DT_MOT = 10_000_000, 50_000_000
WHEELS = ("front_left_wheel", "rear_left_wheel", "front_right_wheel", "rear_right_wheel")
STATUS_MSG = (
    "std_msgs/Header header\n"
    "float64 left_driver_current\n"
    "float64 right_driver_current\n"
    "float64 battery_voltage\n"
)
STATUS_TYPE = "vendor_msgs/msg/Status"


def _stamp(ts, t):
    return ts.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)


def _header(ts, t, ros1):
    H = ts.types["std_msgs/msg/Header"]
    return (
        H(seq=0, stamp=_stamp(ts, t), frame_id="x")
        if ros1
        else H(stamp=_stamp(ts, t), frame_id="x")
    )


def _imu(ts, ros1):
    Imu, V, Q = imu_types(ts)
    out = []
    for i in range(N):
        t = T0 + i * DT_IMU
        out.append(
            (
                t,
                Imu(
                    header=_header(ts, t, ros1),
                    orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.array([-1.0] + [0.0] * 8),
                    angular_velocity=V(x=0.01 * i, y=0.0, z=-0.02 * i),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=V(x=0.1 * i, y=0.2, z=9.81),
                    linear_acceleration_covariance=np.zeros(9),
                ),
            )
        )
    return "sensor_msgs/msg/Imu", out


def _joints(ts, ros1):
    J = ts.types["sensor_msgs/msg/JointState"]
    out = []
    for i in range(N // 5):
        t = T0 + i * DT_MOT
        vel = np.array([1.0 + 0.1 * i, 1.2 + 0.1 * i, 2.0, 2.2])  # rad/s
        eff = np.array([3.0, 5.0, 4.0 + i, 6.0 + i])
        out.append(
            (
                t,
                J(
                    header=_header(ts, t, ros1),
                    name=list(WHEELS),
                    position=np.zeros(4),
                    velocity=vel,
                    effort=eff,
                ),
            )
        )
    return "sensor_msgs/msg/JointState", out


def _odom(ts, ros1):
    O, P, PC, T, TC, Pt, Q, V = (
        ts.types[k]
        for k in (
            "nav_msgs/msg/Odometry",
            "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/PoseWithCovariance",
            "geometry_msgs/msg/Twist",
            "geometry_msgs/msg/TwistWithCovariance",
            "geometry_msgs/msg/Point",
            "geometry_msgs/msg/Quaternion",
            "geometry_msgs/msg/Vector3",
        )
    )
    out = []
    for i in range(N // 5):
        t = T0 + i * DT_MOT + 1_000_000  # 1 ms after the status messages: interpolated
        pose = PC(
            pose=P(position=Pt(x=0.0, y=0.0, z=0.0), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36),
        )
        twist = TC(
            twist=T(linear=V(x=0.5, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.2)),
            covariance=np.zeros(36),
        )
        out.append(
            (t, O(header=_header(ts, t, ros1), child_frame_id="base_link", pose=pose, twist=twist))
        )
    return "nav_msgs/msg/Odometry", out


def _status(ts, ros1):
    from rosbags.typesys import get_types_from_msg

    ts.register(get_types_from_msg(STATUS_MSG, STATUS_TYPE))
    S = ts.types[STATUS_TYPE]
    out = []
    for i in range(N // 5):
        t = T0 + i * DT_MOT
        out.append(
            (
                t,
                S(
                    header=_header(ts, t, ros1),
                    left_driver_current=1.5 + i,
                    right_driver_current=2.5,
                    battery_voltage=26.0,
                ),
            )
        )
    return STATUS_TYPE, out


def _bag(tmp_path: Path, kind: str, parts: dict) -> Path:
    ros1 = kind == "ros1"
    ts = typestore(ros1)
    topics = {name: make(ts, ros1) for name, make in parts.items()}
    if ros1:
        return write_ros1_bag(tmp_path / "run.bag", topics, ts)
    return write_ros2_bag(tmp_path / "bag", topics, ts, storage=kind)


@pytest.fixture(scope="module")
def husky():
    return load_vehicle_config("husky")


def _with_ros(config, **ros):
    return dataclasses.replace(config, ros=RosConfig(**ros), ros2={})


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
def test_joint_states_by_name_mean_per_side(tmp_path, husky, kind) -> None:
    bag = _bag(tmp_path, kind, {"/imu/data": _imu, "/joint_states": _joints})
    got = read_bag(bag, config=_with_ros(husky, effort_to_current_a=0.5))
    m, imu = got.run.motors, got.run.imu
    i = np.arange(N // 5)
    r = husky.drivetrain.sprocket_radius_m
    # no joints named in the config: those whose names hold left / right, a side their mean
    np.testing.assert_allclose(m.sprocket_speed_left, 1.1 + 0.1 * i)
    np.testing.assert_allclose(m.track_speed_left, (1.1 + 0.1 * i) * r)
    np.testing.assert_allclose(m.current_left, 0.5 * 4.0)
    np.testing.assert_allclose(m.current_right, 0.5 * (5.0 + i))
    np.testing.assert_array_equal(m.t_ns, T0 + i * DT_MOT)
    np.testing.assert_array_equal(imu.t_ns, T0 + np.arange(N) * DT_IMU)
    np.testing.assert_allclose(imu.acc[:, 0], 0.1 * np.arange(N))
    assert imu.quaternion.shape == (0, 4)  # orientation_covariance[0] = -1: no orientation
    # the IMU column-wise; 24 JointStates are fewer than rosmsg.MIN_FAST: one by one
    assert (got.decoded_fast, got.decoded_slow) == (N, N // 5)


def test_named_joints_and_velocity_unit(tmp_path, husky) -> None:
    bag = _bag(tmp_path, "mcap", {"/imu/data": _imu, "/joint_states": _joints})
    config = _with_ros(
        husky,
        joint_states="/joint_states",
        joints_left=["rear_left_wheel"],
        joints_right=["front_right_wheel"],
        joint_velocity_unit="m/s",
    )
    m = read_bag(bag, config=config).run.motors
    np.testing.assert_allclose(m.track_speed_left, 1.2 + 0.1 * np.arange(N // 5))
    np.testing.assert_allclose(m.track_speed_right, 2.0)
    np.testing.assert_allclose(m.sprocket_speed_right, 2.0 / husky.drivetrain.sprocket_radius_m)


def test_unknown_joint_is_one_line(tmp_path, husky) -> None:
    bag = _bag(tmp_path, "mcap", {"/imu/data": _imu, "/joint_states": _joints})
    with pytest.raises(RecordingError, match="no joint left_track") as info:
        read_bag(bag, config=_with_ros(husky, joints_left=["left_track"]))
    assert "front_left_wheel" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_vendor_fields_by_path_and_odometry_speeds(tmp_path, husky, kind) -> None:
    bag = _bag(tmp_path, kind, {"/imu/data": _imu, "/status": _status, "/odom": _odom})
    config = _with_ros(
        husky,
        fields={
            "current_left": "/status:left_driver_current",
            "current_right": "/status:right_driver_current",
            "voltage": "/status:battery_voltage",
        },
    )
    got = read_bag(bag, config=config)
    m = got.run.motors
    np.testing.assert_array_equal(m.t_ns, T0 + np.arange(N // 5) * DT_MOT)  # current_left's topic
    np.testing.assert_allclose(m.current_left, 1.5 + np.arange(N // 5))
    np.testing.assert_allclose(m.voltage, 26.0)
    half = 0.5 * husky.vehicle.gauge_m
    # odometry 1 ms later: interpolated onto the status times, NaN before its first message
    assert np.isnan(m.track_speed_left[0])
    np.testing.assert_allclose(m.track_speed_left[1:], 0.5 - 0.2 * half)
    np.testing.assert_allclose(m.track_speed_right[1:], 0.5 + 0.2 * half)
    assert got.roles["current_left"] == "/status" and got.roles["speed_left"] == "/odom"


def test_field_units_convert(tmp_path, husky) -> None:
    bag = _bag(tmp_path, "mcap", {"/imu/data": _imu, "/status": _status, "/odom": _odom})
    config = _with_ros(
        husky,
        fields={
            "current_left": "/status:left_driver_current",
            "current_right": "/status:right_driver_current",
        },
        field_units={"current_left": "mA"},
    )
    m = read_bag(bag, config=config).run.motors
    np.testing.assert_allclose(m.current_left, 1e-3 * (1.5 + np.arange(N // 5)))


def test_no_motor_source_lists_the_topics(tmp_path, husky) -> None:
    bag = _bag(tmp_path, "mcap", {"/imu/data": _imu, "/status": _status})
    with pytest.raises(RecordingError, match="no source for motor role") as info:
        read_bag(bag, config=_with_ros(husky))
    assert "/status (vendor_msgs/msg/Status)" in str(info.value)


def test_bag_kinds(tmp_path) -> None:
    folder = _bag(tmp_path, "sqlite3", {"/imu/data": _imu})
    assert bag_kind(folder) == "ROS 2 bag folder"
    assert bag_kind(next(folder.glob("*.db3"))) == "ROS 2 sqlite3 bag"
    assert bag_kind(folder / "metadata.yaml") == "ROS 2 bag folder"
    other = tmp_path / "other"
    other.mkdir()
    assert bag_kind(_bag(other, "ros1", {"/imu/data": _imu})) == "ROS 1 bag"
    assert bag_kind(other) == "ROS 1 bag folder"
    (tmp_path / "x.txt").write_text("hello")
    assert bag_kind(tmp_path / "x.txt") is None


def test_truncated_bag_is_one_line(tmp_path, husky) -> None:
    bag = _bag(tmp_path, "ros1", {"/imu/data": _imu, "/joint_states": _joints})
    data = bag.read_bytes()
    bag.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError) as info:
        read_bag(bag, config=husky)
    assert str(info.value).startswith(str(bag)) and "\n" not in str(info.value)


def _shifted(make, dt_ns: int):
    """A topic maker whose messages (log times and header stamps) come ``dt_ns`` later."""

    def shifted(ts, ros1):
        kind, msgs = make(ts, ros1)
        out = []
        for t, msg in msgs:
            header = dataclasses.replace(msg.header, stamp=_stamp(ts, t + dt_ns))
            out.append((t + dt_ns, dataclasses.replace(msg, header=header)))
        return kind, out

    return shifted


def _ros1_folder(tmp_path: Path, second_after_ns: int, parts2: dict | None = None) -> Path:
    folder = tmp_path / "bags"
    folder.mkdir()
    ts = typestore(True)
    parts1 = {"/imu/data": _imu, "/joint_states": _joints}
    first = {name: make(ts, True) for name, make in parts1.items()}
    write_ros1_bag(folder / "a.bag", first, ts)
    parts2 = parts1 if parts2 is None else parts2
    second = {name: _shifted(make, second_after_ns)(ts, True) for name, make in parts2.items()}
    write_ros1_bag(folder / "b.bag", second, ts)
    return folder


def test_overlapping_ros1_bags_in_a_folder_are_refused(tmp_path, husky) -> None:
    span = (N - 1) * DT_IMU  # the first bag's span: 1.19 s
    folder = _ros1_folder(tmp_path, span // 2)
    with pytest.raises(RecordingError) as info:
        read_bag(folder, config=_with_ros(husky))
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{folder}: bags a.bag (")
    assert "and b.bag (" in text and f"overlap by {(span - span // 2) / 1e9:.3f} s" in text
    assert "/imu/data" in text


def test_sequential_ros1_bags_in_a_folder_are_merged(tmp_path, husky) -> None:
    gap = N * DT_IMU + 500_000_000  # after the first bag's end, with half a second gap
    got = read_bag(_ros1_folder(tmp_path, gap), config=_with_ros(husky)).run
    t = got.imu.t_ns
    assert len(t) == 2 * N and (np.diff(t) > 0).all()
    assert t[N] - t[N - 1] == gap - (N - 1) * DT_IMU


def test_side_by_side_ros1_bags_of_other_topics_are_merged(tmp_path, husky) -> None:
    # an IMU bag and a motor bag recorded at the same time: disjoint topics, merged
    folder = tmp_path / "bags"
    folder.mkdir()
    ts = typestore(True)
    write_ros1_bag(folder / "imu.bag", {"/imu/data": _imu(ts, True)}, ts)
    write_ros1_bag(folder / "motors.bag", {"/joint_states": _joints(ts, True)}, ts)
    got = read_bag(folder, config=_with_ros(husky)).run
    assert len(got.imu.t_ns) == N and len(got.motors) == N // 5


def test_ros_table_in_a_vehicle_file() -> None:
    text = load_vehicle_config("husky").toml_text.split("[ros2]")[0]
    config = parse_vehicle_config(
        text
        + '[ros]\nimu = "/imu/data"\njoint_states = "/joint_states"\n'
        + 'joints_left = ["front_left_wheel", "rear_left_wheel"]\n'
        + '[ros.fields]\ncurrent_left = "/status:left_driver_current"\n'
    )
    assert config.ros.joints_left == ["front_left_wheel", "rear_left_wheel"]
    assert config.ros.fields["current_left"] == "/status:left_driver_current"
    with pytest.raises(ConfigError, match=r"ros\.fields\.torque_left: unknown role"):
        parse_vehicle_config(text + '[ros.fields]\ntorque_left = "/status:x"\n')
    with pytest.raises(ConfigError, match=r"expected '/topic:field\.path'"):
        parse_vehicle_config(text + '[ros.fields]\ncurrent_left = "left_driver_current"\n')
    with pytest.raises(ConfigError, match=r"\[ros2\] is the old name of \[ros\]"):
        parse_vehicle_config(load_vehicle_config("husky").toml_text + '[ros]\nimu = "/imu"\n')


def _split_folder(tmp_path: Path, *, late: int = 0, latched: bool = False) -> Path:
    """One recording split in two bags at its middle, as rosbag record --split writes it:
    ``late`` IMU messages past the split written into the first bag (its write queue),
    ``latched``: each bag starts with a latched /robot_description at its original time."""
    folder = tmp_path / "split"
    folder.mkdir()
    ts = typestore(True)
    imu_type, imu = _imu(ts, True)
    joint_type, joints = _joints(ts, True)
    split = T0 + (N // 2) * DT_IMU
    parts = []
    for first in (True, False):
        i_msgs = [m for m in imu if (m[0] < split) == first]
        if late:
            moved = [m for m in imu if split < m[0] <= split + late * DT_IMU]
            i_msgs = [*i_msgs, *moved] if first else [m for m in i_msgs if m not in moved]
        topics = {
            "/imu/data": (imu_type, i_msgs),
            "/joint_states": (joint_type, [m for m in joints if (m[0] < split) == first]),
        }
        if latched:
            desc = ts.types["std_msgs/msg/String"](data="<robot/>")
            topics["/robot_description"] = ("std_msgs/msg/String", [(T0, desc)])
        parts.append(topics)
    for name, topics in zip(("run_0.bag", "run_1.bag"), parts, strict=True):
        write_ros1_bag(folder / name, topics, ts)
    return folder


@pytest.mark.parametrize(("late", "latched"), [(2, False), (0, True)])
def test_ros1_split_with_queued_or_latched_messages_is_merged(tmp_path, husky, late, latched):
    # a message queued past the split, or a latched one repeated at its old time in the
    # next bag, is no overlap: the mapped topics' own spans meet within a few periods
    got = read_bag(_split_folder(tmp_path, late=late, latched=latched), config=_with_ros(husky))
    t = got.run.imu.t_ns
    assert len(t) == N and (np.diff(t) > 0).all()
    assert len(got.run.motors) == N // 5
