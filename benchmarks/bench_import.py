"""Import speed: ``tracksense import`` of one-hour sources beside bare iteration of each.

Two one-hour sources at the simulated vehicle's nominal rates (400 Hz IMU, 100 Hz motor
cycles), made with the formats' own libraries (cached in --work):
1. a ROS 2 bag (MCAP storage, rosbags' Writer): sensor_msgs/Imu at 400 Hz and
   sensor_msgs/JointState (two joints, velocity and effort) at 100 Hz: 1.80 M messages;
2. a candump log (python-can's CanutilsLogWriter) of the default DBC's two motor frames per
   cycle (720 k frames, encoded by cantools), with the IMU from an IMU-only ROS 2 bag.
Each figure is a whole fresh process pinned to one core (`taskset -c 0`), side by side,
its wall time, CPU time (user + sys; x real time is the source's hour over it) and peak
RSS:
- bare: the source's library iterates every message/frame and does nothing with it
  (rosbags AnyReader.messages(); can.LogReader), the floor of any reader;
- rosbags deserialising every message (AnyReader.deserialize), what a plain reader pays;
- `tracksense import` of the source to a recording (raw CAN frames kept, as recorded).
Target (issue 13): import of a one-hour source >= 200x real time on one core.

Reproduce: .venv/bin/python benchmarks/bench_import.py [--hours 1] [--work DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

PY = sys.executable
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
IMU_HZ, MOTOR_HZ = 400, 100
T0_NS = 1_700_000_000_000_000_000

BARE_BAG = """
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
with AnyReader([Path(sys.argv[1])]) as r:
    n = sum(1 for _ in r.messages())
print(n)
"""
DESER_BAG = """
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
with AnyReader([Path(sys.argv[1])]) as r:
    n = sum(1 for c, t, raw in r.messages() if r.deserialize(raw, c.msgtype) is not None)
print(n)
"""
BARE_CAN = """
import sys, can
print(sum(1 for _ in can.LogReader(sys.argv[1])))
"""


def _timed(cmd: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak MiB) of a whole child process. CPU = user + sys from its rusage:
    the time one core spends on it, which a loaded shared machine does not inflate as it
    does the wall time."""
    from _common import measure_process

    wall, cpu, rss, code, _ = measure_process(cmd)
    if code != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return wall, cpu, rss


