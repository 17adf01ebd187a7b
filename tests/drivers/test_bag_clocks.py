"""A bag's clocks and topic map, checked on small bags written by rosbags' own writers:
stamps on two clocks, repeated or going back, spans that do not overlap, header and log
clocks that disagree (refused, one line, with time_source = "log" as the way out, which
then imports every sample at its receive time); a JointState topic with two publishers; an
array topic read through [ros.fields] not taken as the motors array."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import RosConfig, load_vehicle_config
from tracksense.drivers.recording import bagstream
from tracksense.drivers.recording.bags import read_bag
from tracksense.errors import RecordingError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import imu_types, typestore, write_ros2_bag

T0 = 1_700_000_000_000_000_000
N = 120
DT_IMU, DT_MOT = 10_000_000, 50_000_000
WHEELS = ["front_left_wheel", "rear_left_wheel", "front_right_wheel", "rear_right_wheel"]
ARM = ["arm_shoulder", "arm_elbow"]


def _stamp(ts, t):
    return ts.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)


def _header(ts, t):
    return ts.types["std_msgs/msg/Header"](stamp=_stamp(ts, t), frame_id="x")


def _imu(ts, stamps=None):
    """IMU messages at log times T0 + i DT_IMU, header stamps ``stamps`` (default: the same)."""
    Imu, V, Q = imu_types(ts)
    out = []
    for i in range(N):
        t = T0 + i * DT_IMU
        s = t if stamps is None else int(stamps[i])
        out.append(
            (
                t,
                Imu(
                    header=_header(ts, s),
                    orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.array([-1.0] + [0.0] * 8),
                    angular_velocity=V(x=0.0, y=0.0, z=0.01 * i),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=V(x=0.1 * i, y=0.0, z=9.81),
                    linear_acceleration_covariance=np.zeros(9),
                ),
            )
        )
    return "sensor_msgs/msg/Imu", out


def _joint_msgs(ts, names, n, dt, offset, stamp_shift=0):
    J = ts.types["sensor_msgs/msg/JointState"]
    out = []
    for i in range(n):
        t = T0 + i * dt + offset
        k = len(names)
        vel = np.full(k, 1.0 + 0.1 * i)
        out.append(
            (
                t,
                J(
                    header=_header(ts, t + stamp_shift),
                    name=list(names),
                    position=np.zeros(k),
                    velocity=vel,
                    effort=np.full(k, 2.0),
                ),
            )
        )
    return out


def _joints(ts, stamp_shift=0):
    return "sensor_msgs/msg/JointState", _joint_msgs(ts, WHEELS, N // 5, DT_MOT, 0, stamp_shift)


@pytest.fixture(scope="module")
def husky():
    return load_vehicle_config("husky")


def _with_ros(config, **ros):
    return dataclasses.replace(config, ros=RosConfig(**ros), ros2={})


def _bag(tmp_path, topics):
    return write_ros2_bag(tmp_path / "bag", topics, typestore(), storage="mcap")


def _refusal(bag, config) -> str:
    with pytest.raises(RecordingError) as info:
        read_bag(bag, config=config)
    text = str(info.value)
    assert "\n" not in text and text.startswith(str(bag))
    assert 'set time_source = "log"' in text
    return text


def _log_times_import(bag, config):
    """With time_source = "log": every sample, at its receive time."""
    run = read_bag(bag, config=dataclasses.replace(config, ros=RosConfig(time_source="log"))).run
    np.testing.assert_array_equal(run.imu.t_ns, T0 + np.arange(N) * DT_IMU)
    np.testing.assert_array_equal(run.motors.t_ns, T0 + np.arange(N // 5) * DT_MOT)


def test_topics_on_two_clocks_that_do_not_overlap_are_refused(tmp_path, husky) -> None:
    # the IMU stamped on its device clock from 0 s, the JointState in epoch time
    ts = typestore()
    stamps = 5_000_000 + np.arange(N) * DT_IMU
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    text = _refusal(bag, _with_ros(husky))
    assert "/imu/data (header stamps, 0.005-1.195 s) and /joint_states (header stamps, " in text
    assert f"{T0 / 1e9:.3f}-{(T0 + (N // 5 - 1) * DT_MOT) / 1e9:.3f} s) do not overlap" in text
    _log_times_import(bag, husky)


@pytest.mark.parametrize("batch", [bagstream.BATCH, 50])
def test_some_zero_stamps_are_refused_on_the_whole_topic(tmp_path, husky, monkeypatch, batch):
    # zeros in the topic's last messages: with batches of 50 messages, in a batch of its own
    monkeypatch.setattr(bagstream, "BATCH", batch)
    ts = typestore()
    stamps = T0 + np.arange(N) * DT_IMU
    stamps[-5:] = 0
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    text = _refusal(bag, _with_ros(husky))
    assert "/imu/data: 5 of its first" in text and "header stamps are 0" in text
    _log_times_import(bag, husky)


def test_all_zero_stamps_fall_back_to_log_times(tmp_path, husky) -> None:
    ts = typestore()
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, np.zeros(N)), "/joint_states": _joints(ts)})
    run = read_bag(bag, config=_with_ros(husky)).run
    np.testing.assert_array_equal(run.imu.t_ns, T0 + np.arange(N) * DT_IMU)


def test_stamps_of_another_epoch_are_refused(tmp_path, husky) -> None:
    ts = typestore()
    stamps = T0 + np.arange(N) * DT_IMU
    stamps[:10] -= 1_000_000_000_000  # 1000 s before: the driver's clock not yet set
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    text = _refusal(bag, _with_ros(husky))
    assert "/imu/data: header stamps on two clocks: receive time - stamp is 1000.000 s" in text
    assert "for 10 of them" in text and "0.000 s for the others" in text


def test_header_clocks_over_max_gap_apart_are_refused(tmp_path, husky) -> None:
    # spans that overlap, the IMU's stamps behind the JointState's: 50 ms (a latency
    # difference) is taken as such; 0.8 s would shift the roles against each other by more
    # than features.max_gap_s, the bound a header clock beside log times gets too (review 7)
    ts = typestore()
    for lag, ok in ((50_000_000, True), (800_000_000, False)):
        bag = _bag(
            tmp_path / str(lag),
            {
                "/imu/data": _imu(ts, T0 - lag + np.arange(N) * DT_IMU),
                "/joint_states": _joints(ts),
            },
        )
        if ok:
            run = read_bag(bag, config=_with_ros(husky)).run
            np.testing.assert_array_equal(run.imu.t_ns, T0 - lag + np.arange(N) * DT_IMU)
            continue
        text = _refusal(bag, _with_ros(husky))
        assert "the header stamps of /joint_states and /imu/data are on clocks 0.800 s" in text
        assert f"features.max_gap_s = {husky.features.max_gap_s:g} s" in text


def test_burst_stamps_are_refused_with_the_counts(tmp_path, husky) -> None:
    # a driver stamping each burst of 4 samples with one time
    ts = typestore()
    stamps = T0 + (np.arange(N) // 4) * 4 * DT_IMU
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    text = _refusal(bag, _with_ros(husky))
    assert f"/imu/data: of its {N} header stamps, {N - N // 4} repeat the one before:" in text
    _log_times_import(bag, husky)


def test_stamps_going_back_are_refused(tmp_path, husky, monkeypatch) -> None:
    monkeypatch.setattr(bagstream, "BATCH", 50)  # one goes back across two batches
    ts = typestore()
    stamps = T0 + np.arange(N) * DT_IMU
    stamps[[10, 49]] += 3 * DT_IMU  # ahead of the next three: the next one goes back
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    text = _refusal(bag, _with_ros(husky))
    assert f"/imu/data: of its {N} header stamps, 2 go back in time:" in text


def _currents(ts, shift):
    F = ts.types["std_msgs/msg/Float32"]
    return "std_msgs/msg/Float32", [(T0 + i * DT_MOT + shift, F(data=3.0)) for i in range(N // 5)]


def _fields(husky):
    fields = {"current_left": "/cl:data", "current_right": "/cr:data"}
    return _with_ros(husky, fields=fields)


def _stamped_behind_log(tmp_path, shift_ns: int):
    """Header-stamped IMU and joints ``shift_ns`` behind the log times the header-less
    current topics are timed by."""
    ts = typestore()
    topics = {
        "/imu/data": _imu(ts, T0 - shift_ns + np.arange(N) * DT_IMU),
        "/joint_states": _joints(ts, stamp_shift=-shift_ns),
        "/cl": _currents(ts, 0),
        "/cr": _currents(ts, 0),
    }
    return _bag(tmp_path, topics)


def test_header_and_log_clocks_that_disagree_are_refused(tmp_path, husky) -> None:
    # currents on header-less topics, logged by a computer 0.5 s ahead of the stamps
    shift = 500_000_000
    bag = _stamped_behind_log(tmp_path, shift)
    text = _refusal(bag, _fields(husky))
    assert "/imu/data is timed by its header stamps and /cl by the bag's log times" in text
    assert f"disagree by 0.500 s (features.max_gap_s = {husky.features.max_gap_s:g} s)" in text
    run = read_bag(
        bag,
        config=dataclasses.replace(
            _fields(husky), ros=RosConfig(time_source="log", fields=_fields(husky).ros.fields)
        ),
    ).run
    np.testing.assert_array_equal(run.motors.t_ns, T0 + np.arange(N // 5) * DT_MOT)
    np.testing.assert_allclose(run.motors.current_left, 3.0)
    np.testing.assert_allclose(run.motors.sprocket_speed_left, 1.0 + 0.1 * np.arange(N // 5))


def test_header_and_log_clocks_within_the_gap_tolerance_import(tmp_path, husky) -> None:
    # 5 ms of transport between stamping and logging: the same clock
    lag = 5_000_000
    bag = _stamped_behind_log(tmp_path, lag)
    run = read_bag(bag, config=_fields(husky)).run
    np.testing.assert_array_equal(run.motors.t_ns, T0 + np.arange(N // 5) * DT_MOT)  # /cl's
    np.testing.assert_array_equal(run.imu.t_ns, T0 - lag + np.arange(N) * DT_IMU)


def _wheel_motors(tmp_path, husky, ts, msgs):
    """A bag of ``msgs`` on /joint_states read with the wheels as the joints: motor times,
    left sprocket speeds and the JointState messages left out."""
    bag = _bag(
        tmp_path, {"/imu/data": _imu(ts), "/joint_states": ("sensor_msgs/msg/JointState", msgs)}
    )
    config = _with_ros(husky, joints_left=WHEELS[:2], joints_right=WHEELS[2:])
    with bagstream.BagStream(bag, config=config) as stream:
        motors = [p.motors for p in stream.rounds() if p.motors is not None]
    t = np.concatenate([m.t_ns for m in motors])
    speed = np.concatenate([m.sprocket_speed_left for m in motors])
    return t, speed, stream.skipped


def test_joint_states_of_two_publishers_use_the_wheel_messages(tmp_path, husky) -> None:
    ts = typestore()
    msgs = _joint_msgs(ts, WHEELS, N // 5, DT_MOT, 0) + _joint_msgs(ts, ARM, 40, 30_000_000, 333)
    t, speed, skipped = _wheel_motors(tmp_path, husky, ts, msgs)
    np.testing.assert_array_equal(t, T0 + np.arange(N // 5) * DT_MOT)
    np.testing.assert_allclose(speed, 1.0 + 0.1 * np.arange(N // 5))
    assert skipped == 40


def test_joint_states_without_the_wheels_are_one_line(tmp_path, husky) -> None:
    ts = typestore()
    msgs = _joint_msgs(ts, ARM, 40, 30_000_000, 333)
    bag = _bag(
        tmp_path, {"/imu/data": _imu(ts), "/joint_states": ("sensor_msgs/msg/JointState", msgs)}
    )
    with pytest.raises(RecordingError) as info:
        read_bag(bag, config=_with_ros(husky, joints_left=WHEELS[:2], joints_right=WHEELS[2:]))
    text = str(info.value)
    assert "\n" not in text
    assert "/joint_states: none of its 40 messages holds the wheel joints" in text
    assert (
        "no joint front_left_wheel, rear_left_wheel" in text and "arm_shoulder, arm_elbow" in text
    )


def _odometry(ts):
    T = ts.types
    O, PC, P, Pt, Q = (
        T[k]
        for k in (
            "nav_msgs/msg/Odometry",
            "geometry_msgs/msg/PoseWithCovariance",
            "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/Point",
            "geometry_msgs/msg/Quaternion",
        )
    )
    TC, Tw, V = (
        T["geometry_msgs/msg/TwistWithCovariance"],
        T["geometry_msgs/msg/Twist"],
        T["geometry_msgs/msg/Vector3"],
    )
    A, L = T["std_msgs/msg/Float64MultiArray"], T["std_msgs/msg/MultiArrayLayout"]
    odom, arrays = [], []
    for i in range(N // 5):
        t = T0 + i * DT_MOT
        pose = PC(
            pose=P(position=Pt(x=0.0, y=0.0, z=0.0), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36),
        )
        twist = TC(
            twist=Tw(linear=V(x=0.5, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36),
        )
        odom.append((t, O(header=_header(ts, t), child_frame_id="b", pose=pose, twist=twist)))
        layout = L(dim=[], data_offset=0)
        arrays.append((t, A(layout=layout, data=np.array([1.0 + i, 2.0]))))
    return ("nav_msgs/msg/Odometry", odom), ("std_msgs/msg/Float64MultiArray", arrays)


def test_array_read_through_fields_is_not_the_motors_array(tmp_path, husky) -> None:
    ts = typestore()
    odom, arrays = _odometry(ts)
    bag = _bag(tmp_path, {"/imu/data": _imu(ts), "/odom": odom, "/currents": arrays})
    fields = {"current_left": "/currents:data[0]", "current_right": "/currents:data[1]"}
    got = read_bag(bag, config=_with_ros(husky, odometry="/odom", fields=fields))
    m = got.run.motors
    np.testing.assert_allclose(m.current_left, 1.0 + np.arange(N // 5))
    np.testing.assert_allclose(m.current_right, 2.0)
    np.testing.assert_allclose(m.track_speed_left, 0.5)
    assert got.roles["speed_left"] == "/odom" and got.roles["current_left"] == "/currents"


def _vehicle_file(tmp_path: Path, ros: str) -> Path:
    text = load_vehicle_config("husky").toml_text.split("[ros2]")[0]
    path = tmp_path / "v.toml"
    path.write_text(text + "[ros]\n" + ros)
    return path


def test_import_of_burst_stamps_is_one_line_and_writes_nothing(tmp_path, capsys) -> None:
    from tracksense.pipeline.cli import main

    ts = typestore()
    stamps = T0 + (np.arange(N) // 4) * 4 * DT_IMU
    bag = _bag(tmp_path, {"/imu/data": _imu(ts, stamps), "/joint_states": _joints(ts)})
    out = tmp_path / "o.mcap"
    vehicle = _vehicle_file(tmp_path, "")
    assert main(["import", str(bag), "--vehicle", str(vehicle), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("tracksense import: error: ") and "\n" not in err
    assert f"{N - N // 4} repeat the one before" in err
    assert not out.exists() and not out.with_name(out.name + ".part").exists()
    vehicle = _vehicle_file(tmp_path, 'time_source = "log"\n')
    assert main(["import", str(bag), "--vehicle", str(vehicle), "-o", str(out), "--quiet"]) == 0
    assert f"{N} IMU" not in capsys.readouterr().out  # --quiet
    from tracksense.drivers.recording.reader import read_recording

    rec = read_recording(out)
    assert len(rec.imu) == N and len(rec.motors) == N // 5


def test_import_says_how_many_joint_messages_were_left_out(tmp_path, capsys) -> None:
    from tracksense.pipeline.cli import main

    ts = typestore()
    msgs = _joint_msgs(ts, WHEELS, N // 5, DT_MOT, 0) + _joint_msgs(ts, ARM, 40, 30_000_000, 333)
    bag = _bag(
        tmp_path, {"/imu/data": _imu(ts), "/joint_states": ("sensor_msgs/msg/JointState", msgs)}
    )
    vehicle = _vehicle_file(tmp_path, "")
    out = tmp_path / "o.mcap"
    assert main(["import", str(bag), "--vehicle", str(vehicle), "-o", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err.strip()
    assert err == (
        f"tracksense import: warning: {bag}: 40 /joint_states messages without the wheel "
        "joints (another publisher) left out"
    )


def test_repeated_times_in_a_recording_are_called_repeats(tmp_path, husky) -> None:
    # a recording written elsewhere with one time per burst of 4: said as repeats, not as
    # time going back 0 s; the reader keeps the first sample of each time
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.drivers.recording.recovery import inspect_recording
    from tracksense.drivers.recording.writer import RecordingWriter
    from tracksense.drivers.samples import ImuBlock
    from tracksense.pipeline.inspection import format_report

    path = tmp_path / "burst.mcap"
    t = T0 + (np.arange(N) // 4) * 4 * DT_IMU
    with RecordingWriter(path, vehicle=husky) as w:
        w.write_imu_block(ImuBlock(t_ns=t, acc=np.zeros((N, 3)), gyro=np.zeros((N, 3))))
    rec = read_recording(path)
    assert len(rec.imu) == N // 4
    assert any("/imu: time repeats at 0.000 s" in x for x in rec.warnings), rec.warnings
    assert not any("goes back" in x for x in rec.warnings)
    text = format_report(inspect_recording(path))
    assert f"time back  /imu: {N // 4} steps, longest 0.000 s (each a repeated time;" in text


def test_wheel_joint_states_of_nan_values_are_kept_not_another_publisher(tmp_path, husky):
    """Review drv 10: ros2_control publishes the wheel joints with NaN until the hardware
    reports: those messages are the wheels' (kept, NaN), only the arm's are left out."""
    ts = typestore()
    wheels = _joint_msgs(ts, WHEELS, N // 5, DT_MOT, 0)
    for _t, m in wheels[:5]:
        m.velocity[:] = np.nan
        m.effort[:] = np.nan
    msgs = wheels + _joint_msgs(ts, ARM, 40, 30_000_000, 333)
    t, speed, skipped = _wheel_motors(tmp_path, husky, ts, msgs)
    assert skipped == 40
    np.testing.assert_array_equal(t, T0 + np.arange(N // 5) * DT_MOT)
    assert np.isnan(speed[:5]).all()
    np.testing.assert_allclose(speed[5:], 1.0 + 0.1 * np.arange(5, N // 5))


def test_joint_names_from_the_bag_are_bounded_in_the_refusal(tmp_path, husky) -> None:
    ts = typestore()
    names = [f"joint_{k}\n" + "y" * 200 for k in range(50)]
    bag = _bag(
        tmp_path,
        {
            "/imu/data": _imu(ts),
            "/joint_states": ("sensor_msgs/msg/JointState", _joint_msgs(ts, names, 10, DT_MOT, 0)),
        },
    )
    with pytest.raises(RecordingError) as info:
        read_bag(bag, config=_with_ros(husky, joints_left=WHEELS[:2], joints_right=WHEELS[2:]))
    text = str(info.value)
    assert "\n" not in text and len(text) < 1000 and "and 42 more" in text, text
