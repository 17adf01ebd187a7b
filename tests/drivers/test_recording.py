from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.reader import read_raw_can, read_raw_serial, read_recording
from tracksense.drivers.recording.recovery import inspect_recording, recover_recording
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import CanFrame, CanFrameBlock, ImuBlock, MotorBlock, SerialBlock
from tracksense.errors import RecordingError

T0 = 1_700_000_000_000_000_000


def _write(path: Path, vehicle, seconds: int = 3, *, quaternion: bool = True) -> dict:
    rng = np.random.default_rng(0)
    truth: dict[str, list] = {"imu_t": [], "acc": [], "cur": []}
    with RecordingWriter(path, vehicle=vehicle, label="gravel", dbc_name="x.dbc") as w:
        for b in range(seconds * 2):
            ti = T0 + b * 500_000_000 + np.arange(200) * 2_500_000
            acc = rng.normal(size=(200, 3))
            quat = np.tile([1.0, 0, 0, 0], (200, 1)) if quaternion and b % 2 == 0 else None
            w.write_imu_block(
                ImuBlock(
                    t_ns=ti,
                    acc=acc,
                    gyro=acc * 0.1,
                    packet_counter=np.arange(200) + b * 200,
                    device_t_ns=ti,
                    quaternion=quat if quat is not None else np.zeros((0, 4)),
                )
            )
            tm = T0 + b * 500_000_000 + np.arange(50) * 10_000_000
            cur = rng.normal(20, 1, size=50)
            sp = np.full(50, 6.8)
            w.write_motor_block(MotorBlock(tm, cur, cur + 1, sp, sp, sp * 0.11, sp * 0.11, sp + 5))
            frames = [CanFrame(int(t), 0x101, bytes([1, 2, 3]), False, "vcan0") for t in tm]
            w.write_can_block(CanFrameBlock.from_frames(frames))
            w.write_serial_block(
                SerialBlock(ti[:2], np.array([3, 2], np.uint32), b"\xfa\xff\x30\xd1\x00")
            )
            truth["imu_t"].append(ti)
            truth["acc"].append(acc)
            truth["cur"].append(cur)
        w.write_classification(
            T0 + 10, label="gravel", classes=["gravel", "sand"], probabilities=[0.9, 0.1]
        )
    return {k: np.concatenate(v) for k, v in truth.items()}


def test_round_trip_with_read_recording(tmp_path: Path, vehicle):
    path = tmp_path / "r.mcap"
    truth = _write(path, vehicle)
    rec = read_recording(path)
    assert list(rec.imu.columns[:7]) == ["t", "ax", "ay", "az", "gx", "gy", "gz"]
    assert list(rec.motors.columns[:5]) == [
        "t",
        "current_left",
        "current_right",
        "speed_left",
        "speed_right",
    ]
    np.testing.assert_array_equal(rec.imu[["ax", "ay", "az"]].to_numpy(), truth["acc"])
    np.testing.assert_allclose(rec.imu["t"].to_numpy(), (truth["imu_t"] - T0) / 1e9)
    np.testing.assert_array_equal(rec.motors["current_left"].to_numpy(), truth["cur"])
    np.testing.assert_allclose(rec.motors["speed_left"], 6.8 * 0.11)
    # quaternion present in every other block: the others are NaN, rows stay aligned
    assert rec.imu["qw"].isna().sum() == len(rec.imu) // 2
    assert rec.label == "gravel" and rec.metadata["dbc_name"] == "x.dbc"
    assert rec.vehicle() == vehicle
    # last sample + one period (QA 14: the duration inspect and label quote)
    assert rec.start_ns == T0 and rec.duration_s == pytest.approx(3.0)
    assert rec.classifications["label"].tolist() == ["gravel"]
    raw = read_raw_can(path)
    assert len(raw) == 300 and raw.frames()[0].data == bytes([1, 2, 3])
    assert read_raw_serial(path).data.startswith(b"\xfa\xff\x30")


def test_plain_mcap_reader_decodes_every_channel(tmp_path: Path, vehicle):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "r.mcap"
    _write(path, vehicle, seconds=1)
    seen: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _msg, decoded in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == topics.TOPIC_IMU:
                assert len(decoded.acc_x) == 200
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == sum(seen.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(seen) == set(topics.TOPIC_SCHEMAS)
    assert meta[topics.METADATA_RECORDING]["label"] == "gravel"
    assert "[drivetrain]" in meta[topics.METADATA_VEHICLE]["toml"]


def test_chunks_hold_at_most_one_second(tmp_path: Path, vehicle):
    from mcap.reader import make_reader

    path = tmp_path / "r.mcap"
    _write(path, vehicle, seconds=4)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 4
    for ci in summary.chunk_indexes:
        assert ci.message_end_time - ci.message_start_time < 1_000_000_000


def test_truncated_file_keeps_complete_chunks(tmp_path: Path, vehicle):
    path = tmp_path / "r.mcap"
    _write(path, vehicle, seconds=4)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(RecordingError, match="--recover"):
        read_recording(cut)
    partial = read_recording(cut, allow_unfinished=True)
    assert not partial.finished and 1.0 <= partial.duration_s < 4.0
    report = inspect_recording(cut)
    assert not report.finished and report.chunks >= 1
    fixed = tmp_path / "fixed.mcap"
    recover_recording(cut, fixed)
    again = read_recording(fixed)
    assert again.finished and len(again.imu) == len(partial.imu)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "empty file"), (b"PK\x03\x04 not mcap", "not an MCAP file"), (b"\x89MCAP0\r\n", "ends")],
)
def test_bad_files_give_one_line_errors(tmp_path: Path, content: bytes, match: str):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(RecordingError, match=match) as err:
        read_recording(path)
    assert "\n" not in str(err.value)


def test_missing_file(tmp_path: Path):
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "nope.mcap")
