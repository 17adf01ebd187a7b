"""Terrain segments: a CSV of ``t_start,t_end,label`` rows, written as label messages.

A segments file says which terrain the vehicle was on when, in seconds from the recording
start (its first IMU or motor sample, the origin every reader uses)::

    t_start,t_end,label
    0,42.5,asphalt
    42.5,90,gravel

A recording's **duration** is, everywhere (``inspect``, ``label``,
``read_recording().duration_s``), from its origin to the end of its data: the latest IMU or
motor stream's last sample plus one mean sample period of that stream (N samples at period T
stand for N T seconds: a 60 s run at 100 Hz is 6000 samples, 0-59.99 s, and lasts 60 s);
:func:`stream_end_ns` is that end. A segment may end at the duration, not after it.

The header is required (columns in any order; further columns, e.g. notes, are ignored).
Rows are sorted by time, do not overlap, have finite times with ``0 <= t_start < t_end``
and a non-empty label; anything else is refused with one line naming the row.

In a recording the segments become ``/terrain/label`` messages: the segment's label at its
``t_start``, and a **gap marker** (a label message with the empty label ``""``) wherever the
segments leave time uncovered: at the recording start when the first segment begins later,
between two segments that do not touch, and at the end of the last segment when data follows
it (a remainder holding no sample, i.e. shorter than one sample period, is no gap). A gap means *no
terrain known*: windows in a gap get no label (``""``, left out of training and scoring), and
windows overlapping a gap and a segment are marked as spanning a change
(:mod:`tracksense.features.labels`).
"""

from __future__ import annotations

import collections
import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from tracksense.class_labels import label_problem
from tracksense.errors import TracksenseError
from tracksense.inputs import plain_float, regular_file

__all__ = [
    "GAP_LABEL",
    "SEGMENTS_SOURCE",
    "LabelledCopy",
    "RecordingSpan",
    "Segment",
    "SegmentsError",
    "check_segments_within",
    "label_recording",
    "read_segments",
    "recording_span",
    "segment_label_messages",
    "stream_end_ns",
    "stream_end_s",
    "write_segments",
]

COLUMNS = ("t_start", "t_end", "label")
GAP_LABEL = ""  # the label of a gap marker: no terrain known from its time on
SEGMENTS_SOURCE = "segments"  # TerrainLabel.source of the messages written from a CSV
# A segments CSV is a few lines per run; a file this large is not one (a wrong path).
MAX_BYTES = 16 * 1024 * 1024


class SegmentsError(TracksenseError):
    """A segments CSV that cannot be used (one line naming the file and the row)."""


@dataclass(frozen=True)
class Segment:
    """The terrain ``label`` from ``t_start`` to ``t_end`` [s from the recording start)."""

    t_start: float
    t_end: float
    label: str


class LabelSink(Protocol):
    """What :func:`write_segments` writes into (a :class:`~.writer.RecordingWriter`)."""

    def write_label(self, t_ns: int, label: str, source: str = ...) -> None: ...


def _text(path: Path) -> str:
    regular_file(path, "segments file", SegmentsError)  # a FIFO would block the read
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise SegmentsError(f"{path}: {size} bytes, too large for a segments CSV")
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise SegmentsError(f"{path}: no such segments file") from err
    except IsADirectoryError as err:
        raise SegmentsError(f"{path}: is a directory, expected a segments CSV") from err
    except OSError as err:
        raise SegmentsError(f"{path}: cannot read: {err.strerror}") from err
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise SegmentsError(
            f"{path}: not a UTF-8 text CSV (byte 0x{data[err.start]:02x} at offset {err.start})"
        ) from err
    if "\x00" in text:
        raise SegmentsError(f"{path}: not a text CSV (NUL byte at offset {text.index(chr(0))})")
    return text


