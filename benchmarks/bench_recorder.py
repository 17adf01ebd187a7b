"""Sustained recorder load at 10x the nominal rates, through a real virtual bus and pty.

The simulator plays a run at ``--speed`` times real time (10x: 4 kHz IMU frames, 2 kHz CAN
frames for the default vehicle) onto a python-can virtual bus and a pseudo-terminal; the
:class:`~tracksense.drivers.recorder.Recorder` reads them with the real CanDriver and
XsensImuDriver and writes MCAP. Prints drops, achieved rates and CPU cost: the process CPU
share over an idle baseline of the same process, and the recorder's own threads alone
(per-thread CPU clocks), next to the simulator's player thread.

Reproduce, from the repo root::

    .venv/bin/python benchmarks/bench_recorder.py --duration 30 --speed 10
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

from tracksense.config import load_vehicle_config
from tracksense.drivers.can_driver import CanDriver
from tracksense.drivers.recorder import Recorder
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.serial_imu import XsensImuDriver
from tracksense.pipeline.record import sim_hardware
from tracksense.pipeline.simulate.hardware import SIM_INTERFACE

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PLAYER_THREAD, thread_cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of sustained load")
    ap.add_argument("--speed", type=float, default=10.0, help="x nominal rates")
    ap.add_argument("--idle", type=float, default=3.0, help="seconds of idle baseline")
    ap.add_argument("--config", default=None)
    args = ap.parse_args()
    config = load_vehicle_config(args.config)

    with tempfile.TemporaryDirectory() as tmp:
        print(f"simulating {args.duration * args.speed:.0f} s of data ...", file=sys.stderr)
        sim = sim_hardware(config, "sand", args.duration + 2, seed=7, workdir=tmp, speed=args.speed)
        out = Path(tmp) / "bench.mcap"
        recorder = Recorder(
            config,
            out,
            label="sand",
            can_driver=CanDriver(SIM_INTERFACE, sim.channel),
            imu_driver=XsensImuDriver(sim.port, frame=config.imu.frame),
            on_event=lambda text: print(f"event: {text}", file=sys.stderr),
        )
        # idle baseline: the same process, same imports and objects, nothing running
        c0, w0 = time.process_time(), time.monotonic()
        time.sleep(args.idle)
        idle_share = (time.process_time() - c0) / (time.monotonic() - w0)

        recorder.start()
        sim.start()
        time.sleep(0.2)
        watched = [
            *recorder.threads,
            *(t for t in threading.enumerate() if t.name == PLAYER_THREAD),
        ]
        t0 = thread_cpu(watched)
        c0, w0 = time.process_time(), time.monotonic()
        time.sleep(args.duration)
        # sample the clocks while every thread still runs, then finalise
        wall = time.monotonic() - w0
        cpu = time.process_time() - c0
        t1 = thread_cpu(watched)
        summary = recorder.stop()
        sim.close()
        rec = read_recording(out)
        expected_imu = config.sensors.imu_rate_hz * args.speed
        expected_can = 2 * config.sensors.motor_rate_hz * args.speed  # 2 frames per cycle

    per_thread = {name: (t1[name] - t0[name]) / wall for name in t0}
    recorder_share = sum(v for k, v in per_thread.items() if k != PLAYER_THREAD)
    print(
        f"load: {args.speed:g}x nominal for {summary['elapsed_s']:.1f} s "
        f"(target {expected_imu:.0f} Hz IMU frames, {expected_can:.0f} Hz CAN frames)"
    )
    print(
        f"achieved: IMU {summary['rates']['imu_samples']:.1f} Hz, "
        f"CAN {summary['rates']['can_frames']:.1f} frames/s, "
        f"motors {summary['rates']['motor_samples']:.1f} Hz"
    )
    print(
        f"drops: queue {summary['drops']} (can {summary['streams']['can']['drops']}, "
        f"imu {summary['streams']['imu']['drops']}), imu packets lost "
        f"{summary['imu_dropped']}, parse errors {summary['parse_errors']}"
    )
    print(
        f"file: {summary['bytes'] / 1e6:.2f} MB; read back: {len(rec.imu)} IMU samples, "
        f"{len(rec.motors)} motor samples, finished={rec.finished}"
    )
    print(
        f"CPU (one core = 100 %): idle baseline {100 * idle_share:.1f} %, "
        f"process under load {100 * cpu / wall:.1f} %"
    )
    print(
        f"  recorder threads {100 * recorder_share:.1f} %: "
        + ", ".join(f"{k} {100 * v:.1f} %" for k, v in per_thread.items() if k != PLAYER_THREAD)
    )
    print(f"  simulator player thread {100 * per_thread.get(PLAYER_THREAD, 0.0):.1f} %")
    print(
        "reproduce: .venv/bin/python benchmarks/bench_recorder.py "
        f"--duration {args.duration:g} --speed {args.speed:g}"
    )
    return 0 if summary["drops"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
