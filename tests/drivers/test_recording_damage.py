"""Damaged, hostile and odd recordings through the streaming reader (real MCAP files)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from recording_factory import (
    HALF_S,
    IMU_N,
    MOTOR_N,
    T0,
    chunk_offsets,
    flip,
    twenty_chunks,
    write_blocks,
)

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.recovery import inspect_recording, recover_recording
from tracksense.drivers.recording.schemas import message_class
from tracksense.drivers.recording.stream import RecordingStream
from tracksense.errors import RecordingError


@pytest.fixture()
def damaged(tmp_path: Path, vehicle) -> tuple[Path, int]:
    """A 20 s, 20-chunk recording with one byte flipped inside chunk 3; its IMU count."""
    path = tmp_path / "damaged.mcap"
    twenty_chunks(path, vehicle)
    offsets = chunk_offsets(path)
    assert len(offsets) == 20
    start, length = offsets[2]
    flip(path, start + length // 2)
    return path, 40 * IMU_N


def test_one_flipped_byte_costs_one_chunk(damaged: tuple[Path, int]):
    path, total = damaged
    warnings: list[str] = []
    rec = read_recording(path)
    assert rec.finished
    assert len(rec.imu) >= 0.95 * total and len(rec.imu) == total - 2 * IMU_N
    assert len(rec.motors) == 38 * MOTOR_N
    assert any("chunk 3 damaged (2.000-2.500 s)" in w for w in rec.warnings), rec.warnings
    # the gap is where the chunk was: 2.0 s .. 3.0 s has no sample
    t = rec.imu["t"].to_numpy()
    assert not ((t >= 2.0) & (t < 3.0)).any() and (t >= 3.0).sum() == 34 * IMU_N
    stream = RecordingStream(path, on_warning=warnings.append)
    assert sum(len(c.blocks[topics.TOPIC_IMU][0]) for c in stream) == len(rec.imu)
    assert len(warnings) == 1 and "skipped" in warnings[0]


def test_inspect_says_finished_with_damage(damaged: tuple[Path, int]):
    path, _ = damaged
    report = inspect_recording(path)
    assert report.finished and report.chunks == 19
    assert [d.number for d in report.damaged] == [3]
    assert report.state.startswith("finished, 1 damaged chunk (2.000-2.500 s")
    imu = next(s for s in report.streams if s.topic == topics.TOPIC_IMU)
    assert imu.samples == 38 * IMU_N and imu.gaps == 1 and imu.longest_gap_s > 1.0


def test_recover_keeps_every_intact_chunk(tmp_path: Path, damaged: tuple[Path, int]):
    path, total = damaged
    fixed = tmp_path / "fixed.mcap"
    report = recover_recording(path, fixed)
    assert report.finished and not report.damaged and report.chunks == 19
    again = read_recording(fixed)
    assert not again.warnings and len(again.imu) == total - 2 * IMU_N
    assert again.metadata["label"] == "sand" and again.vehicle() is not None


def test_unfinished_file_with_a_damaged_chunk(tmp_path: Path, vehicle):
    path = tmp_path / "r.mcap"
    twenty_chunks(path, vehicle)
    offsets = chunk_offsets(path)
    cut = tmp_path / "cut.mcap"
    data = bytearray(path.read_bytes()[: offsets[10][0] + 10])  # killed inside chunk 11
    start, length = offsets[2]
    data[start + length // 2] ^= 0x5A
    cut.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="unfinished"):
        read_recording(cut)
    partial = read_recording(cut, allow_unfinished=True)
    assert not partial.finished and len(partial.imu) == 9 * 2 * IMU_N
    report = inspect_recording(cut)
    assert not report.finished and [d.number for d in report.damaged] == [3]
    assert report.state.startswith("UNFINISHED, 1 damaged chunk")
    fixed = tmp_path / "fixed.mcap"
    recover_recording(cut, fixed)
    assert len(read_recording(fixed).imu) == len(partial.imu)


@pytest.mark.parametrize("tail", [b"\x00" * 5000, bytes(range(256)) * 20])
def test_bytes_after_a_finished_file_are_named_not_called_unfinished(
    tmp_path: Path, vehicle, tail: bytes
):
    """A finished recording with bytes appended (a copy gone wrong, a second writer) was
    refused as "unfinished ... the recorder was killed?"; the error now says where the
    complete file ends, and --recover writes a copy that reads as the original."""
    path = tmp_path / "r.mcap"
    twenty_chunks(path, vehicle)
    size = path.stat().st_size
    grown = tmp_path / "grown.mcap"
    grown.write_bytes(path.read_bytes() + tail)
    with pytest.raises(RecordingError) as err:
        read_recording(grown)
    text = str(err.value)
    assert f"ends at byte {size} and {len(tail)} more bytes follow" in text
    assert "unfinished" not in text and "--recover" in text
    fixed = tmp_path / "fixed.mcap"
    recover_recording(grown, fixed)
    assert len(read_recording(fixed).imu) == len(read_recording(path).imu)


@pytest.mark.parametrize("where", ["first opcode", "chunk index", "footer crc"])
def test_a_summary_failing_its_crc_is_damage_and_the_data_section_is_read(
    tmp_path: Path, vehicle, capsys, where: str
):
    """The footer's summary CRC is checked (the mcap readers do not): a flipped byte there
    used to pass `inspect` with exit 0, a flipped schema opcode silently dropping the record
    from the summary. inspect now exits 1 naming the CRC; extract reads every chunk from
    the data section with one warning, and gets the intact file's windows."""
    from mcap.stream_reader import StreamReader

    from tracksense.pipeline.cli import main

    path = tmp_path / "r.mcap"
    twenty_chunks(path, vehicle)
    with path.open("rb") as f:
        *_, footer = StreamReader(f).records
    start = footer.summary_start
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(path.read_bytes())
    at = {"first opcode": start, "chunk index": start + 200, "footer crc": -9}[where]
    flip(bad, at % bad.stat().st_size)
    assert main(["inspect", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the summary's CRC does not match its bytes" in err[0]
    got, want = read_recording(bad), read_recording(path)
    assert len(got.imu) == len(want.imu) == 40 * IMU_N and len(got.motors) == len(want.motors)
    assert any("every chunk read from the data section" in w for w in got.warnings)
    assert main(["inspect", str(path)]) == 0  # the intact file passes


def test_far_future_block_reads_in_memory_of_the_data(tmp_path: Path, vehicle):
    """A last block stamped 30 years later: arrays follow the data, not the span."""
    path = tmp_path / "future.mcap"
    thirty_years = 30 * 365 * 86400 * 10**9
    starts = [T0 + b * HALF_S for b in range(8)] + [T0 + thirty_years]
    write_blocks(path, vehicle, starts)
    rec = read_recording(path)
    assert len(rec.imu) == 9 * IMU_N and len(rec.motors) == 9 * MOTOR_N
    assert rec.duration_s > 9e8
    report = inspect_recording(path)
    imu = next(s for s in report.streams if s.topic == topics.TOPIC_IMU)
    assert imu.samples == 9 * IMU_N and imu.gaps == 1


def _motor_block_without(field: str, n: int = MOTOR_N) -> bytes:
    cls = message_class(topics.SCHEMA_MOTOR_BLOCK)
    m = cls()
    m.t_ns.extend((T0 + np.arange(n) * 10_000_000).tolist())
    for name in ("current_left", "current_right", "track_speed_left", "track_speed_right"):
        getattr(m, name).extend([1.0] * n)
    for name in ("sprocket_speed_left", "sprocket_speed_right", "voltage", "fault"):
        if name != field:
            getattr(m, name).extend([0] * n)
    return m.SerializeToString()


def _write_raw_messages(path: Path, messages: list[tuple[str, int, bytes]]) -> None:
    """Messages written with the mcap library directly (a file from another writer)."""
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=topics.PROFILE, library="test")
        w.add_metadata(topics.METADATA_RECORDING, {"label": "mud"})
        ids: dict[str, int] = {}
        for topic, t, data in messages:
            if topic not in ids:
                cls = message_class(topics.TOPIC_SCHEMAS[topic])
                sid = w.register_schema(
                    name=cls.DESCRIPTOR.full_name,
                    encoding="protobuf",
                    data=build_file_descriptor_set(cls).SerializeToString(),
                )
                ids[topic] = w.register_channel(topic, "protobuf", sid)
            w.add_message(ids[topic], log_time=t, data=data, publish_time=t)
        w.finish()


def test_motor_block_without_fault_column(tmp_path: Path):
    """docs/recording-format.md: absent columns are empty; the block still reads."""
    path = tmp_path / "nofault.mcap"
    _write_raw_messages(path, [(topics.TOPIC_MOTORS, T0, _motor_block_without("fault"))])
    rec = read_recording(path)
    assert len(rec.motors) == MOTOR_N
    assert rec.motors["fault"].isna().all() and (rec.motors["current_left"] == 1.0).all()


def test_column_of_the_wrong_length_is_damage(tmp_path: Path):
    cls = message_class(topics.SCHEMA_MOTOR_BLOCK)
    bad = cls.FromString(_motor_block_without("fault"))
    bad.voltage.append(1.0)  # one value more than t_ns
    good = _motor_block_without("fault")
    path = tmp_path / "bad.mcap"
    _write_raw_messages(
        path, [(topics.TOPIC_MOTORS, T0, bad.SerializeToString()), (topics.TOPIC_MOTORS, T0, good)]
    )
    rec = read_recording(path)  # one chunk holds both: the chunk is skipped, with a warning
    assert len(rec.motors) == 0 and any("undecodable message" in w for w in rec.warnings)


def test_time_going_backwards_is_reported_not_folded(tmp_path: Path, vehicle):
    """The host clock steps back 3 s after 5 s: the folded-in samples are dropped, said."""
    path = tmp_path / "back.mcap"
    starts = [T0 + b * HALF_S for b in range(10)] + [T0 + 2 * 10**9 + b * HALF_S for b in range(12)]
    write_blocks(path, vehicle, starts)
    rec = read_recording(path)
    t = rec.imu["t"].to_numpy()
    assert np.all(np.diff(t) > 0)  # runs forward
    # 5 s before the step; after it, only the samples later than those (5.0 s .. 8.0 s)
    assert len(rec.imu) == 10 * IMU_N + 6 * IMU_N
    assert any("/imu: time goes back 2.9975" in w for w in rec.warnings), rec.warnings
    report = inspect_recording(path)
    imu = next(s for s in report.streams if s.topic == topics.TOPIC_IMU)
    assert imu.backwards == 1 and imu.longest_back_s == pytest.approx(3.0, abs=0.01)


def test_foreign_mcap_without_tracksense_streams_is_refused(tmp_path: Path):
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="other")
        cid = w.register_channel("/chatter", "json", 0)
        w.add_message(cid, log_time=T0, data=b"{}", publish_time=T0)
        w.finish()
    with pytest.raises(RecordingError, match="without tracksense streams"):
        read_recording(path)


@pytest.mark.parametrize("where", ["length", "opcode"])
def test_unfinished_file_resyncs_after_an_unframable_record(tmp_path: Path, vehicle, where):
    """A damaged record header (length or opcode of chunk 3) in a file without summary:
    the walk finds the next chunk header and reads every chunk after it."""
    path = tmp_path / "r.mcap"
    twenty_chunks(path, vehicle)
    offsets = chunk_offsets(path)
    data = bytearray(path.read_bytes()[: offsets[15][0]])  # killed before chunk 16
    start, _ = offsets[2]
    if where == "length":
        data[start + 4] ^= 0x10  # the record claims ~1 TiB: cannot be framed
    else:
        data[start] = 0x7F  # an unknown opcode: skipped by its (intact) length
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data))
    rec = read_recording(cut, allow_unfinished=True)
    assert len(rec.imu) == 14 * 2 * IMU_N  # chunks 1-2 and 4-15
    report = inspect_recording(cut)
    assert not report.finished and report.chunks == 14
    if where == "length":
        assert [d.number for d in report.damaged] == [3]
        assert report.damaged[0].start_s == pytest.approx(1.5)
