"""ROS 2 bags (MCAP, ros2msg + CDR) read through drivers.recording.ros2."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import VehicleConfig, load_vehicle_config
from tracksense.drivers.recording.ros2 import is_ros2_bag, read_ros2_bag
from tracksense.errors import RecordingError

mcap_ros2_writer = pytest.importorskip("mcap_ros2.writer")

SEP = "=" * 80 + "\n"

# Message definitions concatenated the way ``ros2 bag record`` stores them.
TIME_DEF = "int32 sec\nuint32 nanosec\n"
HEADER_DEF = "builtin_interfaces/Time stamp\nstring frame_id\n"
IMU_DEF = (
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance\n"
    + SEP
    + "MSG: std_msgs/Header\n"
    + HEADER_DEF
    + SEP
    + "MSG: builtin_interfaces/Time\n"
    + TIME_DEF
    + SEP
    + "MSG: geometry_msgs/Quaternion\n"
    + "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
    + SEP
    + "MSG: geometry_msgs/Vector3\n"
    + "float64 x\nfloat64 y\nfloat64 z\n"
)
FLOAT32_ARRAY_DEF = (
    "MultiArrayLayout layout\nfloat32[] data\n"
    + SEP
    + "MSG: std_msgs/MultiArrayLayout\n"
    + "MultiArrayDimension[] dim\nuint32 data_offset\n"
    + SEP
    + "MSG: std_msgs/MultiArrayDimension\n"
    + "string label\nuint32 size\nuint32 stride\n"
)
STRING_DEF = "string data\n"

T0_NS = 1_700_000_000_123_000_000
IMU_DT_NS = 10_000_000  # 100 Hz
MOTOR_DT_NS = 50_000_000  # 20 Hz
N_IMU = 50
N_MOTOR = 10
TOPICS = {"imu": "/imu/data", "motors": "/tracksense/motors", "label": "/tracksense/terrain"}


def _imu_values(i: int) -> tuple[list[float], list[float]]:
    return [0.1 * i, -0.2 * i, 9.81 + 0.01 * i], [0.001 * i, 0.002 * i, -0.003 * i]


def _motor_values(i: int) -> list[float]:
    # data order of the default motors_fields: current_left, current_right, speed_left, speed_right
    return [1.0 + i, 2.0 + i, 0.25 + 0.01 * i, 0.5 - 0.01 * i]


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def write_bag(path: Path, *, with_label: bool = True, imu_topic: str = TOPICS["imu"]) -> None:
    with open(path, "wb") as f:
        writer = mcap_ros2_writer.Writer(f)
        imu_schema = writer.register_msgdef("sensor_msgs/msg/Imu", IMU_DEF)
        arr_schema = writer.register_msgdef("std_msgs/msg/Float32MultiArray", FLOAT32_ARRAY_DEF)
        str_schema = writer.register_msgdef("std_msgs/msg/String", STRING_DEF)
        if with_label:
            writer.write_message(TOPICS["label"], str_schema, {"data": "gravel"}, log_time=T0_NS)
        for i in range(N_IMU):
            t = T0_NS + i * IMU_DT_NS
            acc, gyro = _imu_values(i)
            msg = {
                "header": {"stamp": _stamp(t), "frame_id": "imu_link"},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": [0.0] * 9,
                "angular_velocity": dict(zip("xyz", gyro, strict=True)),
                "angular_velocity_covariance": [0.0] * 9,
                "linear_acceleration": dict(zip("xyz", acc, strict=True)),
                "linear_acceleration_covariance": [0.0] * 9,
            }
            # log time later than the stamp: t must come from the header
            writer.write_message(imu_topic, imu_schema, msg, log_time=t + 3_000_000)
        for i in range(N_MOTOR):
            t = T0_NS + i * MOTOR_DT_NS
            msg = {"layout": {"dim": [], "data_offset": 0}, "data": _motor_values(i)}
            writer.write_message(TOPICS["motors"], arr_schema, msg, log_time=t)
        writer.finish()


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    path = tmp_path / "run.mcap"
    write_bag(path)
    return path


@pytest.fixture(scope="module")
def husky() -> VehicleConfig:
    return load_vehicle_config("husky")


def test_is_ros2_bag(bag: Path, tmp_path: Path) -> None:
    assert is_ros2_bag(bag)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert not is_ros2_bag(junk)


def test_read_values_and_times(bag: Path, husky: VehicleConfig) -> None:
    out = read_ros2_bag(bag, config=husky)
    imu, motors, labels = out["imu"], out["motors"], out["labels"]
    assert list(imu.columns) == ["t", "ax", "ay", "az", "gx", "gy", "gz"]
    assert list(motors.columns) == [
        "t",
        "current_left",
        "current_right",
        "speed_left",
        "speed_right",
    ]
    assert out["start_ns"] == T0_NS
    assert len(imu) == N_IMU and len(motors) == N_MOTOR
    # header stamps, not log times
    np.testing.assert_allclose(imu["t"], np.arange(N_IMU) * IMU_DT_NS / 1e9, atol=1e-12)
    np.testing.assert_allclose(motors["t"], np.arange(N_MOTOR) * MOTOR_DT_NS / 1e9, atol=1e-12)
    acc = np.array([_imu_values(i)[0] for i in range(N_IMU)])
    gyro = np.array([_imu_values(i)[1] for i in range(N_IMU)])
    np.testing.assert_allclose(imu[["ax", "ay", "az"]].to_numpy(), acc)
    np.testing.assert_allclose(imu[["gx", "gy", "gz"]].to_numpy(), gyro)
    expected = np.array([_motor_values(i) for i in range(N_MOTOR)], dtype=np.float32)
    np.testing.assert_allclose(motors.iloc[:, 1:].to_numpy(), expected.astype(np.float64))
    assert labels["label"].tolist() == ["gravel"]
    assert labels["t"].tolist() == [0.0]
    assert out["metadata"]["ros2_topic_imu"] == TOPICS["imu"]


def test_topics_by_type_without_config(bag: Path) -> None:
    out = read_ros2_bag(bag)
    assert len(out["imu"]) == N_IMU and len(out["motors"]) == N_MOTOR
    assert out["labels"]["label"].tolist() == ["gravel"]


def test_motor_field_order_and_sprocket_speeds(bag: Path, husky: VehicleConfig) -> None:
    ros2 = dict(husky.ros2)
    ros2["motors_fields"] = "current_right,current_left,speed_right,speed_left"
    ros2["motors_speed_unit"] = "rad/s"
    config = dataclasses.replace(husky, ros2=ros2)
    motors = read_ros2_bag(bag, config=config)["motors"]
    raw = np.array([_motor_values(i) for i in range(N_MOTOR)], dtype=np.float32).astype(float)
    r = husky.drivetrain.sprocket_radius_m
    np.testing.assert_allclose(motors["current_left"], raw[:, 1])
    np.testing.assert_allclose(motors["current_right"], raw[:, 0])
    np.testing.assert_allclose(motors["speed_left"], raw[:, 3] * r)
    np.testing.assert_allclose(motors["speed_right"], raw[:, 2] * r)


def test_bad_motor_fields_is_one_line_error(bag: Path, husky: VehicleConfig) -> None:
    config = dataclasses.replace(husky, ros2={**husky.ros2, "motors_fields": "a,b,c,d"})
    with pytest.raises(RecordingError, match="motors_fields") as info:
        read_ros2_bag(bag, config=config)
    assert "\n" not in str(info.value)


def test_missing_topic_names_topic_and_lists_bag_topics(
    tmp_path: Path, husky: VehicleConfig
) -> None:
    path = tmp_path / "other.mcap"
    write_bag(path, imu_topic="/imu/raw")
    with pytest.raises(RecordingError) as info:
        read_ros2_bag(path, config=husky)
    message = str(info.value)
    assert "'/imu/data'" in message and "/imu/raw" in message and "/tracksense/motors" in message
    assert "\n" not in message


def test_optional_label_topic_may_be_absent(tmp_path: Path, husky: VehicleConfig) -> None:
    path = tmp_path / "nolabel.mcap"
    write_bag(path, with_label=False)
    out = read_ros2_bag(path, config=husky)
    assert len(out["labels"]) == 0 and list(out["labels"].columns) == ["t", "label"]
    assert out["metadata"]["ros2_missing_topics"] == TOPICS["label"]


def test_read_recording_dispatches_to_ros2(bag: Path, husky: VehicleConfig) -> None:
    reader = pytest.importorskip("tracksense.drivers.recording.reader")
    rec = reader.read_recording(bag, config=husky)
    assert len(rec.imu) == N_IMU and len(rec.motors) == N_MOTOR
    assert rec.start_ns == T0_NS
    assert rec.label == "gravel"
    # counts come from the bag's summary (it is read once, by read_ros2_bag)
    assert sum(rec.counts.values()) >= N_IMU + N_MOTOR
    assert rec.finished


def test_tracksense_recording_is_not_a_ros2_bag(tmp_path: Path) -> None:
    writer = pytest.importorskip("tracksense.drivers.recording.writer")
    from tracksense.drivers.samples import ImuBlock

    path = tmp_path / "ts.mcap"
    with writer.RecordingWriter(path) as w:
        w.write_imu_block(
            ImuBlock(np.arange(3, dtype=np.int64), np.zeros((3, 3)), np.zeros((3, 3)))
        )
    assert not is_ros2_bag(path)
