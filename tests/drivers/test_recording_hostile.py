"""Lying summaries, bombs, absurd times, foreign schemas: real MCAP files, byte surgery."""

from __future__ import annotations

import dataclasses
import inspect
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap import records as rec
from recording_factory import (
    HALF_S,
    IMU_N,
    MOTOR_N,
    T0,
    chunk_offsets,
    rewrite_summary,
    twenty_chunks,
    write_blocks,
)

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.chunks import (
    CHUNK_SIZE_LIMIT,
    WRITER_CHUNK_BYTES,
    check_mcap_file,
)
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.recovery import inspect_recording, recover_recording
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock, MotorBlock
from tracksense.errors import RecordingError

ALL_IMU = 40 * IMU_N  # samples of twenty_chunks' IMU stream


@pytest.fixture()
def base(tmp_path: Path, vehicle) -> Path:
    path = tmp_path / "base.mcap"
    twenty_chunks(path, vehicle)
    assert len(chunk_offsets(path)) == 20
    return path


def _first_chunk_indexes(n: int):
    def edit(summary: list) -> list:
        kept = [r for r in summary if isinstance(r, rec.ChunkIndex)][:n]
        return [r for r in summary if not isinstance(r, rec.ChunkIndex) or r in kept]

    return edit


def test_short_chunk_index_is_checked_against_the_statistics(tmp_path: Path, base: Path):
    """QA dmg 1: the index lists 3 of 20 intact chunks; every chunk is still read."""
    path = tmp_path / "short.mcap"
    rewrite_summary(base, path, _first_chunk_indexes(3))
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU and len(r.motors) == 40 * MOTOR_N
    assert any("lists 3 chunks, its statistics count 20" in w for w in r.warnings), r.warnings
    report = inspect_recording(path)
    assert report.finished and report.chunks == 20 and not report.damaged
    assert any("every chunk read from the data section" in n for n in report.notes)
    fixed = recover_recording(path, tmp_path / "fixed.mcap")
    assert fixed.chunks == 20 and len(read_recording(tmp_path / "fixed.mcap").imu) == ALL_IMU


def test_short_chunk_index_with_matching_statistics_is_caught_in_the_data(
    tmp_path: Path, base: Path
):
    """Statistics rewritten to agree with the short index: the data section says more."""

    def edit(summary: list) -> list:
        out = _first_chunk_indexes(3)(summary)
        return [
            dataclasses.replace(r, chunk_count=3) if isinstance(r, rec.Statistics) else r
            for r in out
        ]

    path = tmp_path / "short_stats.mcap"
    rewrite_summary(base, path, edit)
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU
    fourth = chunk_offsets(base)[3][0]
    assert any(f"does not list the chunk at byte {fourth}" in w for w in r.warnings), r.warnings


def test_chunk_listed_twice_is_read_once(tmp_path: Path, base: Path):
    """QA dmg 2b: chunk 5's index entry points at chunk 1: no chunk doubled or lost."""

    def edit(summary: list) -> list:
        idx = [r for r in summary if isinstance(r, rec.ChunkIndex)]
        first, fifth = idx[0], idx[4]
        moved = dataclasses.replace(
            fifth, chunk_start_offset=first.chunk_start_offset, chunk_length=first.chunk_length
        )
        return [moved if r is fifth else r for r in summary]

    path = tmp_path / "twice.mcap"
    rewrite_summary(base, path, edit)
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU and np.all(np.diff(r.imu["t"].to_numpy()) > 0)
    assert any("twice" in w for w in r.warnings), r.warnings
    assert recover_recording(path, tmp_path / "fixed.mcap").chunks == 20


def test_chunks_own_channels_win_over_the_summarys(tmp_path: Path, base: Path):
    """QA dmg 2a: the summary swaps the topics of /imu and /motors; the chunks are right."""
    swap = {topics.TOPIC_IMU: topics.TOPIC_MOTORS, topics.TOPIC_MOTORS: topics.TOPIC_IMU}

    def edit(summary: list) -> list:
        return [
            dataclasses.replace(r, topic=swap[r.topic])
            if isinstance(r, rec.Channel) and r.topic in swap
            else r
            for r in summary
        ]

    path = tmp_path / "swapped.mcap"
    rewrite_summary(base, path, edit)
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU and len(r.motors) == 40 * MOTOR_N
    assert any("the data section's is used" in w for w in r.warnings), r.warnings
    report = inspect_recording(path)
    assert not report.damaged and any("/imu" in n and "disagrees" in n for n in report.notes)
    assert recover_recording(path, tmp_path / "fixed.mcap").chunks == 20


def test_chunk_limit_follows_the_writer():
    default = inspect.signature(RecordingWriter).parameters["chunk_size"].default
    assert default == WRITER_CHUNK_BYTES
    assert WRITER_CHUNK_BYTES < CHUNK_SIZE_LIMIT <= 4 * WRITER_CHUNK_BYTES


