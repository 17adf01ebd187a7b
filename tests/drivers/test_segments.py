"""Terrain segments: the CSV reader, the label messages and the labelled copy, read back
with the mcap library."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from tests.recording_factory import HALF_S, T0, write_blocks
from tracksense.drivers.recording import topics
from tracksense.drivers.recording.schemas import message_class
from tracksense.drivers.recording.segments import (
    GAP_LABEL,
    Segment,
    SegmentsError,
    label_recording,
    read_segments,
    recording_span,
    segment_label_messages,
    write_segments,
)
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.errors import RecordingError


def _csv(tmp_path: Path, text: str | bytes, name: str = "s.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def test_reads_rows_in_any_column_order_with_extra_columns_and_blank_lines(tmp_path):
    p = _csv(
        tmp_path,
        "\ufefflabel, t_start ,t_end,notes\nasphalt,0,10.5,dry\n\n gravel ,10.5,20,\n",
    )
    assert read_segments(p) == [Segment(0.0, 10.5, "asphalt"), Segment(10.5, 20.0, "gravel")]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0,10,asphalt\n10,20,gravel\n", "line 1: header"),  # no header
        ("t_start,t_end\n0,10\n", "lacks label"),
        ("t_start,t_end,label\n0,10,asphalt\n5,20,gravel\n", "line 3: starts at 5 s, inside"),
        ("t_start,t_end,label\nnan,10,asphalt\n", "line 2: t_start 'nan' is not finite"),
        ("t_start,t_end,label\n0,inf,asphalt\n", "line 2: t_end 'inf' is not finite"),
        ("t_start,t_end,label\n10,5,asphalt\n", "line 2: t_start 10 s is not before t_end 5"),
        ("t_start,t_end,label\n3,3,asphalt\n", "line 2: t_start 3 s is not before"),
        ("t_start,t_end,label\n10,20,a\n0,5,b\n", "line 3: starts at 0 s, before the previous"),
        ("t_start,t_end,label\n0,10,  \n", "line 2: empty label"),
        ("t_start,t_end,label\n-1,10,a\n", "line 2: t_start -1 s is before the start"),
        ("t_start,t_end,label\n0,ten,a\n", "line 2: t_end 'ten' is not a number"),
        ("t_start,t_end,label\n0,10\n", "line 2: 2 fields, expected 3"),
        ("t_start,t_end,label\n", "no segment after the header"),
        ("", "empty"),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\x00garbage", "not a UTF-8 text CSV"),
        (b"t_start,t_end,label\n0,1\x00,a\n", "NUL byte"),
    ],
)
def test_bad_csv_is_one_line_naming_the_row(tmp_path, text, expected):
    with pytest.raises(SegmentsError) as err:
        read_segments(_csv(tmp_path, text))
    line = str(err.value)
    assert expected in line and "\n" not in line and line.startswith(str(tmp_path / "s.csv"))


def test_missing_file_is_one_line(tmp_path):
    with pytest.raises(SegmentsError, match="no such segments file"):
        read_segments(tmp_path / "nope.csv")


def test_label_messages_mark_every_gap():
    segs = [Segment(2.0, 5.0, "a"), Segment(5.0, 8.0, "b"), Segment(9.0, 10.0, "a")]
    msgs = segment_label_messages(segs, origin_ns=1000)
    s = 1_000_000_000
    assert msgs == [
        (1000, GAP_LABEL),  # before the first segment
        (1000 + 2 * s, "a"),
        (1000 + 5 * s, "b"),  # touching segments: no gap between
        (1000 + 8 * s, GAP_LABEL),
        (1000 + 9 * s, "a"),
        (1000 + 10 * s, GAP_LABEL),  # after the last one
    ]


def _labels(path: Path) -> list[tuple[int, str, str]]:
    cls = message_class(topics.SCHEMA_LABEL)
    with open(path, "rb") as f:
        out = []
        for _schema, channel, message in make_reader(f).iter_messages(topics=[topics.TOPIC_LABEL]):
            assert channel.topic == topics.TOPIC_LABEL
            m = cls.FromString(message.data)
            assert m.t_ns == message.log_time
            out.append((m.t_ns, m.label, m.source))
    return out


def test_write_segments_into_a_recording_writer(tmp_path, vehicle):
    path = tmp_path / "w.mcap"
    with RecordingWriter(path, vehicle=vehicle) as w:
        n = write_segments(w, [Segment(0.0, 1.0, "sand")], origin_ns=T0)
    assert n == 2
    assert _labels(path) == [(T0, "sand", "segments"), (T0 + 10**9, "", "segments")]


def _messages(path: Path, skip: str = topics.TOPIC_LABEL) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _s, c, m in make_reader(f).iter_messages(log_time_order=False)
            if c.topic != skip
        ]


def test_labelled_copy_keeps_everything_else_and_leaves_the_input(tmp_path, vehicle):
    src = tmp_path / "run.mcap"
    write_blocks(src, vehicle, [T0 + b * HALF_S for b in range(8)], label="sand")  # 4 s
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    segs = [Segment(0.0, 1.5, "sand"), Segment(1.5, 3.0, "mud")]
    csv = _csv(tmp_path, "t_start,t_end,label\n0,1.5,sand\n1.5,3,mud\n")
    out = tmp_path / "run.labelled.mcap"
    done = label_recording(src, segs, out, segments_file=str(csv))
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest
    assert done.replaced == 1 and done.messages == 3 and done.gaps == 1
    assert _messages(out) == _messages(src)
    assert _labels(out) == [
        (T0, "sand", "segments"),
        (T0 + 1_500_000_000, "mud", "segments"),
        (T0 + 3_000_000_000, "", "segments"),
    ]
    with open(src, "rb") as f1, open(out, "rb") as f2:
        r1, r2 = make_reader(f1), make_reader(f2)
        meta1 = {m.name: dict(m.metadata) for m in r1.iter_metadata()}
        meta2 = {m.name: dict(m.metadata) for m in r2.iter_metadata()}
        s1, s2 = r1.get_summary(), r2.get_summary()
        assert r2.get_header().profile == r1.get_header().profile
    assert meta2["tracksense.vehicle"] == meta1["tracksense.vehicle"]
    assert "label" not in meta2["tracksense"]  # two labels now: no single run label
    assert meta2["tracksense"] == {k: v for k, v in meta1["tracksense"].items() if k != "label"}
    assert meta2["tracksense.segments"]["file"] == "s.csv"
    assert meta2["tracksense.segments"]["segments"] == "2"
    chan = {(c.topic, c.message_encoding) for c in s1.channels.values()}
    assert {(c.topic, c.message_encoding) for c in s2.channels.values()} == chan
    schemas = {s.name: s.data for s in s1.schemas.values()}
    assert {s.name: s.data for s in s2.schemas.values()} == schemas


def test_attachments_are_copied(tmp_path, vehicle):
    base = tmp_path / "base.mcap"
    write_blocks(base, vehicle, [T0 + b * HALF_S for b in range(4)])
    src = tmp_path / "att.mcap"
    with open(base, "rb") as f, open(src, "wb") as g:  # the same file plus an attachment
        r = make_reader(f)
        w = Writer(g)
        w.start(profile=r.get_header().profile, library="test")
        for m in r.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        w.add_attachment(1, 2, "notes.txt", "text/plain", b"terrain notes")
        sids: dict[int, int] = {}
        cids: dict[int, int] = {}
        for schema, channel, message in r.iter_messages():
            if schema.id not in sids:
                sids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in cids:
                cids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sids[schema.id]
                )
            w.add_message(cids[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    out = tmp_path / "att.labelled.mcap"
    label_recording(src, [Segment(0.0, 1.0, "sand")], out)
    with open(out, "rb") as f:
        got = [(a.name, a.media_type, a.data) for a in make_reader(f).iter_attachments()]
    assert got == [("notes.txt", "text/plain", b"terrain notes")]


def test_span_is_first_sample_to_last_plus_one_period(tmp_path, vehicle):
    src = tmp_path / "run.mcap"
    write_blocks(src, vehicle, [T0 + b * HALF_S for b in range(4)])  # 2 s of 400 / 100 Hz
    span = recording_span(src)
    assert span.origin_ns == T0
    assert span.end_ns == T0 + 2 * 10**9  # motors: last sample 1.99 s + 10 ms


def test_segment_past_the_end_is_refused_and_nothing_written(tmp_path, vehicle):
    src = tmp_path / "run.mcap"
    write_blocks(src, vehicle, [T0 + b * HALF_S for b in range(4)])
    out = tmp_path / "out.mcap"
    with pytest.raises(SegmentsError, match=r"segment 2 \(mud, 1-2.5 s\) ends after .*2.000 s"):
        label_recording(src, [Segment(0, 1, "sand"), Segment(1, 2.5, "mud")], out)
    assert not out.exists() and not list(tmp_path.glob(".*.part"))


def test_refuses_to_overwrite_its_input(tmp_path, vehicle):
    src = tmp_path / "run.mcap"
    write_blocks(src, vehicle, [T0 + b * HALF_S for b in range(2)])
    with pytest.raises(RecordingError, match="not over its input"):
        label_recording(src, [Segment(0, 0.5, "sand")], tmp_path / "." / "run.mcap")


def test_no_trailing_gap_when_no_sample_follows_the_last_segment():
    """QA 14: a remainder shorter than one sample period is no gap."""
    segs = [Segment(0.0, 1.0, "a"), Segment(1.0, 2.0, "b")]
    s = 1_000_000_000
    last = 1000 + 2 * s - 2_500_000  # the last sample, one period before the segments' end
    assert segment_label_messages(segs, 1000, last_sample_ns=last) == [
        (1000, "a"),
        (1000 + s, "b"),
    ]
    assert segment_label_messages(segs, 1000, last_sample_ns=1000 + 2 * s)[-1] == (
        1000 + 2 * s,
        GAP_LABEL,
    )  # a sample at the end: data follows, a gap
