"""CAN logs written by python-can's own writers, read back by drivers.recording.canlog."""

from __future__ import annotations

import sys
from pathlib import Path

import can
import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.can_bus import MotorDecoder
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.recording.canlog import can_log_kind, read_can_frames, read_can_log
from tracksense.drivers.samples import CanFrameBlock
from tracksense.errors import RecordingError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import CAN_WRITERS, write_can_log

T0 = 1_700_000_000.0  # s; exact in float64
N = 200  # controller cycles at 100 Hz
# How far a time comes back from each format: candump / TRC store microseconds, BLF
# nanoseconds (through float seconds); ASC rebuilds absolute times from its header's
# date, which has milliseconds.
TIME_TOL_NS = {".log": 1_000, ".asc": 1_000_000, ".blf": 1_000, ".trc": 1_000}


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle_config()


@pytest.fixture(scope="module")
def frames(vehicle) -> CanFrameBlock:
    """Real motor frames of the default DBC, encoded by cantools (the simulator's encoder)."""
    t = (np.arange(N) * 10_000_000 + int(T0 * 1e9)).astype(np.int64)
    rng = np.random.default_rng(4)
    cur = rng.normal(10, 2, size=N)
    speed = rng.normal(5, 0.5, size=N)
    counts = np.arange(N) * 37 % 65536
    frames = encode_motor_frames(
        vehicle,
        t_ns=t,
        current_left=cur,
        current_right=cur + 1,
        sprocket_speed_left=speed,
        sprocket_speed_right=speed - 0.5,
        encoder_left=counts,
        encoder_right=counts,
        voltage=np.full(N, 12.5),
    )
    return CanFrameBlock.from_frames(frames)


def _write(path: Path, block: CanFrameBlock, extra: list[can.Message] = ()) -> Path:
    return write_can_log(path, block, extra)


@pytest.mark.parametrize("suffix", list(CAN_WRITERS))
def test_frames_and_motor_samples_come_back(tmp_path, vehicle, frames, suffix) -> None:
    path = _write(tmp_path / f"run{suffix}", frames)
    got = read_can_log(path, vehicle)
    assert got.kind == can_log_kind(path)
    assert np.array_equal(got.frames.arbitration_id, frames.arbitration_id)
    assert np.array_equal(got.frames.data, frames.data)
    assert np.array_equal(got.frames.dlc, frames.dlc)
    assert np.abs(got.frames.t_ns - frames.t_ns).max() <= TIME_TOL_NS[suffix]
    # decoded by the recorder's decoder: the same samples it makes of the original frames
    ref = MotorDecoder(vehicle).decode_frames(frames)
    assert len(got.motors) == len(ref) == N
    for col in ("current_left", "current_right", "sprocket_speed_left", "track_speed_right"):
        np.testing.assert_array_equal(getattr(got.motors, col), getattr(ref, col))
    assert got.dbc_name == "tracksense_dual_dc.dbc" and len(got.dbc_digest) == 16


def test_error_remote_and_fd_frames_are_counted_and_left_out(tmp_path, frames) -> None:
    extra = [
        can.Message(timestamp=T0 + 0.0051, is_error_frame=True, channel="can0"),
        can.Message(timestamp=T0 + 0.0052, arbitration_id=0x101, is_remote_frame=True, dlc=8),
        can.Message(timestamp=T0 + 0.0053, arbitration_id=0x300, is_fd=True, data=bytes(16)),
    ]
    path = _write(tmp_path / "run.blf", frames, extra)
    block, skipped, *_ = read_can_frames(path)
    assert len(block) == len(frames)
    assert skipped == {"error": 1, "remote": 1, "fd": 1}


@pytest.mark.parametrize(
    ("name", "content", "what"),
    [
        ("run.blf", b"LOGG" + bytes(40), "not a readable Vector BLF log"),
        ("run.log", b"(1700000000.000000) can0 zz#\n", "not a readable candump log"),
        ("run.trc", b";$FILEVERSION=2.1\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n", "no CAN data frame"),
        ("run.xyz", b"\x00\x01", "not a CAN log"),
    ],
)
def test_damaged_or_unknown_logs_are_one_line(tmp_path, name, content, what) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=what) as info:
        read_can_frames(path)
    assert "\n" not in str(info.value)


def test_log_without_motor_frames_names_its_ids(tmp_path, vehicle) -> None:
    path = tmp_path / "other.log"
    with can.CanutilsLogWriter(str(path)) as w:
        for i in range(5):
            w.on_message_received(can.Message(timestamp=T0 + i, arbitration_id=0x7FF, data=b"\x01"))
    with pytest.raises(RecordingError, match=r"no motor frame.*0x7ff"):
        read_can_log(path, vehicle)