def _time(path: Path, line: int, name: str, text: str) -> float:
    try:
        value = plain_float(text)  # not float()'s 1_0 (10) or non-ASCII digits
    except ValueError:
        raise SegmentsError(
            f"{path}: line {line}: {name} {text.strip()[:20]!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise SegmentsError(f"{path}: line {line}: {name} {text.strip()!r} is not finite")
    return value


def read_segments(path: str | Path) -> list[Segment]:
    """The segments of a ``t_start,t_end,label`` CSV, validated.

    Raises
    ------
    SegmentsError
        One line naming the file and the row (its line number): no header, a missing
        column, a row with too few fields, a time that is not a finite number, a negative
        ``t_start``, ``t_start >= t_end``, an empty label, rows out of order or overlapping,
        no row at all, bytes that are not UTF-8 text.
    """
    p = Path(path)
    reader = csv.reader(io.StringIO(_text(p), newline=""))
    try:
        header = next((row for row in reader if any(c.strip() for c in row)), None)
        if header is None:
            raise SegmentsError(f"{p}: empty, expected a header line t_start,t_end,label")
        names = [c.strip().lower() for c in header]
        missing = [c for c in COLUMNS if c not in names]
        if missing:
            raise SegmentsError(
                f"{p}: line {reader.line_num}: header {','.join(header)[:60]!r} lacks "
                f"{', '.join(missing)} (expected t_start,t_end,label)"
            )
        at = {c: names.index(c) for c in COLUMNS}
        out: list[Segment] = []
        for row in reader:
            line = reader.line_num
            if not any(c.strip() for c in row):
                continue  # blank line
            if len(row) != len(names):  # too few, or one more than the header names
                raise SegmentsError(f"{p}: line {line}: {len(row)} fields, expected {len(names)}")
            a = _time(p, line, "t_start", row[at["t_start"]])
            b = _time(p, line, "t_end", row[at["t_end"]])
            label = row[at["label"]].strip()
            if a < 0:
                raise SegmentsError(f"{p}: line {line}: t_start {a:g} s is before the start")
            if not a < b:
                raise SegmentsError(f"{p}: line {line}: t_start {a:g} s is not before t_end {b:g}")
            if not label:
                raise SegmentsError(f"{p}: line {line}: empty label")
            if (problem := label_problem(label)) is not None:
                raise SegmentsError(f"{p}: line {line}: label {label!r} {problem}")
            if out and a < out[-1].t_start:
                raise SegmentsError(
                    f"{p}: line {line}: starts at {a:g} s, before the previous row "
                    f"({out[-1].t_start:g} s): rows must be sorted by time"
                )
            if out and a < out[-1].t_end:
                raise SegmentsError(
                    f"{p}: line {line}: starts at {a:g} s, inside the previous row "
                    f"({out[-1].t_start:g}-{out[-1].t_end:g} s): segments must not overlap"
                )
            out.append(Segment(a, b, label))
    except csv.Error as err:
        raise SegmentsError(f"{p}: line {reader.line_num}: not a CSV ({err})") from err
    if not out:
        raise SegmentsError(f"{p}: no segment after the header")
    return out


# Durations are quoted to the ms (inspect, this module's errors): a segment that ends at the
# quoted duration ends at the data's end, though the exact one may be a little short of it.
QUOTED_DECIMALS = 3


def check_segments_within(
    segments: Sequence[Segment], end_s: float, *, what: str = "the recording"
) -> None:
    """Refuse segments reaching past ``end_s`` [s from the start], the end of the data.

    Raises
    ------
    SegmentsError
        One line naming the first segment past the end, and the end.
    """
    limit = max(end_s, round(end_s, QUOTED_DECIMALS)) + 1e-9  # and float noise
    for k, seg in enumerate(segments):
        if seg.t_end > limit:
            raise SegmentsError(
                f"segment {k + 1} ({seg.label}, {seg.t_start:g}-{seg.t_end:g} s) ends after "
                f"{what} ({end_s:.3f} s of data)"
            )


def _ns(t_s: float) -> int:
    return round(t_s * 1e9)


def segment_label_messages(
    segments: Sequence[Segment], origin_ns: int, *, last_sample_ns: int | None = None
) -> list[tuple[int, str]]:
    """The label messages ``(t_ns, label)`` of ``segments``, gap markers included, in time
    order; ``origin_ns`` is the recording start (its first IMU or motor sample).

    With ``last_sample_ns`` (the recording's last IMU or motor sample), the gap marker after
    the last segment is written only when a sample lies at or after its end: a remainder with
    no sample in it (shorter than one sample period) labels nothing and is no gap.
    """
    out: list[tuple[int, str]] = []
    end = 0
    for seg in segments:
        a, b = _ns(seg.t_start), _ns(seg.t_end)
        if a > end:  # time no segment covers (before the first one, or between two)
            out.append((origin_ns + end, GAP_LABEL))
        out.append((origin_ns + a, seg.label))
        end = b
    if last_sample_ns is None or origin_ns + end <= last_sample_ns:
        out.append((origin_ns + end, GAP_LABEL))
    return out


def write_segments(
    writer: LabelSink,
    segments: Sequence[Segment],
    origin_ns: int,
    *,
    source: str = SEGMENTS_SOURCE,
) -> int:
    """Write ``segments`` as label messages (gap markers included) into ``writer``.

    ``origin_ns`` is the recording's first IMU or motor sample [ns] (the time the CSV's
    seconds count from). The messages may be written before, among or after the data: the
    readers order label messages by time. Returns the number of messages written.
    """
    messages = segment_label_messages(segments, origin_ns)
    for t_ns, label in messages:
        writer.write_label(t_ns, label, source=source)
    return len(messages)


# -- a labelled copy of a recording ----------------------------------------------------
METADATA_SEGMENTS = "tracksense.segments"  # metadata record of a copy labelled from a CSV


@dataclass(frozen=True)
class RecordingSpan:
    """A recording's time base: its origin (first IMU or motor sample), the end of its
    data (the last sample plus one mean sample period of its stream) and its last IMU or
    motor sample [ns]; ``duration_s`` is the module's duration (end - origin)."""

    origin_ns: int
    end_ns: int
    last_ns: int | None = None

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.origin_ns) / 1e9


