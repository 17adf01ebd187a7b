"""CAN logs of several channels, and mapped DBC messages without decodable frames: logs
written by python-can's own writers, frames encoded by cantools (the simulator's encoder)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.can_bus import MotorDecoder, load_dbc, resolve_roles
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.recording.blocks import slice_block
from tracksense.drivers.recording.canlog import read_can_frames, read_can_log
from tracksense.drivers.samples import CanFrameBlock
from tracksense.errors import RecordingError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import write_can_log

T0 = 1_700_000_000.0
N = 100  # controller cycles at 100 Hz


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle_config()


def _on(vehicle, channel: str):
    return dataclasses.replace(vehicle, can=dataclasses.replace(vehicle.can, channel=channel))


def _frames(vehicle, current: float) -> CanFrameBlock:
    t = (np.arange(N) * 10_000_000 + int(T0 * 1e9)).astype(np.int64)
    frames = encode_motor_frames(
        vehicle,
        t_ns=t,
        current_left=np.full(N, current),
        current_right=np.full(N, current + 1),
        sprocket_speed_left=np.full(N, 5.0),
        sprocket_speed_right=np.full(N, 4.5),
        encoder_left=np.arange(N) * 37,
        encoder_right=np.arange(N) * 37,
        voltage=np.full(N, 12.5),
    )
    return CanFrameBlock.from_frames(frames)


def _two_bus_log(vehicle, path: Path) -> tuple[CanFrameBlock, CanFrameBlock]:
    """can0: the motor controllers at 10 A; can1: the same ids, 0.1 ms later, at 30 A (a
    second bus, another robot's controllers)."""
    bus0, bus1 = _frames(vehicle, 10.0), _frames(vehicle, 30.0)
    extra = [
        can.Message(
            timestamp=f.t_ns / 1e9 + 1e-4,
            arbitration_id=f.arbitration_id,
            is_extended_id=f.is_extended,
            data=f.data,
            channel="can1",
        )
        for f in bus1.frames()
    ]
    write_can_log(path, bus0, extra)  # bus0's frames on can0
    return bus0, bus1


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc"])
def test_a_log_of_two_channels_gives_can_channels_frames_only(tmp_path, vehicle, suffix) -> None:
    path = tmp_path / f"two{suffix}"
    bus0, bus1 = _two_bus_log(vehicle, path)
    # candump names the interface; ASC, BLF and TRC number channels, which can.channel's
    # name maps to as python-can's writers map it ("can1" -> the file's 2; python-can's ASC
    # and BLF readers give 1, its TRC reader 2); the others named as the file numbers them
    other = "can0" if suffix == ".log" else "1"
    got = read_can_log(path, _on(vehicle, "can1"))
    assert got.other_channels == {other: len(bus0)}
    assert len(got.frames) == len(bus1)
    assert np.array_equal(got.frames.data, bus1.data)
    assert len(got.motors) == N
    np.testing.assert_allclose(got.motors.current_left, 30.0, atol=0.1)
    got0 = read_can_log(path, _on(vehicle, "can0"))
    assert np.array_equal(got0.frames.data, bus0.data) and len(got0.motors) == N
    np.testing.assert_allclose(got0.motors.current_left, 10.0, atol=0.1)


def test_a_log_of_two_channels_without_can_channel_among_them_is_refused(tmp_path, vehicle):
    path = tmp_path / "two.log"
    _two_bus_log(vehicle, path)
    with pytest.raises(RecordingError) as info:
        read_can_log(path, _on(vehicle, "vcan7"))
    text = str(info.value)
    assert "\n" not in text and "2 channels (can0, can1)" in text and "'vcan7'" in text
    # read without a channel: every frame (the reader's own view of the log)
    assert len(read_can_frames(path).frames) == 2 * len(_frames(vehicle, 1.0))


def test_a_log_of_one_channel_is_read_whole_whatever_its_name(tmp_path, vehicle) -> None:
    frames = _frames(vehicle, 10.0)
    path = write_can_log(tmp_path / "one.log", frames)  # on can0
    got = read_can_log(path, _on(vehicle, "tracksense0"))
    assert len(got.frames) == len(frames) and got.other_channels == {}
    assert got.frames.channel == "can0"


def _message_of(vehicle, role: str):
    return resolve_roles(vehicle, load_dbc(vehicle.dbc_path()))[role][0]


def test_a_mapped_message_without_frames_is_refused_naming_it(tmp_path, vehicle) -> None:
    frames = _frames(vehicle, 10.0)
    right = _message_of(vehicle, "current_right")
    keep = np.flatnonzero(frames.arbitration_id != right.frame_id)
    path = write_can_log(tmp_path / "left.log", slice_block(frames, keep))
    with pytest.raises(RecordingError) as info:
        read_can_log(path, vehicle)
    text = str(info.value)
    assert "\n" not in text and f"DBC message {right.name} (id 0x{right.frame_id:x})" in text
    assert "current_right" in text and "has no frame in the log" in text
    assert "map the role" in text


def test_a_mapped_message_of_undecodable_frames_is_refused_with_their_count(tmp_path, vehicle):
    frames = _frames(vehicle, 10.0)
    right = _message_of(vehicle, "current_right")
    mine = frames.arbitration_id == right.frame_id
    short = CanFrameBlock(
        frames.t_ns, frames.arbitration_id, frames.is_extended,
        np.where(mine, 2, frames.dlc).astype(np.uint8), frames.data,
    )  # fmt: skip
    path = write_can_log(tmp_path / "short.log", short)
    with pytest.raises(RecordingError) as info:
        read_can_log(path, vehicle)
    text = str(info.value)
    n = int(mine.sum())
    assert "\n" not in text and f"has {n} frames, all undecodable ({n} decode errors" in text
    # a few short frames: read, the rest decoded, the count kept
    few = mine & (np.cumsum(mine) <= 5)
    short.dlc = np.where(few, 2, frames.dlc).astype(np.uint8)
    got = read_can_log(write_can_log(tmp_path / "few.log", short), vehicle)
    assert got.decode_errors == 5
    assert np.isfinite(got.motors.current_right).sum() == N - 5
    assert len(MotorDecoder(vehicle).decode_frames(frames)) == N


def test_an_optional_role_without_frames_stays_nan_with_a_warning(tmp_path, vehicle) -> None:
    """Review drv 3: voltage (used by no feature) mapped to a message the log lacks: the
    log imports, every motor sample kept, voltage NaN, one note naming the message."""
    signals = dict(vehicle.can.signals, voltage="TerrainStatus.Confidence")
    other = dataclasses.replace(vehicle, can=dataclasses.replace(vehicle.can, signals=signals))
    frames = _frames(vehicle, 10.0)
    got = read_can_log(write_can_log(tmp_path / "novolt.log", frames), other)
    assert len(got.motors) == N and np.isnan(got.motors.voltage).all()
    assert np.isfinite(got.motors.current_left).all()
    assert len(got.role_notes) == 1
    note = got.role_notes[0]
    assert "TerrainStatus" in note and "voltage" in note and "has no frame in the log" in note
    assert read_can_log(write_can_log(tmp_path / "full.log", frames), vehicle).role_notes == []


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".trc"])
def test_a_numbered_log_matches_interface_names_only(tmp_path, vehicle, suffix) -> None:
    """Review drv 8: a name that is not an interface's (tracksense0) matches no numbered
    channel, as it matches no candump one; the refusal names the file's own numbers."""
    path = tmp_path / f"two{suffix}"
    _two_bus_log(vehicle, path)
    with pytest.raises(RecordingError) as info:
        read_can_log(path, _on(vehicle, "tracksense0"))
    text = str(info.value)
    assert "\n" not in text and "2 channels (1, 2)" in text and "'tracksense0'" in text
    got = read_can_log(path, _on(vehicle, "vcan1"))
    np.testing.assert_allclose(got.motors.current_left, 30.0, atol=0.1)
