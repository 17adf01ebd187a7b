"""A recording read chunk by chunk: decoded column blocks in bounded memory.

:class:`RecordingStream` walks the chunks of a file (:class:`ChunkWalk`), decodes each
intact chunk's blocks to numpy columns and hands them over one chunk at a time. A chunk
that fails its CRC, its decompression or the decoding of any of its messages is skipped
whole, with a warning naming its time range: its streams show a gap there. Time that goes
backwards within a decoded stream is reported (a warning naming the stream, where, and by
how much) and the samples not later than what was already read are dropped, so every
stream handed on runs forward; nothing is re-sorted.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.blocks import BLOCK_S
from tracksense.drivers.recording.chunks import (
    ChunkData,
    ChunkWalk,
    DamagedChunk,
    WalkInfo,
    shown_name,
)
from tracksense.drivers.recording.schemas import field_numbers, message_class
from tracksense.drivers.recording.wire import block_times, decode_block, decode_label, raw_block
from tracksense.errors import RecordingError

__all__ = [
    "IMU_FIELDS",
    "MOTOR_FIELDS",
    "Block",
    "DecodedChunk",
    "RecordingStream",
    "TimeStep",
    "check_format",
    "decoded_topics_expected",
    "join_blocks",
    "require_tracksense",
    "topics_with_messages",
    "with_origin",
]

log = logging.getLogger("tracksense.recording")

# protobuf field -> column name of the decoded streams
IMU_FIELDS = {
    "acc_x": "ax",
    "acc_y": "ay",
    "acc_z": "az",
    "gyro_x": "gx",
    "gyro_y": "gy",
    "gyro_z": "gz",
    "packet_counter": "packet_counter",
    "device_t_ns": "device_t_ns",
    "quat_w": "qw",
    "quat_x": "qx",
    "quat_y": "qy",
    "quat_z": "qz",
}
MOTOR_FIELDS = {
    "current_left": "current_left",
    "current_right": "current_right",
    "track_speed_left": "speed_left",
    "track_speed_right": "speed_right",
    "sprocket_speed_left": "sprocket_speed_left",
    "sprocket_speed_right": "sprocket_speed_right",
    "voltage": "voltage",
    "fault": "fault",
}
_FIELDS = {topics.TOPIC_IMU: IMU_FIELDS, topics.TOPIC_MOTORS: MOTOR_FIELDS}
MAX_WARNINGS = 20  # per stream object; the rest are counted in one last line
MAX_STEPS = 1000  # backwards steps kept as objects; all are counted
HOLD_CHUNKS = 8  # chunks held back at most while the origin is not known
_BLOCK_NS = round(BLOCK_S * 1e9)  # a stored block's span: its samples lie within it


@dataclass
class TimeStep:
    """Time going backwards in a stream: at ``at_ns`` the stream returned to ``to_ns``."""

    topic: str
    at_ns: int
    to_ns: int
    dropped: int  # samples not later than ``at_ns`` that followed, dropped


Block = tuple[np.ndarray, dict[str, np.ndarray]]  # time [ns] and columns of a stream


@dataclass
class DecodedChunk:
    """The decoded content of one intact chunk (streams run forward, see module notes).

    ``pieces`` holds each decoded stream's blocks as they were in the chunk's messages
    (read-only views of their bytes, in time order); :attr:`blocks` joins them into one
    block a stream, when first asked. A reader that joins many chunks' blocks itself
    (``extract``) takes the pieces and copies each sample once instead of twice.
    """

    number: int
    start_ns: int
    end_ns: int
    pieces: dict[str, list[Block]] = field(default_factory=dict)
    labels: list[tuple[int, str]] = field(default_factory=list)
    classifications: list[dict[str, Any]] = field(default_factory=list)
    raw: dict[str, list[Any]] = field(default_factory=dict)  # protobuf messages by topic
    log_times: dict[str, list[int]] = field(default_factory=dict)  # message times by topic
    raw_times: dict[str, list[np.ndarray]] = field(default_factory=dict)  # with ``times``
    raw_blocks: dict[str, list[Any]] = field(default_factory=dict)  # with ``raw_blocks``
    dropped: int = 0  # ImuBlock.dropped summed over the chunk
    records: list[Any] = field(default_factory=list)  # the chunk's MCAP records
    _joined: dict[str, Block] | None = field(default=None, repr=False, compare=False)

    @property
    def blocks(self) -> dict[str, Block]:
        """Topic -> (time [ns], columns) of the chunk's decoded streams, one block each."""
        if self._joined is None:
            self._joined = {topic: join_blocks(parts) for topic, parts in self.pieces.items()}
        return self._joined