def recording_span(path: str | Path) -> RecordingSpan:
    """Origin and end of a finished, intact tracksense recording (one streaming pass).

    Raises
    ------
    RecordingError
        Not a finished tracksense recording, a ROS 2 bag, damaged chunks, no IMU or motor
        sample (one line, naming what to do).
    """
    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.reader import open_stream
    from tracksense.drivers.recording.ros2 import is_ros2_bag
    from tracksense.drivers.recording.stream import require_tracksense
    from tracksense.errors import RecordingError

    if is_ros2_bag(path):
        raise RecordingError(
            f"{path}: a ROS 2 bag; label writes tracksense recordings (import it first)"
        )
    stream = open_stream(path, columns={t: () for t in topics.DECODED_TOPICS}, on_warning=_quiet)
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    count: dict[str, int] = {}
    for chunk in stream:
        for topic, (t, _cols) in chunk.blocks.items():
            if len(t):
                first.setdefault(topic, int(t[0]))
                last[topic] = int(t[-1])
                count[topic] = count.get(topic, 0) + len(t)
    require_tracksense(stream, allow_unfinished=False)
    damaged = len(stream.info.damaged) + len(stream.undecodable)
    if damaged:
        raise RecordingError(
            f"{path}: {damaged} damaged chunks; 'tracksense inspect --recover' writes an "
            "intact copy to label"
        )
    if not first:
        raise RecordingError(f"{path}: no IMU or motor sample, nothing to label")
    ends = [stream_end_ns(first[s], last[s], count[s]) for s in last]
    return RecordingSpan(
        origin_ns=min(first.values()), end_ns=max(ends), last_ns=max(last.values())
    )


