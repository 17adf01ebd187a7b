"""Frame times of an imported CAN log (QA dmg 4, 11): candump logs written by python-can's
own writer, frames encoded by cantools (the simulator's encoder), imported with the CLI and
the result inspected. Whatever the log's times, a recording tracksense writes is one that
``inspect`` calls clean, or the import is refused in one line."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest
from bag_factory import can_messages

from tracksense.config import load_vehicle_config
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.recording.frame_times import exact_repeats, outlier_frames
from tracksense.drivers.samples import CanFrameBlock
from tracksense.pipeline.cli import main

T0 = 1_700_000_000.0
N = 500  # controller cycles at 100 Hz: 5 s
PERIOD = 0.01


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle_config()


@pytest.fixture(scope="module")
def messages(vehicle) -> list[can.Message]:
    t = (np.arange(N) * round(PERIOD * 1e9) + int(T0 * 1e9)).astype(np.int64)
    block = CanFrameBlock.from_frames(
        encode_motor_frames(
            vehicle,
            t_ns=t,
            current_left=np.linspace(1, 5, N),
            current_right=np.linspace(2, 6, N),
            sprocket_speed_left=np.full(N, 5.0),
            sprocket_speed_right=np.full(N, 4.5),
            encoder_left=np.arange(N) * 37,
            encoder_right=np.arange(N) * 37,
            voltage=np.full(N, 12.5),
        )
    )
    return can_messages(block)


@pytest.fixture(scope="module")
def imu_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    t = T0 + np.arange(0, N * PERIOD, 1 / 400)
    path = tmp_path_factory.mktemp("imu") / "imu.csv"
    cols = np.column_stack([t, *(np.sin(t - T0 + k) for k in range(5)), np.full(len(t), 9.8)])
    np.savetxt(path, cols, delimiter=",", header="time,wx,wy,wz,ax,ay,az", comments="", fmt="%.6f")
    return path


def _log(path: Path, messages: list[can.Message], change: Callable[[int, can.Message], None]):
    """The messages, each through ``change(index, copy)``, written by python-can's Logger
    in that order (a logger writes in arrival order, whatever the stamps)."""
    with can.Logger(str(path)) as w:
        for i, m in enumerate(messages):
            m = can.Message(
                timestamp=m.timestamp,
                arbitration_id=m.arbitration_id,
                is_extended_id=m.is_extended_id,
                data=m.data,
                channel=m.channel,
            )
            change(i, m)
            w.on_message_received(m)
    return path


def _import(log: Path, imu: Path, capsys) -> tuple[int, str, str, Path]:
    out = log.with_suffix(".mcap")
    rc = main(["import", str(log), "--imu", str(imu), "-o", str(out)])
    got = capsys.readouterr()
    return rc, got.out, got.err, out


def _inspected_clean(out: Path, capsys) -> bool:
    rc = main(["inspect", str(out)])
    capsys.readouterr()
    return rc == 0


def _samples(summary: str) -> tuple[int, int]:
    found = re.search(r"(\d+) motor samples, (\d+) raw CAN frames", summary)
    assert found, summary
    return int(found.group(1)), int(found.group(2))


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if "warning" in line and "CAN log spans" not in line]


@pytest.mark.parametrize("shift", [1e10, 1e6, -1e6])
def test_one_frame_stamped_far_away_is_dropped_with_one_counted_warning(
    tmp_path, messages, imu_csv, capsys, shift
) -> None:
    # 1e10 s: past what int64 ns hold; 1e6 s: a far stamp, later or earlier
    def far(i: int, m: can.Message) -> None:
        if i == 100:
            m.timestamp += shift

    rc, out_text, err, out = _import(_log(tmp_path / "far.log", messages, far), imu_csv, capsys)
    assert rc == 0, err
    assert "Traceback" not in err and "struct" not in err
    notes = _warnings(err)
    assert len(notes) == 1 and re.search(r": 1 frame stamped (outside|far from)", notes[0]), err
    motors, raw = _samples(out_text)
    assert raw == len(messages) - 1
    assert motors >= N - 1  # the cycle of the dropped frame keeps its other message
    assert _inspected_clean(out, capsys)


def test_every_frame_twice_keeps_each_once_and_inspects_clean(
    tmp_path, messages, imu_csv, capsys
) -> None:
    log = tmp_path / "twice.log"
    with can.Logger(str(log)) as w:
        for m in messages:
            w.on_message_received(m)
            w.on_message_received(m)
    rc, out_text, err, out = _import(log, imu_csv, capsys)
    assert rc == 0, err
    notes = _warnings(err)
    assert len(notes) == 1 and f"{len(messages)} repeated frames" in notes[0], err
    assert _samples(out_text) == (N, len(messages))
    assert _inspected_clean(out, capsys)


def test_small_backward_jitter_is_said_and_sorted(tmp_path, messages, imu_csv, capsys) -> None:
    ids = sorted({m.arbitration_id for m in messages})
    back = {40, 41, 300}  # three cycles of the first id stamped 3 ms before the one before

    seen: dict[int, int] = {}

    def jitter(i: int, m: can.Message) -> None:
        k = seen[m.arbitration_id] = seen.get(m.arbitration_id, -1) + 1
        if m.arbitration_id == ids[0] and k in back:
            m.timestamp -= PERIOD + 0.003

    rc, out_text, err, out = _import(_log(tmp_path / "j.log", messages, jitter), imu_csv, capsys)
    assert rc == 0, err
    notes = _warnings(err)
    assert len(notes) == 1, err
    assert f"(id 0x{ids[0]:x}) step back in time 2 times, by up to 3.000 ms" in notes[0], err
    motors, raw = _samples(out_text)
    assert raw == len(messages)  # every frame kept, none invented
    assert motors >= N
    assert _inspected_clean(out, capsys)


def test_a_cycle_stamped_among_the_one_before_keeps_its_frames_paired(
    tmp_path, messages, imu_csv, capsys
) -> None:
    """Each cycle's second frame 0.2 ms after its first; cycles 100 and 300 stamped a
    period and 0.1 ms early, so their frames fall between the previous cycle's. Sorted one
    frame at a time, each such cycle paired across its neighbour: two half-NaN samples a
    cycle (3001 samples from 3000 cycles, the windows around them invalid). The cycles are
    kept whole: every sample complete, one per cycle."""
    from tracksense.drivers.recording.reader import read_recording

    ids = sorted({m.arbitration_id for m in messages})
    early = {100, 300}
    seen: dict[int, int] = {}

    def jitter(i: int, m: can.Message) -> None:
        k = seen[m.arbitration_id] = seen.get(m.arbitration_id, -1) + 1
        if m.arbitration_id != ids[0]:
            m.timestamp += 0.0002
        if k in early:
            m.timestamp -= PERIOD + 0.0001

    rc, out_text, err, out = _import(_log(tmp_path / "c.log", messages, jitter), imu_csv, capsys)
    assert rc == 0, err
    assert any("step back in time 2 times" in line for line in _warnings(err)), err
    motors, raw = _samples(out_text)
    assert (motors, raw) == (N, len(messages))
    decoded = read_recording(out).motors
    assert not decoded.isna().any(axis=None)


@pytest.mark.parametrize("kind", ["sawtooth", "reversed"])
def test_disorder_beyond_jitter_is_refused_in_one_line(
    tmp_path, messages, imu_csv, capsys, kind
) -> None:
    log = tmp_path / f"{kind}.log"
    if kind == "reversed":
        with can.Logger(str(log)) as w:
            for m in reversed(messages):
                w.on_message_received(m)
    else:  # the QA case: stamps pulled back up to 2.45 s in runs of 50 frames

        def saw(i: int, m: can.Message) -> None:
            m.timestamp -= (i % 50) * 0.05

        _log(log, messages, saw)
    rc, _out, err, out = _import(log, imu_csv, capsys)
    assert rc == 1
    line = err.strip()
    assert "\n" not in line, err
    # python-can's candump writer stamps a frame earlier than the first with the first's time
    name = r"the frames of Motor\w+ \(id 0x[0-9a-f]+\)"
    assert re.search(name + r" (go back in time|repeat the time before) \d+ times", line), line
    assert "out of order" in line
    assert not out.exists()


def test_a_log_of_times_no_recording_holds_is_refused(tmp_path, messages, imu_csv, capsys) -> None:
    def all_far(i: int, m: can.Message) -> None:
        m.timestamp += 1e10

    rc, _out, err, out = _import(_log(tmp_path / "all.log", messages, all_far), imu_csv, capsys)
    assert rc == 1
    assert "\n" not in err.strip() and "outside what a recording holds" in err, err
    assert not out.exists()


def test_outliers_only_where_neighbours_join() -> None:
    t = np.arange(1000, dtype=np.int64) * 10_000_000  # 100 frames/s
    window, gap = 10_000_000_000, 100_000_000
    spike = t.copy()
    spike[500] += 10**15
    assert np.flatnonzero(outlier_frames(spike, window, gap)).tolist() == [500]
    paused = t.copy()
    paused[500:] += 60 * 10**9  # a real pause: both sides are long runs
    assert not outlier_frames(paused, window, gap).any()
    sparse = np.array([0, 1, 15, 17], dtype=np.int64) * 10**9  # frames farther than the gap
    assert not outlier_frames(sparse, window, gap).any()


def test_exact_repeats_are_same_id_data_and_time_wherever_they_are() -> None:
    n = 6
    t = np.array([0, 10, 10, 20, 20, 0], dtype=np.int64)
    ids = np.array([1, 1, 1, 2, 3, 1], dtype=np.uint32)  # frame 4: same time, other id
    data = np.zeros((n, 8), dtype=np.uint8)
    data[2, 0] = 7  # frame 2: same id and time as frame 1, other data
    cols = [t, ids, np.zeros(n, bool), np.full(n, 8, np.uint8), data, np.zeros(n, np.uint32)]
    assert np.flatnonzero(exact_repeats(cols)).tolist() == [5]  # the repeat of frame 0


def test_frames_an_adapter_delivers_at_once_after_a_stall_are_imported(
    tmp_path, messages, imu_csv, capsys
) -> None:
    # a USB adapter (slcan, gs_usb) holds the frames of a 25 ms stall and delivers them in
    # one transfer: one host stamp, file order the true order
    lo, hi = T0 + 1.0, T0 + 1.025

    def stall(i: int, m: can.Message) -> None:
        if lo <= m.timestamp < hi:
            m.timestamp = hi

    rc, out_text, err, out = _import(_log(tmp_path / "stall.log", messages, stall), imu_csv, capsys)
    assert rc == 0, err
    motors, raw = _samples(out_text)
    assert raw == len(messages)  # every frame kept
    notes = _warnings(err)
    assert len(notes) == 1 and "2 motor samples stamped as the one before" in notes[0], err
    assert motors == N - 2  # the stall's 3 cycles share one time: the first kept
    assert "go back in time 0" not in err
    assert _inspected_clean(out, capsys)