def test_chunk_inflating_past_the_limit_is_skipped_not_inflated(tmp_path: Path, vehicle):
    """QA dmg 5: one /can/raw message of zeros inflating past the limit (a small file)."""
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    from tracksense.drivers.recording.schemas import message_class

    src = tmp_path / "src.mcap"
    write_blocks(src, vehicle, [T0 + b * HALF_S for b in range(6)])
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        msgs = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages()]
    big = message_class(topics.SCHEMA_CAN_BLOCK)(channel="can0", data=bytes(CHUNK_SIZE_LIMIT))
    at = len(msgs) // 2
    msgs.insert(at, (topics.TOPIC_CAN_RAW, msgs[at - 1][1], big.SerializeToString()))
    path = tmp_path / "bomb.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=20_000, compression=CompressionType.ZSTD)
        w.start(profile=topics.PROFILE, library="test")
        ids: dict[str, int] = {}
        for c in summary.channels.values():
            s = summary.schemas[c.schema_id]
            ids[c.topic] = w.register_channel(
                c.topic, c.message_encoding, w.register_schema(s.name, s.encoding, s.data)
            )
        cls = message_class(topics.SCHEMA_CAN_BLOCK)
        fds = build_file_descriptor_set(cls).SerializeToString()
        sid = w.register_schema(topics.SCHEMA_CAN_BLOCK, topics.SCHEMA_ENCODING_PROTOBUF, fds)
        ids[topics.TOPIC_CAN_RAW] = w.register_channel(topics.TOPIC_CAN_RAW, "protobuf", sid)
        for name, data in meta:
            w.add_metadata(name, data)
        for topic, t, data in msgs:
            w.add_message(ids[topic], t, data, t)
        w.finish()
    assert path.stat().st_size < CHUNK_SIZE_LIMIT // 100
    r = read_recording(path)
    lost = [w for w in r.warnings if "over the 32 MiB a chunk may hold" in w]
    assert len(lost) == 1 and "damaged (" in lost[0], r.warnings
    assert 0 < len(r.imu) < 6 * IMU_N  # the other chunks are read
    report = inspect_recording(path)
    assert len(report.damaged) == 1 and "not inflated" in report.damaged[0].reason


def test_lz4_chunks_still_read(tmp_path: Path, vehicle):
    path = tmp_path / "lz4.mcap"
    rng = np.random.default_rng(1)
    with RecordingWriter(path, vehicle=vehicle, compression="lz4") as w:
        t = T0 + np.arange(IMU_N) * 2_500_000
        acc = rng.normal(size=(IMU_N, 3))
        w.write_imu_block(ImuBlock(t_ns=t, acc=acc, gyro=acc))
    assert len(read_recording(path).imu) == IMU_N


def _imu_with_times(path: Path, vehicle, edit, blocks: int = 40) -> None:
    """twenty_chunks' layout, block ``b``'s IMU times passed through ``edit(b, t)``."""
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(blocks)], imu_times=edit)


@pytest.mark.parametrize("block", [0, 1, 39], ids=["mid-chunk", "chunk-end", "file-end"])
def test_one_absurd_time_costs_one_sample(tmp_path: Path, vehicle, block: int):
    """QA dmg 7: one IMU sample stamped INT64_MAX (the last of a block: inside a chunk, at a
    chunk's end, at the file's end) is dropped alone; the stream goes on."""

    def edit(b: int, t: np.ndarray) -> np.ndarray:
        if b == block:
            t = t.copy()
            t[-1] = np.iinfo(np.int64).max
        return t

    path = tmp_path / "far.mcap"
    _imu_with_times(path, vehicle, edit)
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU - 1, r.warnings
    assert r.imu["t"].max() < 21
    bad = [w for w in r.warnings if "1 sample stamped far from its neighbours" in w]
    assert len(bad) == 1 and not any("goes back" in w for w in r.warnings), r.warnings
    report = inspect_recording(path)
    imu = next(s for s in report.streams if s.topic == topics.TOPIC_IMU)
    assert imu.samples == ALL_IMU - 1 and imu.backwards == 0
    assert any("/imu: 1 sample stamped far" in n for n in report.notes)


def test_a_small_jitter_back_is_still_a_step_back(tmp_path: Path, vehicle):
    """A sample 1 ms late (its successor earlier) is jitter, not an absurd time."""

    def edit(b: int, t: np.ndarray) -> np.ndarray:
        if b == 3:
            t = t.copy()
            t[100] += 4_000_000
        return t

    path = tmp_path / "jitter.mcap"
    _imu_with_times(path, vehicle, edit)
    r = read_recording(path)
    assert any("/imu: time goes back" in w for w in r.warnings)
    assert not any("stamped far" in w for w in r.warnings)