def stream_end_ns(first_ns: int, last_ns: int, samples: int) -> int:
    """End of a stream's data [ns]: its last sample plus one mean sample period."""
    return last_ns + ((last_ns - first_ns) // (samples - 1) if samples > 1 else 0)


def stream_end_s(first_s: float, last_s: float, samples: int) -> float:
    """:func:`stream_end_ns` in seconds (for times already relative to the origin)."""
    return last_s + ((last_s - first_s) / (samples - 1) if samples > 1 else 0.0)


def _quiet(_line: str) -> None:
    """Warnings of the span pass: the copy does not judge the data, only its times."""


def _label_schema() -> tuple[str, str, bytes]:
    from mcap_protobuf.schema import build_file_descriptor_set

    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.schemas import message_class

    cls = message_class(topics.SCHEMA_LABEL)
    data = build_file_descriptor_set(cls).SerializeToString()
    return cls.DESCRIPTOR.full_name, topics.SCHEMA_ENCODING_PROTOBUF, data


@dataclass(frozen=True)
class LabelledCopy:
    """What :func:`label_recording` wrote."""

    path: Path
    segments: int
    messages: int  # label messages written, gap markers included
    gaps: int
    replaced: int  # label messages of the input left out
    duration_s: float


def _metadata(
    records: list[tuple[str, dict[str, str]]], segments: Sequence[Segment], extra: dict[str, str]
) -> list[tuple[str, dict[str, str]]]:
    """The input's metadata records, with the recording's ``label`` key made true for the
    segments (their one label, else none) and a record saying where the labels came from."""
    from tracksense.drivers.recording import topics

    names = {s.label for s in segments}
    out = []
    for name, record in records:
        record = dict(record)
        if name == topics.METADATA_RECORDING:
            record.pop(topics.META_LABEL, None)
            if len(names) == 1:
                record[topics.META_LABEL] = next(iter(names))
        if name != METADATA_SEGMENTS:
            out.append((name, record))
    return [*out, (METADATA_SEGMENTS, extra)]


def label_recording(
    path: str | Path,
    segments: Sequence[Segment],
    out: str | Path,
    *,
    segments_file: str = "",
    span: RecordingSpan | None = None,
) -> LabelledCopy:
    """Copy a tracksense recording into ``out`` with ``segments`` as its label messages.

    Every schema, channel, message, metadata record and attachment is copied unchanged,
    chunk for chunk, except the ``/terrain/label`` messages: the input's are left out and
    the segments' written instead (``source="segments"``, gap markers included), in time
    order among the data. The ``tracksense`` metadata ``label`` becomes the segments' one
    label (removed when they hold several) and a ``tracksense.segments`` record names the
    CSV. ``out`` is written to a temporary file beside it and renamed when complete, so a
    failure leaves no half file; the input is only read.

    Raises
    ------
    RecordingError
        ``out`` is the input, the input is not an intact finished tracksense recording.
    SegmentsError
        A segment ends after the data.
    """
    import os

    from tracksense.drivers.recording.writer import file_digest
    from tracksense.errors import RecordingError

    src, dst = Path(path), Path(out)
    if dst.resolve() == src.resolve() or (dst.exists() and os.path.samefile(dst, src)):
        raise RecordingError(f"{dst}: label writes a new file, not over its input")
    span = span or recording_span(src)
    check_segments_within(segments, span.duration_s, what=str(src))
    messages = segment_label_messages(segments, span.origin_ns, last_sample_ns=span.last_ns)
    extra = {
        "file": Path(segments_file).name if segments_file else "",
        "digest": file_digest(segments_file) if segments_file else "",
        "segments": str(len(segments)),
        "labelled_from": src.name,
    }
    tmp = dst.with_name(f".{dst.name}.part")
    try:
        replaced = _copy(src, tmp, messages, segments, extra)
        os.replace(tmp, dst)
    except OSError as err:
        raise RecordingError(f"{dst}: cannot write: {err.strerror}") from err
    finally:
        tmp.unlink(missing_ok=True)
    return LabelledCopy(
        path=dst,
        segments=len(segments),
        messages=len(messages),
        gaps=sum(1 for _, x in messages if x == GAP_LABEL),
        replaced=replaced,
        duration_s=span.duration_s,
    )


class _LabelledCopy:
    """The writer side of :func:`_copy`: channels registered on first use, the new labels
    written in time order between the input's messages."""

    def __init__(self, writer: Any, info: Any, labels: list[tuple[int, str]]) -> None:
        from tracksense.drivers.recording import topics
        from tracksense.drivers.recording.schemas import message_class

        self.writer = writer
        self.info = info
        self.labels = collections.deque(labels)
        self.label_cls = message_class(topics.SCHEMA_LABEL)
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.label_channel: list[int] = []
        self.sequence = 0

    def channel_id(self, cid: int) -> int:
        from tracksense.drivers.recording import topics

        if cid not in self.channel_ids:
            c = self.info.channels[cid]
            schemas = self.info.schemas
            if c.schema_id and c.schema_id not in self.schema_ids and c.schema_id in schemas:
                s = schemas[c.schema_id]
                self.schema_ids[c.schema_id] = self.writer.register_schema(
                    s.name, s.encoding, s.data
                )
            self.channel_ids[cid] = self.writer.register_channel(
                topic=c.topic,
                message_encoding=c.message_encoding,
                schema_id=self.schema_ids.get(c.schema_id, 0),
                metadata=dict(c.metadata),
            )
            if c.topic == topics.TOPIC_LABEL:
                self.label_channel.append(self.channel_ids[cid])
        return self.channel_ids[cid]

    def write_labels_until(self, t_ns: float) -> None:
        from tracksense.drivers.recording import topics

        labels, writer = self.labels, self.writer
        while labels and labels[0][0] <= t_ns:
            t, name = labels.popleft()
            if not self.label_channel:
                name_, encoding, data = _label_schema()
                sid = writer.register_schema(name_, encoding, data)
                self.label_channel.append(
                    writer.register_channel(
                        topics.TOPIC_LABEL, topics.MESSAGE_ENCODING_PROTOBUF, sid
                    )
                )
            msg = self.label_cls(t_ns=t, label=name, source=SEGMENTS_SOURCE)
            writer.add_message(
                channel_id=self.label_channel[0],
                log_time=t,
                data=msg.SerializeToString(),
                publish_time=t,
                sequence=self.sequence,
            )
            self.sequence += 1


def _copy(
    src: Path,
    tmp: Path,
    labels: list[tuple[int, str]],
    segments: Sequence[Segment],
    extra: dict[str, str],
) -> int:
    """Write the copy into ``tmp``; the number of the input's label messages left out."""
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.writer import CompressionType, Writer

    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.chunks import ChunkData, ChunkWalk
    from tracksense.errors import RecordingError

    with open(src, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        attachments = list(reader.iter_attachments())
    walk = ChunkWalk(src)
    info = walk.info
    replaced = 0
    with open(tmp, "wb") as sink:
        writer = Writer(sink, compression=CompressionType.ZSTD, chunk_size=64 * 1024 * 1024)
        writer.start(profile=header.profile, library=header.library)
        for name, record in _metadata(metadata, segments, extra):
            writer.add_metadata(name, record)
        for a in attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        out = _LabelledCopy(writer, info, labels)
        walk.read_summary()
        for sid in sorted(info.schemas):  # the summary's schemas and channels, in id order
            s = info.schemas[sid]  # (so a file numbered 1..n keeps its ids)
            out.schema_ids[sid] = writer.register_schema(s.name, s.encoding, s.data)
        for cid in sorted(info.channels):
            out.channel_id(cid)
        for chunk in walk:
            if not isinstance(chunk, ChunkData):
                raise RecordingError(f"{src}: chunk {chunk.span.number} damaged ({chunk.reason})")
            for rec in chunk.records:
                if not isinstance(rec, Message):
                    continue
                if info.channels[rec.channel_id].topic == topics.TOPIC_LABEL:
                    replaced += 1
                    continue
                out.write_labels_until(rec.log_time)  # a label first at a tie: it holds from t on
                writer.add_message(
                    channel_id=out.channel_id(rec.channel_id),
                    log_time=rec.log_time,
                    publish_time=rec.publish_time,
                    data=rec.data,
                    sequence=rec.sequence,
                )
            out.write_labels_until(chunk.span.end_ns)
            writer.flush()  # one chunk out for one chunk in
        out.write_labels_until(float("inf"))
        writer.finish()
    return replaced
