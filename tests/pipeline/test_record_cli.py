"""``tracksense record``: --sim end to end in a subprocess, SIGINT, SIGKILL, splits, unplug."""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tracksense.drivers.can_driver import CanDriver
from tracksense.drivers.recorder import Recorder
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.serial_imu import XsensImuDriver
from tracksense.errors import RecordingError
from tracksense.pipeline.record import sim_hardware
from tracksense.pipeline.simulate.hardware import SIM_INTERFACE

CLI = [sys.executable, "-m", "tracksense.pipeline.cli"]


# generous: a child on a busy 2-core CI box can be starved for tens of seconds; a test
# that passes never waits for them
CLI_TIMEOUT_S = 180.0
EXIT_TIMEOUT_S = 60.0


def _cli(*args: str, timeout: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


@contextlib.contextmanager
def _started(*args: str) -> Iterator[subprocess.Popen[str]]:
    """A ``record`` child, killed whatever happens in the test (a watchdog also kills it
    after CLI_TIMEOUT_S, so that reading its pipes can never hang the suite)."""
    proc = subprocess.Popen(
        [*CLI, "record", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    watchdog = threading.Timer(CLI_TIMEOUT_S, proc.kill)
    watchdog.start()
    try:
        yield proc
    finally:
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


def _wait_status(proc: subprocess.Popen[str], seconds: float) -> float:
    """Read status lines until one shows at least ``seconds`` of recording; return it."""
    assert proc.stderr is not None
    for line in proc.stderr:
        head = line.split()
        if len(head) > 1 and head[1] == "s":
            elapsed = float(head[0])
            if elapsed >= seconds:
                return elapsed
    raise AssertionError(f"recorder ended before {seconds} s: rc={proc.wait()}")


def test_record_sim_end_to_end(tmp_path: Path, vehicle):
    out = tmp_path / "run.mcap"
    res = _cli("record", "--sim", "sand", "--duration", "3", "-o", str(out), "--seed", "4")
    assert res.returncode == 0, res.stderr
    assert "recorded" in res.stdout and "queue drops 0" in res.stdout
    assert "imu" in res.stderr and "fr/s" in res.stderr  # live status lines
    rec = read_recording(out)
    assert rec.finished and rec.label == "sand"
    assert list(rec.labels["label"]) == ["sand"]
    assert rec.metadata["source"] == "recorder --sim" and rec.metadata["seed"] == "4"
    assert 2.7 < rec.duration_s < 3.3
    imu_rate = (len(rec.imu) - 1) / (rec.imu["t"].iloc[-1] - rec.imu["t"].iloc[0])
    motor_rate = (len(rec.motors) - 1) / (rec.motors["t"].iloc[-1] - rec.motors["t"].iloc[0])
    assert imu_rate == pytest.approx(vehicle.sensors.imu_rate_hz, rel=0.03)
    assert motor_rate == pytest.approx(vehicle.sensors.motor_rate_hz, rel=0.03)
    # (a player thread starved > half a period on a loaded machine splits a cycle: NaN side)
    assert rec.motors["current_left"].notna().mean() > 0.95
    # the device clock is kept beside the host receive time
    device_step = rec.imu["device_t_ns"].diff().dropna()
    assert device_step.median() == pytest.approx(1e9 / vehicle.sensors.imu_rate_hz)
    # raw frames kept beside: one frame per decoded side (a split cycle is two rows with a
    # NaN side each, so counting rows twice would miss frames on a loaded machine)
    sides = rec.motors[["current_left", "current_right"]].notna().to_numpy().sum()
    assert len(rec.raw_can()) == sides
    info = json.loads(_cli("inspect", "--json", str(out)).stdout)
    assert info["finished"] and {"/imu", "/motors", "/can/raw", "/imu/serial_raw"} <= {
        s["topic"] for s in info["streams"]
    }


def test_record_sim_faster_than_real_time_is_stamped_on_the_data_clock(tmp_path: Path, vehicle):
    """--sim-speed 4: the recording holds 4x the wall time of data (--duration 8 counts
    data seconds: 2 s of playing), both streams at their nominal rates over the same span
    (they were stamped on the host clock: motors at 4x their rate, the IMU at a third rate,
    no window valid)."""
    out = tmp_path / "fast.mcap"
    res = _cli(
        "record", "--sim", "sand", "--duration", "8", "--sim-speed", "4", "-o", str(out),
        "--seed", "4", "--quiet",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    rec = read_recording(out)
    imu_t, mot_t = rec.imu["t"].to_numpy(), rec.motors["t"].to_numpy()
    assert (imu_t[-1] - imu_t[0]) > 4.0  # ~8 s of data in ~2 s of wall time (> 2x it)
    assert (imu_t[-1] - imu_t[0]) == pytest.approx(mot_t[-1] - mot_t[0], rel=0.05)
    imu_rate = (len(imu_t) - 1) / (imu_t[-1] - imu_t[0])
    motor_rate = (len(mot_t) - 1) / (mot_t[-1] - mot_t[0])
    assert imu_rate == pytest.approx(vehicle.sensors.imu_rate_hz, rel=0.03)
    assert motor_rate == pytest.approx(vehicle.sensors.motor_rate_hz, rel=0.03)
    # --duration 8 is 8 s of data, however the player kept up: the simulated run ends it.
    # Counted in samples: the host-clock stamps of the first serial reads carry the load's
    # latency (27 ms short of 8 s in a loaded fresh-clone run)
    assert abs(len(imu_t) - 8.0 * vehicle.sensors.imu_rate_hz) <= 1
    assert abs(len(mot_t) - 8.0 * vehicle.sensors.motor_rate_hz) <= 1
    # the summary on the same clock: the file's data seconds, the sensors' rates (not 4x)
    head = re.search(r"recorded ([\d.]+) s in ([\d.]+) s played", res.stdout)
    assert head is not None, res.stdout
    span = max(imu_t[-1], mot_t[-1]) - min(imu_t[0], mot_t[0])
    assert float(head[1]) == pytest.approx(span, abs=0.05)  # one decimal
    got = float(re.search(r"imu samples \d+ \(([\d.]+) Hz\)", res.stdout)[1])
    assert 0.5 * vehicle.sensors.imu_rate_hz < got < 1.1 * vehicle.sensors.imu_rate_hz


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finalises(tmp_path: Path, sig: signal.Signals):
    out = tmp_path / "int.mcap"
    with _started("--sim", "mud", "--duration", "20", "-o", str(out)) as proc:
        _wait_status(proc, 2.0)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
    assert proc.returncode == 0, err
    rec = read_recording(out)
    # stopped by the signal, well before its 20 s (however late a busy machine delivers it)
    assert rec.finished and 1.5 < rec.duration_s < 15.0
    assert _cli("inspect", str(out)).returncode == 0


# SIGTERM delivered while record is starting: at the simulation budget check, after the
# output is locked and before the recorder installs its own stop handlers
_TERM_WHILE_STARTING = """
import os, signal, sys
import tracksense.pipeline.simulate.run as run
from tracksense.pipeline.cli import console_main

def check(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGTERM)

run.check_simulation_budget = check
sys.exit(console_main())
"""


def test_sigterm_while_starting_is_an_interrupt_with_nothing_left(tmp_path: Path):
    """Before the recorder's handlers, SIGTERM is taken as Ctrl-C is: one line, exit 130,
    no half-made file (it used to kill the process with a 0-byte .partial left)."""
    out = tmp_path / "r.mcap"
    argv = ["record", "--sim", "mud", "-o", str(out), "--duration", "5", "--quiet"]
    res = subprocess.run(
        [sys.executable, "-c", _TERM_WHILE_STARTING, *argv],
        capture_output=True, text=True, timeout=EXIT_TIMEOUT_S,
    )  # fmt: skip
    assert res.returncode == 130, res.stderr
    assert res.stderr.strip() == "tracksense record: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_sigkill_leaves_readable_data_and_recover_fixes_it(tmp_path: Path):
    out = tmp_path / "killed.mcap"
    with _started("--sim", "gravel", "--duration", "20", "-o", str(out)) as proc:
        elapsed = _wait_status(proc, 2.0)
        time.sleep(0.5)
        proc.kill()
        proc.wait(timeout=EXIT_TIMEOUT_S)
    with pytest.raises(RecordingError, match="--recover"):
        read_recording(out)
    rec = read_recording(out, allow_unfinished=True)
    assert not rec.finished and len(rec.imu) and len(rec.motors)
    # everything up to about the last second before the kill is on disk
    assert rec.duration_s >= elapsed + 0.5 - 1.5
    res = _cli("inspect", str(out))
    assert res.returncode == 1 and "unfinished" in res.stderr
    fixed = tmp_path / "fixed.mcap"
    assert _cli("inspect", "--recover", str(out), "-o", str(fixed)).returncode == 0
    assert _cli("inspect", str(fixed)).returncode == 0
    assert len(read_recording(fixed).imu) == len(rec.imu)


def test_split_duration_gives_complete_files(tmp_path: Path):
    out = tmp_path / "run.mcap"
    (tmp_path / "run_0001.mcap").write_bytes(b"an earlier run, replaced: --overwrite")
    res = _cli(
        "record", "--sim", "asphalt", "--duration", "3.5", "--split-duration", "1",
        "-o", str(out), "--quiet", "--overwrite",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    files = sorted(tmp_path.glob("run_*.mcap"))
    assert [f.name for f in files][:3] == ["run_0000.mcap", "run_0001.mcap", "run_0002.mcap"]
    assert len(files) >= 3 and not out.exists()
    parts = [read_recording(f) for f in files]
    assert all(p.finished and p.label == "asphalt" for p in parts)
    assert [p.metadata["split_index"] for p in parts] == [str(i) for i in range(len(files))]
    assert all(_cli("inspect", str(f)).returncode == 0 for f in files)


def test_split_run_refuses_any_existing_split_file(tmp_path: Path):
    from tracksense.pipeline.record import existing_splits

    out = tmp_path / "run.mcap"
    later = tmp_path / "run_0003.mcap"
    later.write_bytes(b"an earlier field run")
    (tmp_path / "run_03.mcap").write_bytes(b"not a split name")  # not split_path's naming
    assert existing_splits(out) == [later]
    res = _cli(
        "record", "--sim", "asphalt", "--duration", "3.5", "--split-duration", "1",
        "-o", str(out), "--quiet",
    )  # fmt: skip
    assert res.returncode == 2 and "run_0003.mcap" in res.stderr and "--overwrite" in res.stderr
    assert res.stderr.count("\n") == 1
    assert later.read_bytes() == b"an earlier field run"
    assert not (tmp_path / "run_0000.mcap").exists()  # refused before the work


def test_overwrite_removes_the_earlier_runs_later_splits(tmp_path: Path):
    """A shorter split run over a longer one's files: its --overwrite replaces that run's
    set, so no split of the other session is left for fleet/extract to pick up beside it;
    files that only look like splits (another recording named ``run_2025.mcap``, bytes
    that are no run's split) stay."""
    out = tmp_path / "run.mcap"
    argv = ["record", "--sim", "asphalt", "--split-duration", "1", "-o", str(out)]
    res = _cli(*argv, "--duration", "6", "--quiet")
    assert res.returncode == 0, res.stderr
    earlier = sorted(tmp_path.glob("run_*.mcap"))
    assert len(earlier) >= 6
    lookalike = tmp_path / "run_2025.mcap"
    lookalike.write_bytes(b"a field recording of 2025, not a split")
    res = _cli(*argv, "--duration", "2.5", "--overwrite")
    assert res.returncode == 0, res.stderr
    written = sorted(set(tmp_path.glob("run_*.mcap")) - {lookalike})
    assert 3 <= len(written) < len(earlier)
    assert [f.name for f in written] == [p.name for p in earlier[: len(written)]]
    assert all(read_recording(f).finished for f in written)
    assert len({read_recording(f).metadata["run_id"] for f in written}) == 1
    assert f"removed {len(earlier) - len(written)} split file(s) of the earlier run" in res.stderr
    assert lookalike.read_bytes() == b"a field recording of 2025, not a split"


def test_usage_and_runtime_errors(tmp_path: Path):
    res = _cli("record", "--sim", "sand", "--imu-port", "/dev/x", "-o", str(tmp_path / "a.mcap"))
    assert res.returncode == 2 and "--sim" in res.stderr
    assert _cli("record", "--sim", "sand").returncode == 2  # no -o
    assert _cli("record", "--sim", "snow", "-o", str(tmp_path / "b.mcap")).returncode == 2
    res = _cli(
        "record", "--can-interface", "virtual", "--can-channel", "nobody-here",
        "--imu-port", str(tmp_path / "no-tty"), "-o", str(tmp_path / "c.mcap"),
    )  # fmt: skip
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open serial port" in lines[0]


def test_imu_unplugged_then_replugged(tmp_path: Path, vehicle):
    """The pty goes away mid-run: CAN keeps recording, the fault and the silence are
    reported, and a new pty at the same path is picked up again."""
    sim = sim_hardware(vehicle, "sand", 6.0, seed=2, workdir=tmp_path)
    events: list[str] = []
    rec = Recorder(
        vehicle,
        tmp_path / "unplug.mcap",
        label="sand",
        can_driver=CanDriver(SIM_INTERFACE, sim.channel),
        imu_driver=XsensImuDriver(sim.port, frame=vehicle.imu.frame),
        on_event=events.append,
        backoff_initial_s=0.05,
        backoff_max_s=0.2,
    )
    try:
        rec.start()
        sim.start()
        time.sleep(1.0)
        sim.unplug_imu()
        time.sleep(1.0)
        sim.replug_imu()
        time.sleep(1.5)
        summary = rec.stop()
    finally:
        sim.close()
    text = "\n".join(events)
    assert "imu: fault" in text and "imu silent for" in text and "imu: reconnected" in text
    assert summary["streams"]["imu"]["reconnects"] >= 1
    assert summary["streams"]["can"]["faults"] == 0
    out = read_recording(tmp_path / "unplug.mcap")
    t_imu = out.imu["t"].to_numpy()
    gaps = t_imu[1:] - t_imu[:-1]
    assert gaps.max() > 0.8  # the outage is a hole, never filled in
    assert t_imu[-1] > t_imu[gaps.argmax()] + 1.0  # and data after the replug
    t_mot = out.motors["t"].to_numpy()
    # CAN recorded straight through (frames carry their adapter's send stamps)
    assert (t_mot[1:] - t_mot[:-1]).max() < 0.05