def _retyped(src: Path, dst: Path, schema_of: dict[str, str], encoding: str = "protobuf"):
    """``src`` rewritten with the mcap writer: the channels of ``schema_of``'s topics
    declare another schema, every channel ``encoding``; the messages as they were."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        msgs = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages()]
    by_name = {s.name: s for s in summary.schemas.values()}
    with open(dst, "wb") as f:
        w = Writer(f)
        w.start(profile=topics.PROFILE, library="test")
        ids: dict[str, int] = {}
        for c in summary.channels.values():
            s = by_name[schema_of.get(c.topic, summary.schemas[c.schema_id].name)]
            sid = w.register_schema(s.name, s.encoding, s.data)
            ids[c.topic] = w.register_channel(c.topic, encoding, sid)
        for name, data in meta:
            w.add_metadata(name, data)
        for topic, t, data in msgs:
            w.add_message(ids[topic], t, data, t)
        w.finish()


def test_channel_declaring_another_schema_is_refused_by_name(tmp_path: Path, base: Path):
    """QA dmg 10: /imu declares MotorBlock: refused, naming topic, schema and expected."""
    path = tmp_path / "retyped.mcap"
    _retyped(base, path, {topics.TOPIC_IMU: topics.SCHEMA_MOTOR_BLOCK})
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    text = str(err.value)
    assert "channel /imu declares schema tracksense.v1.MotorBlock" in text
    assert "tracksense writes tracksense.v1.ImuBlock" in text and "\n" not in text
    report = inspect_recording(path)  # inspect says it, and decodes nothing of it
    assert any("channel /imu declares" in n for n in report.notes)
    assert next(s for s in report.streams if s.topic == topics.TOPIC_IMU).samples == 0
    assert len(report.schema_mismatches) == 1 and "/imu" in report.schema_mismatches[0]
    from tracksense.pipeline.cli import main

    assert main(["inspect", str(path)]) == 1  # the CLI exits 1, as extract refuses it


def test_json_message_encoding_is_named(tmp_path: Path, base: Path):
    path = tmp_path / "json.mcap"
    _retyped(base, path, {}, encoding="json")
    with pytest.raises(RecordingError, match=r"\(json encoding\), tracksense writes"):
        read_recording(path)


@pytest.mark.parametrize("kind", ["fifo", "folder", "device"])
def test_only_regular_files_are_opened(tmp_path: Path, kind: str):
    """QA dmg 6: a FIFO would block the open: refused from its stat, in one line."""
    if kind == "fifo":
        path = tmp_path / "p.mcap"
        os.mkfifo(path)
        expect = "is a FIFO"
    elif kind == "folder":
        path = tmp_path / "d.mcap"
        path.mkdir()
        expect = "is a directory"
    else:
        path = Path("/dev/null")
        expect = "is a character device"
    with pytest.raises(RecordingError, match=f"{expect}, not a recording"):
        check_mcap_file(path)


@pytest.mark.parametrize("version", ["99", "1.5", ""])
def test_unknown_format_version_is_refused(tmp_path: Path, vehicle, version: str):
    """QA dmg 13: a format this reader does not know is refused, naming the version."""
    path = tmp_path / "v.mcap"
    with RecordingWriter(path, vehicle=vehicle, metadata={topics.META_FORMAT: version}) as w:
        acc = np.zeros((IMU_N, 3))
        w.write_imu_block(ImuBlock(t_ns=T0 + np.arange(IMU_N) * 2_500_000, acc=acc, gyro=acc))
    with pytest.raises(RecordingError, match=f"format_version '?{version}'?"):
        read_recording(path)
    with pytest.raises(RecordingError, match="format_version"):
        inspect_recording(path)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    block=st.integers(0, 7),
    sample=st.integers(0, IMU_N - 1),
    ahead_s=st.one_of(st.floats(100.0, 1e9), st.just(None)),
)
def test_property_one_absurd_time_anywhere_costs_that_sample(
    tmp_path: Path, vehicle, block: int, sample: int, ahead_s: float | None
):
    """Any one IMU sample of an 8-block file stamped 100 s to INT64_MAX ahead (the first
    of a block, its message's log time, included): every other sample is read."""

    def edit(b: int, t: np.ndarray) -> np.ndarray:
        if b == block:
            t = t.copy()
            t[sample] = np.iinfo(np.int64).max if ahead_s is None else t[sample] + ahead_s * 1e9
        return t

    path = tmp_path / f"far_{block}_{sample}.mcap"
    _imu_with_times(path, vehicle, edit, blocks=8)
    r = read_recording(path)
    assert len(r.imu) == 8 * IMU_N - 1, r.warnings
    assert np.all(np.diff(r.imu["t"].to_numpy()) > 0) and r.imu["t"].max() < 5
    assert any("1 sample stamped far" in w for w in r.warnings), r.warnings


def test_statistics_message_counts_checked_against_the_chunks(tmp_path: Path, base: Path):
    """Statistics that claim one /imu message more than the (intact) chunks hold: said."""
    with open(base, "rb") as f:
        from mcap.reader import make_reader

        summary = make_reader(f).get_summary()
    imu = next(c.id for c in summary.channels.values() if c.topic == topics.TOPIC_IMU)

    def edit(records: list) -> list:
        out = []
        for r in records:
            if isinstance(r, rec.Statistics):
                counts = dict(r.channel_message_counts)
                counts[imu] += 1
                r = dataclasses.replace(r, channel_message_counts=counts)
            out.append(r)
        return out

    path = tmp_path / "counts.mcap"
    rewrite_summary(base, path, edit)
    r = read_recording(path)
    assert len(r.imu) == ALL_IMU
    said = [w for w in r.warnings if "statistics count" in w]
    assert said == [
        f"{path}: the summary's statistics count 41 messages on /imu, the chunks hold 40"
    ]
    assert not any("statistics count" in w for w in read_recording(base).warnings)


def test_lz4_chunk_inflating_past_its_stated_size_is_damage(tmp_path: Path, vehicle):
    """An lz4 chunk whose uncompressed size field says half of what its frame holds: the
    inflation stops at the stated size (the library's own call would go on), chunk skipped."""
    import struct

    path = tmp_path / "lz4.mcap"
    rng = np.random.default_rng(2)
    with RecordingWriter(path, vehicle=vehicle, compression="lz4") as w:
        for b in range(4):
            t = T0 + b * 2 * HALF_S + np.arange(IMU_N) * 2_500_000
            acc = rng.normal(size=(IMU_N, 3))
            w.write_imu_block(ImuBlock(t_ns=t, acc=acc, gyro=acc))
    offsets = chunk_offsets(path)
    assert len(offsets) == 4
    data = bytearray(path.read_bytes())
    at = offsets[1][0] + 9 + 16  # opcode, length, start and end times: the size field
    (size,) = struct.unpack_from("<Q", data, at)
    struct.pack_into("<Q", data, at, size // 2)
    path.write_bytes(bytes(data))
    r = read_recording(path)
    assert len(r.imu) == 3 * IMU_N
    assert any("chunk 2 damaged" in w and "lz4 data inflates past" in w for w in r.warnings)


def test_a_late_last_sample_in_a_chunk_of_one_block_per_topic_is_kept(tmp_path: Path, vehicle):
    """Review drv 4: three blocks (the last chunk holds one block per topic, its span ~0);
    the last motor block stamped at 0, 10 and 400 ms (the controller falls silent, one late
    frame, inside the block's 0.5 s) keeps all three samples, no warning."""
    path = tmp_path / "edge.mcap"
    rng = np.random.default_rng(0)
    with RecordingWriter(path, vehicle=vehicle, label="sand") as w:
        for b in range(3):
            start = T0 + b * 500_000_000
            acc = rng.normal(size=(200, 3)) + np.array([0, 0, 9.81])
            w.write_imu_block(ImuBlock(start + np.arange(200) * 2_500_000, acc, acc * 0.01))
            if b < 2:
                tm = start + np.arange(50) * 10_000_000
            else:
                tm = start + np.array([0, 10_000_000, 400_000_000])
            cur, sp = rng.normal(20, 1, size=len(tm)), np.full(len(tm), 6.8)
            w.write_motor_block(MotorBlock(tm, cur, cur, sp, sp, sp * 0.11, sp * 0.11, sp + 5))
    r = read_recording(path)
    assert len(r.motors) == 103 and not r.warnings, r.warnings
    assert r.motors["t"].max() == pytest.approx(1.4)


def test_an_untrusted_schema_name_is_cut_and_escaped_in_messages(tmp_path: Path):
    """Review drv 5: a schema named over two lines and 300 characters: the refusal and the
    note are one line, the name quoted and cut to 40 characters."""
    from mcap.writer import Writer

    path = tmp_path / "evil.mcap"
    evil = "Evil\nSchema " + "x" * 300
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("tracksense", {"format_version": "1"})
        cid = w.register_channel(
            topics.TOPIC_IMU, "protobuf", w.register_schema(evil, "protobuf", b"")
        )
        for i in range(10):
            w.add_message(cid, log_time=i * 10**8, data=b"", publish_time=i * 10**8)
        w.finish()
    with pytest.raises(RecordingError) as err:
        read_recording(path)
    text = str(err.value)
    assert "\n" not in text and repr(evil[:40]) in text and "x" * 41 not in text, text
    notes = [n for n in inspect_recording(path).notes if "declares schema" in n]
    assert len(notes) == 1 and "\n" not in notes[0] and repr(evil[:40]) in notes[0]