def join_blocks(parts: list[Block]) -> Block:
    """One block of a stream's blocks in order (a copy: writable, and not holding on to the
    messages' bytes)."""
    t = np.concatenate([b[0] for b in parts])
    return t, {n: np.concatenate([b[1][n] for b in parts]) for n in parts[0][1]}


class RecordingStream:
    """A tracksense recording, decoded one chunk at a time.

    Parameters
    ----------
    path : str or Path
    raw : bool
        Decode the raw CAN and serial blocks too (protobuf messages in ``DecodedChunk.raw``).
    times : bool
        Slice the sample times of the raw blocks (``DecodedChunk.raw_times``).
    raw_blocks : bool
        Slice the raw CAN and serial blocks into numpy columns (``DecodedChunk.raw_blocks``:
        :class:`CanFrameBlock` / :class:`SerialBlock`, see :func:`.wire.raw_block`).
    columns : dict, optional
        Topic -> protobuf field names of the decoded columns wanted (default: all).
    on_warning : callable, optional
        Called with each warning line (default: the ``tracksense.recording`` logger).

    Attributes
    ----------
    info : WalkInfo
        Header, schemas, channels, metadata, state (complete after iteration).
    warnings : list of str
        Every warning line so far.
    counts : dict
        Messages per topic.
    first_ns, last_ns : dict
        Earliest and latest message log time per topic [ns].
    time_steps : list of TimeStep
        The backwards steps of the decoded streams (the first ``MAX_STEPS``).
    backwards : dict
        Topic -> [number of backwards steps, longest step ns].
    decode_errors : int
        Messages that failed to decode (their chunks were skipped).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        raw: bool = False,
        times: bool = False,
        raw_blocks: bool = False,
        columns: dict[str, Iterable[str]] | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.walk = ChunkWalk(path)
        self.info: WalkInfo = self.walk.info
        self.raw = raw
        self.times = times
        self.raw_blocks = raw_blocks
        self.columns = {t: frozenset(c) for t, c in (columns or {}).items()}
        self.on_warning = on_warning or log.warning
        self.warnings: list[str] = []
        self.counts: dict[str, int] = {}
        self.first_ns: dict[str, int] = {}
        self.last_ns: dict[str, int] = {}
        self.time_steps: list[TimeStep] = []  # the first MAX_STEPS
        self.backwards: dict[str, list[int]] = {}  # topic -> [steps, longest step ns]
        self.decode_errors = 0
        self.undecodable: list[tuple[int, int, int]] = []  # (chunk, start_ns, end_ns)
        self.foreign_encoding = ""  # message encoding of non-protobuf channels (a ROS 2 bag)
        self._max_t: dict[str, int] = {}
        self._notes_said = 0  # the walk's notes warned so far
        self._channel_ok: dict[int, bool] = {}  # channel id -> its schema is the topic's
        self.schema_mismatch: dict[str, str] = {}  # topic -> why its messages were skipped
        self.bad_times: dict[str, int] = {}  # topic -> samples dropped for an absurd time
        self._dropping: dict[str, TimeStep | None] = {}  # the step a stream is still inside
        # field numbers from the schema: the protobuf runtime (its descriptor pool ~2.5 MiB)
        # is loaded only for the messages decoded with it (classifications, raw blocks)
        self._dropped_field = field_numbers(topics.SCHEMA_IMU_BLOCK)["dropped"]
        label = field_numbers(topics.SCHEMA_LABEL)
        self._label_fields = label["t_ns"], label["label"]

    def warn(self, text: str) -> None:
        self.warnings.append(text)
        if len(self.warnings) <= MAX_WARNINGS:
            self.on_warning(text)

    def seconds(self, t_ns: int) -> float:
        """``t_ns`` in seconds from the earliest message of the file."""
        return (t_ns - (self.info.origin_ns or 0)) / 1e9

    def __iter__(self) -> Iterator[DecodedChunk]:
        info = self.walk.read_summary()
        check_format(self.path, info)
        if info.index_note:
            self.warn(f"{self.path}: {info.index_note}; every chunk read from the data section")
        for item in self.walk:
            while self._notes_said < len(info.notes):
                self.warn(f"{self.path}: {info.notes[self._notes_said]}")
                self._notes_said += 1
            if isinstance(item, DamagedChunk):
                self._damaged(item.span.number, item.span.start_ns, item.span.end_ns, item.reason)
                continue
            decoded = self._decode(item)
            if decoded is not None:
                yield decoded
        self._check_counts()
        if len(self.warnings) > MAX_WARNINGS:
            self.on_warning(f"{self.path}: {len(self.warnings) - MAX_WARNINGS} more warnings")

    def _check_counts(self) -> None:
        """Say where the chunks of an intact, indexed file hold other message counts than
        the summary's statistics (a summary that lies about what the data holds)."""
        info = self.info
        if not info.indexed or not info.message_counts or info.damaged or self.decode_errors:
            return
        expected: dict[str, int] = {}
        for cid, n in info.message_counts.items():
            channel = info.channels.get(cid)
            if channel is not None:
                expected[channel.topic] = expected.get(channel.topic, 0) + n
        for topic, n in sorted(expected.items()):
            found = self.counts.get(topic, 0)
            if found != n:
                self.warn(
                    f"{self.path}: the summary's statistics count {n} messages on {topic}, "
                    f"the chunks hold {found}"
                )

    def _damaged(self, number: int, start_ns: int, end_ns: int, reason: str) -> None:
        self.warn(
            f"{self.path}: chunk {number} damaged ({self.seconds(start_ns):.3f}-"
            f"{self.seconds(end_ns):.3f} s): {reason}; skipped, its streams have a gap there"
        )

    def _decode(self, chunk: ChunkData) -> DecodedChunk | None:
        from mcap import records as rec

        span = chunk.span
        out = DecodedChunk(span.number, span.start_ns, span.end_ns, records=chunk.records)
        parts: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]] = {}
        seen: dict[str, list[int]] = {}
        wanted = self.raw or self.raw_blocks or self.times
        skipped = () if wanted else topics.RAW_TOPICS
        try:
            for r in chunk.records:
                if not isinstance(r, rec.Message):
                    continue
                channel = self.info.channels.get(r.channel_id)
                if channel is None:
                    raise ValueError(f"message on unknown channel {r.channel_id}")
                topic = channel.topic
                seen.setdefault(topic, []).append(r.log_time)
                ok = self._channel_ok.get(r.channel_id)
                if ok is None:
                    ok = self._channel_ok[r.channel_id] = self._check_channel(channel)
                if not ok:  # another encoding (a ROS 2 bag) or not the topic's schema
                    continue
                if topic in skipped:  # raw blocks nobody asked for: counted, not decoded
                    continue
                self._decode_message(topic, r.data, out, parts)
        except Exception as err:  # protobuf DecodeError, ValueError and friends
            self.decode_errors += 1
            self.undecodable.append((span.number, span.start_ns, span.end_ns))
            self._damaged(span.number, span.start_ns, span.end_ns, f"undecodable message: {err}")
            return None
        out.log_times = seen
        for topic, times in seen.items():  # the chunk is good: count it
            self.counts[topic] = self.counts.get(topic, 0) + len(times)
            self.first_ns[topic] = min(self.first_ns.get(topic, times[0]), min(times))
            self.last_ns[topic] = max(self.last_ns.get(topic, times[0]), max(times))
        for topic, blocks in parts.items():
            chunk_ns = span.end_ns - span.start_ns
            blocks = self._drop_last_absurd(topic, blocks, chunk_ns, span.end_ns)
            if self._runs_on(topic, blocks):  # as nearly always: nothing to join or drop
                out.pieces[topic] = blocks
                continue
            kept = self._forward(topic, *self._drop_spikes(topic, *join_blocks(blocks), chunk_ns))
            if kept is not None:
                out.pieces[topic] = [kept]
        return out

    def _check_channel(self, channel: Any) -> bool:
        """Whether ``channel``'s messages are decoded: protobuf, by the schema tracksense
        writes for its topic. A topic of ours declared otherwise is skipped with a warning
        naming the schema found and the one expected (a ROS 2 bag's are foreign, said apart)."""
        encoding = channel.message_encoding
        expected = topics.TOPIC_SCHEMAS.get(channel.topic)
        schema = self.info.schemas.get(channel.schema_id)
        name = schema.name if schema is not None else "none"
        if encoding == topics.MESSAGE_ENCODING_PROTOBUF and expected in (None, name):
            return True
        if expected is None or encoding == topics.MESSAGE_ENCODING_CDR:
            self.foreign_encoding = encoding
            return False
        name, topic = shown_name(name), shown_name(channel.topic, 60)
        coded = shown_name(encoding, 20) or "no"
        why = (
            f"channel {topic} declares schema {name} ({coded} encoding), "
            f"tracksense writes {expected} (protobuf) there; its messages are not decoded"
        )
        self.schema_mismatch[channel.topic] = why
        self.warn(f"{self.path}: {why}")
        return False

    def _drop_last_absurd(
        self, topic: str, blocks: list[Block], chunk_ns: int, end_ns: int
    ) -> list[Block]:
        """``blocks`` without their last sample when it lies beyond the reach of
        :meth:`_drop_spikes` (it has no successor in the chunk to judge it by): further from
        the one before than the chunk's span plus the samples' nominal span, and further
        past the chunk's last block start (``end_ns``) than a block holds (a chunk of one
        block per topic has a span ~0: its block's own end is the bound).

        Checked on every chunk in O(1), before the running maximum could take it.
        """
        n = sum(len(b[0]) for b in blocks)
        tail = blocks[-1][0]
        if n < 3 or len(tail) < 2:
            return blocks
        first, before, last = int(blocks[0][0][0]), int(tail[-2]), int(tail[-1])
        # the sample period, from the step before (or the mean, if that step was the spike)
        period = max(before - int(tail[-3]) if len(tail) > 2 else 0, (before - first) // (n - 2))
        if last - before <= chunk_ns + period * n:
            return blocks
        if last - end_ns <= max(_BLOCK_NS, period * n) + period:
            return blocks
        keep = np.ones(n, bool)
        keep[-1] = False
        return [self._without(topic, *join_blocks(blocks), keep)]

    def _drop_spikes(
        self, topic: str, t: np.ndarray, cols: dict[str, np.ndarray], chunk_ns: int
    ) -> Block:
        """``t`` and ``cols`` without the samples whose time lies far ahead of their
        neighbours (one sample stamped INT64_MAX or years ahead), counted in one warning.

        Far: ahead of the sample after it by more than ``reach`` (the chunk's message time
        range plus the stream's nominal span in the chunk) while that sample still follows
        the one before (a real backwards step goes back to before its predecessor; a real
        gap is not followed by earlier samples). So judged, the bad sample never becomes the
        running maximum that every later sample would fall below.
        """
        if len(t) < 2:
            return t, cols
        tf = t.astype(np.float64)  # no int64 overflow in the differences
        steps = np.diff(tf)
        ahead = steps[steps > 0]
        reach = chunk_ns + (float(np.median(ahead)) * len(t) if len(ahead) else 0.0)
        prev = self._max_t.get(topic)
        lo = np.concatenate(([-np.inf if prev is None else float(prev)], tf[:-1]))
        hi = np.concatenate((tf[1:], [np.inf]))
        spike = (tf - hi > reach) & (hi > lo)
        return self._without(topic, t, cols, ~spike) if spike.any() else (t, cols)

    def _without(
        self, topic: str, t: np.ndarray, cols: dict[str, np.ndarray], keep: np.ndarray
    ) -> Block:
        bad = np.flatnonzero(~keep)
        self.bad_times[topic] = self.bad_times.get(topic, 0) + len(bad)
        one = len(bad) == 1
        self.warn(
            f"{self.path}: {topic}: {len(bad)} sample{'' if one else 's'} stamped far from "
            f"{'its' if one else 'their'} neighbours (first at "
            f"{self.seconds(int(t[bad[0]])):.3f} s) dropped as bad time stamps"
        )
        return t[keep], {name: c[keep] for name, c in cols.items()}

    def _runs_on(self, topic: str, blocks: list[Block]) -> bool:
        """Whether ``blocks`` run forward from what came before and no backwards step of
        ``topic`` is still being passed (then ``_max_t`` moves to their end)."""
        if self._dropping.get(topic) is not None:
            return False
        last = self._max_t.get(topic, np.iinfo(np.int64).min)
        t = blocks[0][0] if len(blocks) == 1 else np.concatenate([b[0] for b in blocks])
        if t[0] > last and (t[1:] > t[:-1]).all():
            self._max_t[topic] = int(t[-1])
            return True
        return False

    def _decode_message(
        self,
        topic: str,
        data: bytes,
        out: DecodedChunk,
        parts: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]],
    ) -> None:
        if topic in _FIELDS:
            varints: dict[int, int] = {}
            names = self.columns.get(topic)
            t, cols = decode_block(topics.TOPIC_SCHEMAS[topic], data, varints, names)
            out.dropped += varints.get(self._dropped_field, 0) if topic == topics.TOPIC_IMU else 0
            if len(t):
                parts.setdefault(topic, []).append((t, cols))
        elif topic == topics.TOPIC_LABEL:
            out.labels.append(decode_label(data, *self._label_fields))
        elif topic == topics.TOPIC_CLASSIFICATION:
            m = message_class(topics.SCHEMA_CLASSIFICATION).FromString(data)
            row = {"t_ns": m.t_ns, "label": m.label, "valid": m.valid, "reason": m.reason}
            row |= {f"p_{c}": p for c, p in zip(m.classes, m.probabilities, strict=False)}
            out.classifications.append(row)
        elif topic in topics.RAW_TOPICS:
            if self.raw:
                cls = message_class(topics.TOPIC_SCHEMAS[topic])
                out.raw.setdefault(topic, []).append(cls.FromString(data))
            if self.raw_blocks:
                out.raw_blocks.setdefault(topic, []).append(raw_block(topic, data))
            if self.times:
                t = block_times(topics.TOPIC_SCHEMAS[topic], data)
                if t is not None:
                    out.raw_times.setdefault(topic, []).append(t)

    def _forward(
        self, topic: str, t: np.ndarray, cols: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
        """Keep the samples later than every earlier one of ``topic``; report the others."""
        last = self._max_t.get(topic, np.iinfo(np.int64).min)
        if self._dropping.get(topic) is None and t[0] > last and (t[1:] > t[:-1]).all():
            self._max_t[topic] = int(t[-1])  # running forward, as nearly always
            return t, cols
        running = np.maximum.accumulate(np.concatenate(([last], t)))
        keep = t > running[:-1]
        self._max_t[topic] = int(running[-1])
        if not keep.all():
            dropping = self._dropping.get(topic)
            # a step starts where a dropped sample follows a kept one (or the stream's start)
            starts = np.flatnonzero(~keep & np.concatenate(([dropping is None], keep[:-1])))
            drops = np.flatnonzero(~keep)
            if dropping is not None:  # the step of the previous chunk goes on
                head = drops[drops < starts[0]] if len(starts) else drops
                dropping.dropped += int(head.size)
            ends = np.append(starts[1:], len(t))
            counts = np.searchsorted(drops, ends) - np.searchsorted(drops, starts)
            for i, n in zip(starts.tolist(), counts.tolist(), strict=True):
                step = TimeStep(topic, int(running[i]), int(t[i]), int(n))
                summary = self.backwards.setdefault(topic, [0, 0])
                summary[0] += 1
                summary[1] = max(summary[1], step.at_ns - step.to_ns)
                if len(self.time_steps) < MAX_STEPS:
                    self.time_steps.append(step)
                back = step.at_ns - step.to_ns  # 0: a time repeated (one stamp per burst)
                what = f"goes back {back / 1e9:.6f} s" if back else "repeats"
                self.warn(
                    f"{self.path}: {topic}: time {what} at {self.seconds(step.at_ns):.3f} s; "
                    "the samples until it passes that time again are dropped"
                )
                dropping = step
            self._dropping[topic] = dropping if not keep[-1] else None
        else:
            self._dropping[topic] = None
        if not keep.any():
            return None
        if keep.all():
            return t, cols
        return t[keep], {n: c[keep] for n, c in cols.items()}


def topics_with_messages(info: WalkInfo) -> set[str] | None:
    """Topics that hold messages per the summary statistics (None: no statistics)."""
    if not info.indexed or not info.message_counts:
        return None
    by_id = {c.id: c.topic for c in info.channels.values()}
    return {by_id[cid] for cid, n in info.message_counts.items() if n > 0 and cid in by_id}


def decoded_topics_expected(info: WalkInfo) -> set[str] | None:
    """Decoded topics with messages per the summary statistics (None: not known)."""
    found = topics_with_messages(info)
    return None if found is None else found & set(topics.DECODED_TOPICS)


def with_origin(stream: RecordingStream) -> Iterator[tuple[int | None, DecodedChunk]]:
    """Pair each chunk of ``stream`` with the recording's origin [ns]: the first sample of
    the decoded streams (the earlier of the IMU's and the motors'), as ``read_recording``.

    Chunks are held until every decoded stream the summary lists (both, without a summary)
    has shown its first sample (one chunk, for a recording whose streams start together),
    at most ``HOLD_CHUNKS`` chunks; chunks before any decoded sample come with ``None``.
    """
    want: set[str] | None = None
    first: dict[str, int] = {}
    held: list[DecodedChunk] = []
    origin: int | None = None
    for chunk in stream:
        if origin is not None:
            yield origin, chunk
            continue
        if want is None:  # the summary has been read once the first chunk is out
            want = decoded_topics_expected(stream.info) or set(topics.DECODED_TOPICS)
        for topic, parts in chunk.pieces.items():
            first.setdefault(topic, int(parts[0][0][0]))
        held.append(chunk)
        # a stream that has not begun within HOLD_CHUNKS chunks begins after the others
        # (chunks come in time order): the origin is already known
        if want <= set(first) or len(held) >= HOLD_CHUNKS:
            origin = min(first.values()) if first else None  # None: no decoded data yet
            for h in held:
                yield origin, h
            held = []
    origin = min(first.values()) if first else None
    for h in held:
        yield origin, h


def check_format(path: str | Path, info: WalkInfo) -> None:
    """Refuse a recording whose ``format_version`` this reader does not know (a newer one)."""
    version = info.metadata.get(topics.METADATA_RECORDING, {}).get(topics.META_FORMAT)
    if version is None:
        return
    known = int(topics.FORMAT_VERSION)
    try:
        number = int(version) if version.isascii() and version.isdigit() else -1
    except ValueError:
        number = -1
    if number > known:
        raise RecordingError(
            f"{path}: format_version {version[:20]} is newer than this reader knows "
            f"({topics.FORMAT_VERSION}): read it with the tracksense that wrote it"
        )
    if number < 1:
        raise RecordingError(
            f"{path}: format_version {version[:20]!r} is no version this reader knows "
            f"(it reads {topics.FORMAT_VERSION})"
        )


def require_tracksense(stream: RecordingStream, *, allow_unfinished: bool) -> None:
    """Refuse what the walk found unreadable, after the chunks were consumed."""
    info = stream.info
    check_format(stream.path, info)  # metadata met in the data section of an unfinished file
    for topic in topics.DECODED_TOPICS:
        if topic in stream.schema_mismatch:
            raise RecordingError(f"{stream.path}: {stream.schema_mismatch[topic]}")
    if info.error and not allow_unfinished:
        hint = "; 'tracksense inspect --recover' writes a finished copy" if info.chunks else ""
        raise RecordingError(f"{stream.path}: {info.error}{hint}")
    if not info.finished and not allow_unfinished:
        raise RecordingError(
            f"{stream.path}: unfinished recording (no summary; the recorder was killed?); "
            "'tracksense inspect --recover' writes a finished copy"
        )
    ours = any(topic in topics.TOPIC_SCHEMAS for topic in stream.counts)
    if topics.METADATA_RECORDING not in info.metadata and not ours:
        if info.damaged:
            raise RecordingError(
                f"{stream.path}: all {len(info.damaged)} chunks damaged, nothing readable"
            )
        raise RecordingError(f"{stream.path}: MCAP file without tracksense streams or metadata")