def _imu_and_joints(seconds: float, rng: np.random.Generator, joints: bool) -> dict:
    from bag_factory import imu_types, typestore

    ts = typestore()
    T = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    Imu, V, Q = imu_types(ts)
    J = ts.types["sensor_msgs/msg/JointState"]
    cov = np.zeros(9)

    def header(t: int) -> object:
        return H(stamp=T(sec=t // 10**9, nanosec=t % 10**9), frame_id="imu_link")

    n_imu = int(seconds * IMU_HZ)
    acc = rng.normal(size=(n_imu, 3)) + np.array([0.0, 0.0, 9.81])
    gyro = rng.normal(scale=0.05, size=(n_imu, 3))
    imu = []
    for i in range(n_imu):
        t = T0_NS + i * (10**9 // IMU_HZ)
        imu.append(
            (
                t,
                Imu(
                    header=header(t),
                    orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=cov,
                    angular_velocity=V(x=gyro[i, 0], y=gyro[i, 1], z=gyro[i, 2]),
                    angular_velocity_covariance=cov,
                    linear_acceleration=V(x=acc[i, 0], y=acc[i, 1], z=acc[i, 2]),
                    linear_acceleration_covariance=cov,
                ),
            )
        )
    topics = {"/imu/data": ("sensor_msgs/msg/Imu", imu)}
    if joints:
        n_mot = int(seconds * MOTOR_HZ)
        vel = rng.normal(6.0, 0.5, size=(n_mot, 2))
        eff = rng.normal(20.0, 2.0, size=(n_mot, 2))
        zero = np.zeros(2)
        msgs = []
        for i in range(n_mot):
            t = T0_NS + i * (10**9 // MOTOR_HZ) + 1_000_000
            msgs.append(
                (
                    t,
                    J(
                        header=header(t),
                        name=["left", "right"],
                        position=zero,
                        velocity=vel[i],
                        effort=eff[i],
                    ),
                )
            )
        topics["/joint_states"] = ("sensor_msgs/msg/JointState", msgs)
    return topics


def make_bag(out: Path, seconds: float, *, joints: bool) -> Path:
    from bag_factory import typestore, write_ros2_bag

    if not out.exists():
        print(f"writing {out} ...", flush=True)
        topics = _imu_and_joints(seconds, np.random.default_rng(1), joints)
        write_ros2_bag(out, topics, typestore(), storage="mcap")
    return out


def make_can_log(out: Path, seconds: float) -> Path:
    import can

    from tracksense.config import load_vehicle_config
    from tracksense.drivers.can_encode import encode_motor_frames

    if out.exists():
        return out
    print(f"writing {out} ...", flush=True)
    vehicle = load_vehicle_config()
    rng = np.random.default_rng(2)
    n = int(seconds * MOTOR_HZ)
    t = T0_NS + np.arange(n, dtype=np.int64) * (10**9 // MOTOR_HZ)
    cur = rng.normal(20, 2, size=n)
    speed = rng.normal(6, 0.5, size=n)
    counts = np.cumsum(np.rint(speed * 6.5)).astype(np.int64) % 65536
    frames = encode_motor_frames(
        vehicle,
        t_ns=t,
        current_left=cur,
        current_right=cur,
        sprocket_speed_left=speed,
        sprocket_speed_right=speed,
        encoder_left=counts,
        encoder_right=counts,
        voltage=np.full(n, 12.5),
    )
    with can.CanutilsLogWriter(str(out)) as w:
        for k, f in enumerate(frames):
            # the second frame of a cycle 0.2 ms after the first, as a controller bursts them
            w.on_message_received(
                can.Message(
                    timestamp=f.t_ns / 1e9 + (k % 2) * 2e-4,
                    arbitration_id=f.arbitration_id,
                    is_extended_id=f.is_extended,
                    data=f.data,
                    channel="can0",
                )
            )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--work", type=Path, default=Path("/tmp/tracksense-bench-import"))
    args = ap.parse_args()
    seconds = args.hours * 3600.0
    work = args.work / f"{args.hours:g}h"
    work.mkdir(parents=True, exist_ok=True)
    bag = make_bag(work / "ros2_bag", seconds, joints=True)
    imu_bag = make_bag(work / "imu_bag", seconds, joints=False)
    log = make_can_log(work / "motors.log", seconds)
    load = os.getloadavg()[0]
    cli = [PY, "-m", "tracksense.pipeline.cli", "import"]
    rows = [
        (
            "ROS 2 bag, MCAP (Imu 400 Hz + JointState 100 Hz)",
            [
                ("bare rosbags iteration", [PY, "-c", BARE_BAG, str(bag)]),
                ("rosbags deserialising each message", [PY, "-c", DESER_BAG, str(bag)]),
                ("tracksense import", [*cli, str(bag), "-o", str(work / "bag.mcap"), "--quiet"]),
            ],
        ),
        (
            "candump log (2 x 100 Hz frames) + IMU bag (400 Hz)",
            [
                ("bare can.LogReader iteration", [PY, "-c", BARE_CAN, str(log)]),
                ("bare rosbags iteration of the IMU bag", [PY, "-c", BARE_BAG, str(imu_bag)]),
                (
                    "tracksense import",
                    [
                        *cli,
                        str(log),
                        "--imu",
                        str(imu_bag),
                        "-o",
                        str(work / "can.mcap"),
                        "--quiet",
                    ],
                ),
            ],
        ),
    ]
    print(f"\n{args.hours:g} h sources, each process pinned to one core; load {load:.1f}")
    print(
        f"{'source / process':<56}{'wall s':>8}{'CPU s':>8}{'x real time (CPU)':>19}"
        f"{'peak MiB':>10}"
    )
    for title, cases in rows:
        print(title)
        for name, cmd in cases:
            wall, cpu, peak = _timed(cmd)
            print(
                f"  {name:<54}{wall:>8.2f}{cpu:>8.2f}{seconds / cpu:>18.0f}x{peak:>10.0f}",
                flush=True,
            )
    print(f"load after: {os.getloadavg()[0]:.1f}; target: import >= 200x real time")
    print(f"reproduce: .venv/bin/python benchmarks/bench_import.py --hours {args.hours:g}")


if __name__ == "__main__":
    main()
