"""The live recorder: real virtual bus + pty end to end, splits, drops, faults, silence."""

from __future__ import annotations

import itertools
import os
import signal
import time
import tty
import uuid
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from mcap.reader import make_reader

from tracksense.drivers.base import Driver
from tracksense.drivers.can_driver import CanDriver
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.mtdata2 import encode_mtdata2_frames
from tracksense.drivers.recorder import Recorder, format_status, split_path
from tracksense.drivers.recording import topics
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.drivers.serial_imu import XsensImuDriver
from tracksense.errors import DriverError

T0 = 1_800_000_000_000_000_000


def _motor_frames(config, n: int, t0: int = T0) -> list[CanFrame]:
    period = int(1e9 / config.sensors.motor_rate_hz)
    t = t0 + np.arange(n, dtype=np.int64) * period
    x = np.linspace(0.0, 1.0, n)
    return encode_motor_frames(
        config,
        t_ns=t,
        current_left=10 + x,
        current_right=11 + x,
        sprocket_speed_left=5 + x,
        sprocket_speed_right=5 - x,
        encoder_left=np.arange(n) * 7,
        encoder_right=np.arange(n) * 9,
        voltage=np.full(n, 12.0),
    )


def _imu_packets(n: int) -> tuple[list[bytes], np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    acc = rng.normal(size=(n, 3))
    gyro = rng.normal(size=(n, 3))
    stf = np.arange(n) * 25  # 400 Hz in 0.1 ms ticks
    return encode_mtdata2_frames(np.arange(n), stf, acc, gyro), acc, stf


class ScriptedDriver(Driver[Any]):
    """A stand-in driver that yields prepared items, optionally paced, failing on cue."""

    def __init__(
        self,
        stream: str,
        items: list[Any],
        *,
        pace_s: float = 0.0,
        fail_at: int | None = None,
        open_failures: int = 0,
        pause_at: int | None = None,
        pause_s: float = 0.0,
    ) -> None:
        super().__init__()
        self.stream = stream
        self.items = list(items)
        self.pace_s = pace_s
        self.fail_at = fail_at
        self.open_failures = open_failures
        self.pause_at = pause_at
        self.pause_s = pause_s
        self.pos = 0
        self.opens: list[float] = []
        self.failed = False

    def _open_internal(self) -> None:
        self.opens.append(time.monotonic())
        if self.failed and self.open_failures > 0:
            self.open_failures -= 1
            raise DriverError(f"{self.stream}: port gone (stand-in)")

    def _recv_internal(self, timeout: float | None) -> list[Any]:
        if self.fail_at is not None and self.pos == self.fail_at and not self.failed:
            self.failed = True
            raise DriverError(f"{self.stream}: serial port vanished (stand-in)")
        if self.pause_at is not None and self.pos == self.pause_at:
            self.pause_at = None
            time.sleep(self.pause_s)
        if self.pos >= len(self.items):
            time.sleep(min(timeout or 0.01, 0.01))
            return []
        if self.pace_s:
            time.sleep(self.pace_s)
        item = self.items[self.pos]
        self.pos += 1
        return [item]


def _wait_for(done: Any, timeout_s: float = 30.0) -> None:
    """Poll ``done()`` until true: data-based waits with a deadline far beyond what a busy
    machine needs (a test that passes never waits for it)."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        time.sleep(0.02)


def _chunks(n: int, t0: int = T0, per_chunk: int = 2) -> list[SerialChunk]:
    packets, _, _ = _imu_packets(n)
    period = 2_500_000
    return [
        SerialChunk(t0 + (i + per_chunk) * period, b"".join(packets[i : i + per_chunk]), "sim")
        for i in range(0, n, per_chunk)
    ]


def test_split_path_names():
    assert split_path("/x/run.mcap", None) == Path("/x/run.mcap")
    assert split_path("/x/run.mcap", 0) == Path("/x/run_0000.mcap")
    assert split_path("/x/run.mcap", 12) == Path("/x/run_0012.mcap")


def test_real_virtual_bus_and_pty_end_to_end(tmp_path: Path, vehicle):
    """Every frame sent on a python-can virtual bus and every byte written to a pty arrives,
    decoded, with host and device times, and the label."""
    n_cycles, n_imu = 150, 600
    frames = _motor_frames(vehicle, n_cycles)
    packets, acc, stf = _imu_packets(n_imu)
    channel = f"rec-test-{uuid.uuid4().hex}"
    master, slave = os.openpty()
    tty.setraw(slave)
    # An adapter stamps a controller's burst within microseconds. The sender stamps each
    # cycle once, as hardware would: stamped at each send(), a busy machine can pause this
    # thread between the two frames of a cycle for over half a period, and the decoder then
    # rightly splits that cycle in two.
    sender = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    statuses: list[dict[str, Any]] = []
    rec = Recorder(
        vehicle,
        tmp_path / "run.mcap",
        label="gravel",
        can_driver=CanDriver("virtual", channel),
        imu_driver=XsensImuDriver(os.ttyname(slave)),
        status_interval_s=0.3,
        on_status=statuses.append,
        on_event=lambda _t: None,
    )
    rec.start()
    try:
        # 10 ms steps: one controller cycle (2 frames) and 4 IMU packets each
        for i in range(n_cycles):
            stamp = time.time()
            for f in frames[2 * i : 2 * i + 2]:
                msg = can.Message(
                    timestamp=stamp,
                    arbitration_id=f.arbitration_id,
                    data=f.data,
                    is_extended_id=False,
                )
                sender.send(msg)
            os.write(master, b"".join(packets[4 * i : 4 * i + 4]))
            time.sleep(0.01)
        _wait_for(
            lambda: (
                rec.status()["can_frames"] >= 2 * n_cycles and rec.status()["imu_samples"] >= n_imu
            )
        )
        summary = rec.stop()
    finally:
        sender.shutdown()
        os.close(master)
        os.close(slave)
    assert summary["drops"] == 0 and summary["can_frames"] == 2 * n_cycles
    out = read_recording(tmp_path / "run.mcap")
    assert out.finished and out.label == "gravel"
    assert len(out.motors) == n_cycles and len(out.imu) == n_imu
    np.testing.assert_allclose(out.imu[["ax", "ay", "az"]].to_numpy(), acc, rtol=1e-6, atol=1e-6)
    # device clock (SampleTimeFine) kept beside the host receive time
    dev = out.imu["device_t_ns"].to_numpy()
    np.testing.assert_array_equal(dev - dev[0], (stf - stf[0]) * 100_000)
    assert out.imu["t"].iloc[-1] > 1.0  # host times span the ~1.5 s of sending
    assert out.metadata[topics.META_SOURCE] == "recorder"
    assert statuses and {"rates", "streams", "bytes"} <= statuses[-1].keys()
    line = format_status(statuses[-1])
    assert "imu" in line and "drops 0" in line


def test_split_by_data_duration(tmp_path: Path, vehicle):
    """3.5 s of data with 1 s splits: four complete files, same metadata, nothing lost."""
    frames = _motor_frames(vehicle, 350)
    chunks = _chunks(1400)
    rec = Recorder(
        vehicle,
        tmp_path / "run.mcap",
        label="mud",
        split_duration_s=1.0,
        # paced, so both streams advance together as live hardware does
        can_driver=ScriptedDriver("can", frames, pace_s=0.001),
        imu_driver=ScriptedDriver("imu", chunks, pace_s=0.001),
        on_event=lambda _t: None,
    )
    rec.start()
    # both streams delivered in full (a busy machine may run the CAN script behind)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        got = rec.status()
        if got["imu_samples"] >= 1400 and got["motor_samples"] >= 350:
            break
        time.sleep(0.05)
    summary = rec.stop()
    files = [tmp_path / f"run_{i:04d}.mcap" for i in range(4)]
    assert summary["files"] == [str(f) for f in files]
    parts = [read_recording(f) for f in files]
    assert all(p.finished and p.label == "mud" for p in parts)
    assert [p.metadata["split_index"] for p in parts] == ["0", "1", "2", "3"]
    # one run id for the splits of this run (readers join them by it), another for the next
    assert {p.metadata["run_id"] for p in parts} == {rec.run_id}
    other = Recorder(
        vehicle, tmp_path / "other.mcap", can_driver=ScriptedDriver("can", []),
        imu_driver=ScriptedDriver("imu", []),
    )  # fmt: skip
    assert other.run_id != rec.run_id and len(rec.run_id) == 32
    assert {p.metadata["vehicle"] for p in parts} == {vehicle.name}
    assert sum(len(p.motors) for p in parts) == 350
    assert sum(len(p.imu) for p in parts) == 1400
    # Which file a sample lands in depends on thread timing (under load one stream lags
    # the other, and its late samples join the next file). What does not: each stream stays
    # in time order across the files, and a file ends less than 1 s of data after its first
    # item, which is the first sample of one of its streams (so at most the later of the
    # two). A decoded IMU sample is stamped up to one chunk (2 samples, 5 ms) before the
    # chunk's arrival time the split reads: the margin is that chunk, from the data.
    chunk_s = 2 / vehicle.sensors.imu_rate_hz
    streams = {"motors": [], "imu": []}
    for p in parts:
        for name, frame in (("motors", p.motors), ("imu", p.imu)):
            streams[name].append(p.start_ns / 1e9 + frame["t"].to_numpy(dtype=float))
    for name, times in streams.items():
        filled = [t for t in times if len(t)]
        assert all(np.all(np.diff(t) > 0) for t in filled), name
        assert all(a[-1] < b[0] for a, b in itertools.pairwise(filled)), name  # no overlap
    for k in range(len(parts)):
        present = [streams[name][k] for name in streams if len(streams[name][k])]
        first_item = max(t[0] for t in present)
        last = max(t[-1] for t in present)
        assert last - first_item < 1.0 + chunk_s, (k, last - first_item)


def test_split_by_size(tmp_path: Path, vehicle):
    frames = _motor_frames(vehicle, 1200)
    rec = Recorder(
        vehicle,
        tmp_path / "big.mcap",
        split_size_bytes=5_000,
        can_driver=ScriptedDriver("can", frames, pace_s=0.001),
        imu_driver=ScriptedDriver("imu", []),
        on_event=lambda _t: None,
    )
    rec.start()
    time.sleep(3.2)
    summary = rec.stop()
    assert len(summary["files"]) >= 2
    parts = [read_recording(f) for f in summary["files"]]
    assert all(p.finished for p in parts)
    assert sum(len(p.motors) for p in parts) == summary["motor_samples"]


def test_full_queue_counts_drops_and_never_blocks(tmp_path: Path, vehicle):
    frames = _motor_frames(vehicle, 2000)
    can_drv = ScriptedDriver("can", frames)
    rec = Recorder(
        vehicle,
        tmp_path / "drops.mcap",
        queue_size=16,
        can_driver=can_drv,
        imu_driver=ScriptedDriver("imu", []),
        on_event=lambda _t: None,
    )
    slow = rec._on_item

    def stalled(item: Any) -> None:  # a writer far slower than the bus
        time.sleep(0.002)
        slow(item)

    rec._on_item = stalled  # type: ignore[method-assign]
    rec.start()
    _wait_for(lambda: can_drv.pos >= len(frames))
    summary = rec.stop()
    st = summary["streams"]["can"]
    # the reader ran at its own pace: a reader that waited for the writer would drop none
    assert st["drops"] > 0
    assert st["items"] + st["drops"] == len(frames)
    assert summary["can_frames"] == st["items"]


@pytest.mark.parametrize("failing", ["imu", "can"])
def test_fault_keeps_other_stream_and_reconnects_with_backoff(
    tmp_path: Path, vehicle, failing: str
):
    """One port fails (serial port gone / bus off), two reopen attempts fail, the third
    works; the other stream never stops and nothing is lost."""
    frames = _motor_frames(vehicle, 200)
    chunks = _chunks(400)
    fault = {"fail_at": 20, "open_failures": 2}
    can_drv = ScriptedDriver("can", frames, pace_s=0.005, **(fault if failing == "can" else {}))
    imu_drv = ScriptedDriver("imu", chunks, pace_s=0.005, **(fault if failing == "imu" else {}))
    bad, good = (imu_drv, can_drv) if failing == "imu" else (can_drv, imu_drv)
    events: list[str] = []
    rec = Recorder(
        vehicle,
        tmp_path / "fault.mcap",
        can_driver=can_drv,
        imu_driver=imu_drv,
        on_event=events.append,
        backoff_initial_s=0.1,
    )
    rec.start()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (
        rec.status()["imu_samples"] < 400 or rec.status()["can_frames"] < len(frames)
    ):
        time.sleep(0.05)
    summary = rec.stop()
    text = "\n".join(events)
    assert f"{failing}: fault: {failing}: serial port vanished" in text
    assert text.count(f"{failing}: reconnect failed") == 2 and f"{failing}: reconnected" in text
    assert summary["streams"][failing]["faults"] == 1
    assert summary["streams"][failing]["reconnects"] == 1
    assert len(good.opens) == 1 and summary["streams"][good.stream]["faults"] == 0
    # open attempts after the fault: waits of 0.1, 0.1, 0.2 s (doubling after each failure);
    # the schedule from the events, the waits only from below (a busy machine adds to them)
    assert len(bad.opens) == 4
    retries = [e for e in events if e.startswith(f"{failing}: reconnect failed")]
    assert [e.rsplit("next try in ", 1)[1] for e in retries] == ["0.1 s", "0.2 s"]
    waits = np.diff(bad.opens[1:])
    assert waits[0] >= 0.09 and waits[1] >= 0.18
    out = read_recording(tmp_path / "fault.mcap")
    assert len(out.imu) == 400  # everything before and after the outage
    assert len(out.motors) == 200
    assert summary["can_frames"] == len(frames)


def test_silence_is_reported_then_cleared(tmp_path: Path, vehicle):
    chunks = _chunks(400)
    rec = Recorder(
        vehicle,
        tmp_path / "silent.mcap",
        can_driver=ScriptedDriver("can", _motor_frames(vehicle, 300), pace_s=0.005),
        imu_driver=ScriptedDriver("imu", chunks, pace_s=0.005, pause_at=50, pause_s=0.6),
        on_event=(events := []).append,
        silence_periods=100,  # 0.25 s at 400 Hz
        status_interval_s=0.1,
        on_status=(statuses := []).append,
    )
    rec.start()
    _wait_for(lambda: "imu: data again" in events)  # after the 0.6 s pause
    rec.stop()
    silent = [e for e in events if e.startswith("imu silent for")]
    assert len(silent) == 1 and events.index("imu: data again") > events.index(silent[0])
    assert float(silent[0].split()[3]) >= 0.25
    assert max(s["streams"]["imu"]["silent_s"] for s in statuses) > 0.3
    assert not any(e.startswith("can silent") for e in events)


def test_start_fails_fast_when_a_port_is_missing(tmp_path: Path, vehicle):
    rec = Recorder(
        vehicle,
        tmp_path / "none.mcap",
        can_driver=ScriptedDriver("can", []),
        imu_driver=XsensImuDriver(str(tmp_path / "no-such-tty")),
    )
    with pytest.raises(DriverError, match="cannot open serial port"):
        rec.start()
    assert not (tmp_path / "none.mcap").exists()


def test_threads_are_named_and_stop_is_idempotent(tmp_path: Path, vehicle):
    rec = Recorder(
        vehicle,
        tmp_path / "idle.mcap",
        can_driver=ScriptedDriver("can", []),
        imu_driver=ScriptedDriver("imu", []),
        on_event=lambda _t: None,
    )
    with rec:
        names = {t.name for t in rec.threads}
        assert all(t.is_alive() for t in rec.threads)
    assert names == {"rec-can", "rec-imu", "rec-writer", "rec-monitor"}
    assert not any(t.is_alive() for t in rec.threads)
    summary = rec.stop()
    (path,) = map(Path, summary["files"])
    size = path.stat().st_size
    assert rec.stop() is summary  # a second stop returns the first one's summary
    assert path.stat().st_size == size  # and leaves the file alone
    with path.open("rb") as f:
        assert make_reader(f).get_summary() is not None  # finished: summary and footer


def test_recorder_run_stops_on_a_signal_inside_its_stop_wait(tmp_path: Path, vehicle):
    out = tmp_path / "sig.mcap"
    rec = Recorder(
        vehicle,
        out,
        can_driver=ScriptedDriver("can", _motor_frames(vehicle, 2000), pace_s=0.002),
        imu_driver=ScriptedDriver("imu", _chunks(2000), pace_s=0.002),
        on_event=lambda _t: None,
    )
    polls: list[int] = []

    def signal_once() -> bool:  # called by run()'s loop, on the main thread
        polls.append(1)
        if len(polls) == 3:
            with rec.engine.stopping._cond:  # where the loop's Event.wait sits
                signal.raise_signal(signal.SIGINT)
        return len(polls) > 200  # a stop that did not come from the signal: test fails

    before = signal.getsignal(signal.SIGINT)  # (ignored in a background job: kept so)
    summary = rec.run(stop_when=signal_once)
    assert len(polls) == 3  # the loop ended on the signal, before polling again
    assert signal.getsignal(signal.SIGINT) is before
    got = read_recording(out)
    assert got.finished and summary["imu_samples"] == len(got.imu) > 0
