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
from tracksense.drivers.recording.chunks import ChunkData, ChunkWalk, DamagedChunk, WalkInfo
from tracksense.drivers.recording.schemas import field_numbers, message_class, wire_layout
from tracksense.drivers.samples import CanFrameBlock, SerialBlock
from tracksense.errors import RecordingError

__all__ = [
    "IMU_FIELDS",
    "MOTOR_FIELDS",
    "Block",
    "DecodedChunk",
    "RecordingStream",
    "TimeStep",
    "decode_block",
    "decoded_topics_expected",
    "join_blocks",
    "packed_slices",
    "raw_block",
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


def packed_slices(
    data: bytes, varints: dict[int, int] | None = None, fixed64: dict[int, bytes] | None = None
) -> dict[int, memoryview]:
    """Field number -> payload of every length-delimited field of a protobuf message.

    ``varints``, when given, receives field number -> value of the varint fields;
    ``fixed64`` field number -> the 8 bytes of the 64-bit fields.

    Raises
    ------
    ValueError
        The bytes are no well-formed protobuf message.
    """
    view = memoryview(data)
    return {num: view[a:b] for num, (a, b) in _fields(data, varints, fixed64).items()}


def _fields(
    data: bytes, varints: dict[int, int] | None = None, fixed64: dict[int, bytes] | None = None
) -> dict[int, tuple[int, int]]:
    """:func:`packed_slices` as (start, end) offsets of the payloads in ``data``."""
    out: dict[int, tuple[int, int]] = {}
    i, end = 0, len(data)
    try:
        while i < end:
            key = data[i]  # a field number below 16: a one-byte key, read here
            if key < 0x80:
                i += 1
            else:
                key, i = _varint(data, i)
            wire = key & 7
            if wire == 2:
                length = data[i]  # a column of up to 2047 bytes: its length in two
                if length < 0x80:
                    i += 1
                elif data[i + 1] < 0x80:
                    length = (length & 0x7F) | (data[i + 1] << 7)
                    i += 2
                else:
                    length, i = _varint(data, i)
                if i + length > end:
                    raise ValueError("length-delimited field runs past the message")
                out[key >> 3] = (i, i + length)
                i += length
            elif wire == 0:
                value, i = _varint(data, i)
                if varints is not None:
                    varints[key >> 3] = value
            elif wire == 1:
                if fixed64 is not None:
                    if i + 8 > end:
                        raise ValueError("message ends inside a field")
                    fixed64[key >> 3] = data[i : i + 8]
                i += 8
            elif wire == 5:
                i += 4
            else:
                raise ValueError(f"unsupported protobuf wire type {wire}")
    except IndexError as err:
        raise ValueError("message ends inside a field") from err
    if i != end:
        raise ValueError("message ends inside a field")
    return out


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if b < 0x80:
            return value, i
        if shift > 63:
            raise ValueError("varint longer than 10 bytes")


def decode_block(
    schema: str,
    data: bytes,
    varints: dict[int, int] | None = None,
    names: frozenset[str] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time [ns, int64] and float64 columns (by protobuf field name) of one block message
    (read-only views of ``data`` where its wire types are these).

    ``varints`` receives the block's varint fields (e.g. ``ImuBlock.dropped``); ``names``
    limits the columns converted (every column's length is checked all the same).

    A column absent from the block (empty, as the format allows) is NaN; a column whose
    length disagrees with the time column is damage.

    The blocks of a stream mostly have the same framing (keys, lengths, varints at the same
    places), so the columns' places found for one block are kept (:class:`_BlockPlan`) and
    reused for a block of the same length whose every byte outside the columns is the same:
    its parse would read exactly those bytes and find exactly those places.

    Raises
    ------
    ValueError
        Malformed message or inconsistent column lengths.
    """
    if names is not None and not isinstance(names, frozenset):
        names = frozenset(names)  # a key of the plans
    key = (schema, len(data), names)
    plan = _PLANS.get(key)
    if plan is None or plan.framing(data) != plan.expected:
        plan = _plan(schema, data, names)
        if len(_PLANS) >= _MAX_PLANS:
            _PLANS.clear()
        _PLANS[key] = plan
    if varints is not None:
        varints.update(plan.varints)
    n = plan.n
    # views of the message's bytes where the wire type is the column's (read-only; the
    # caller's concatenation of a chunk's blocks is the copy)
    t = np.frombuffer(data, _I64, n, plan.t_at) if n else np.zeros(0, np.int64)
    cols: dict[str, np.ndarray] = {}
    for name, at, dtype, f64 in plan.columns:
        if at < 0:
            cols[name] = np.full(n, np.nan)
        elif f64:
            cols[name] = np.frombuffer(data, dtype, n, at)
        else:
            cols[name] = np.frombuffer(data, dtype, n, at).astype(np.float64)
    return t, cols


@dataclass(frozen=True)
class _BlockPlan:
    """Where one framing of a block message holds its columns (see :func:`decode_block`)."""

    framing: Callable[[bytes], tuple[int, ...]]  # the bytes outside the columns' payloads
    expected: tuple[int, ...]
    n: int
    t_at: int
    columns: tuple[tuple[str, int, np.dtype, bool], ...]  # name, offset (-1: NaN), dtype, f64
    varints: dict[int, int]


_PLANS: dict[tuple[str, int, frozenset[str] | None], _BlockPlan] = {}
_MAX_PLANS = 64  # a few lengths per stream; more is damage or odd blocks, not worth keeping


def _plan(schema: str, data: bytes, names: frozenset[str] | None) -> _BlockPlan:
    import operator

    layout = _layout(schema)
    varints: dict[int, int] = {}
    at = _fields(data, varints)
    t_span = at.get(layout.time_field, (0, 0))
    n, rest = divmod(t_span[1] - t_span[0], 8)
    if rest:
        raise ValueError("time column is not a whole number of int64")
    cols: list[tuple[str, int, np.dtype, bool]] = []
    for num, (name, dtype) in layout.columns.items():
        a, b = at.get(num, (0, 0))
        wanted = names is None or name in names
        if b == a:
            if wanted:
                cols.append((name, -1, dtype, True))
        elif b - a != n * dtype.itemsize:
            raise ValueError(f"column {name} holds {(b - a) // dtype.itemsize} values, t {n}")
        elif wanted:
            cols.append((name, a, dtype, dtype == _F64))
    # every byte outside the payloads: keys, lengths, varints, fixed fields
    outside: list[int] = []
    i = 0
    for a, b in sorted(at.values()):
        outside.extend(range(i, a))
        i = b
    outside.extend(range(i, len(data)))
    if len(outside) >= 2:
        framing: Callable[[bytes], tuple[int, ...]] = operator.itemgetter(*outside)
    else:
        framing = lambda d, pos=tuple(outside): tuple(d[k] for k in pos)  # noqa: E731
    return _BlockPlan(framing, framing(data), n, t_span[0], tuple(cols), varints)


_I64 = np.dtype("<i8")
_F64 = np.dtype(np.float64)


# field numbers of the raw block schemas (schemas.py): CanFrameBlock, SerialBlock
_CAN_FIELDS = {"channel": 1, "t_ns": 2, "arbitration_id": 3, "is_extended": 4, "dlc": 5,
               "data": 6}  # fmt: skip
_SERIAL_FIELDS = {"port": 1, "t_ns": 2, "length": 3, "data": 4}


def raw_block(topic: str, data: bytes) -> CanFrameBlock | SerialBlock:
    """A raw CAN or serial block message as numpy columns, sliced from its wire bytes (the
    protobuf message decodes it where a packed varint column holds values over 127).

    Raises
    ------
    ValueError
        Malformed message, or columns of different lengths.
    """
    got = packed_slices(data)
    fields = _CAN_FIELDS if topic == topics.TOPIC_CAN_RAW else _SERIAL_FIELDS
    t_part = got.get(fields["t_ns"], memoryview(b""))
    if len(t_part) % 8:
        raise ValueError("time column is not a whole number of int64")
    t = np.frombuffer(t_part, "<i8").astype(np.int64)
    n = len(t)

    def small(name: str) -> np.ndarray | None:  # a packed varint column of values < 128
        part = got.get(fields[name], memoryview(b""))
        raw = np.frombuffer(part, np.uint8)
        return raw if len(raw) == n and not (raw & 0x80).any() else None

    text = bytes(got.get(1, b"")).decode("utf-8", "replace")
    payload = bytes(got.get(fields["data"], b""))
    if topic == topics.TOPIC_CAN_RAW:
        ext, dlc = small("is_extended"), small("dlc")
        arb = np.frombuffer(got.get(fields["arbitration_id"], memoryview(b"")), "<u4")
        if ext is None or dlc is None or len(arb) != n:
            m = message_class(topics.SCHEMA_CAN_BLOCK).FromString(data)
            ext, dlc = np.array(m.is_extended, np.uint8), np.array(m.dlc, np.uint32)
            arb = np.array(m.arbitration_id, np.uint32)
        if len(payload) != 8 * n or len(arb) != n or len(ext) != n or len(dlc) != n:
            raise ValueError(f"CAN block of {n} times holds {len(payload)} data bytes")
        return CanFrameBlock(
            t, arb.astype(np.uint32), ext.astype(np.bool_), dlc.astype(np.uint8),
            np.frombuffer(payload, np.uint8).reshape(n, 8), channel=text,
        )  # fmt: skip
    length = small("length")
    if length is None:
        length = np.array(message_class(topics.SCHEMA_SERIAL_BLOCK).FromString(data).length)
    if len(length) != n or int(length.sum(dtype=np.int64)) != len(payload):
        raise ValueError(f"serial block of {n} reads holds {len(payload)} bytes")
    return SerialBlock(t, length.astype(np.uint32), payload, port=text)


def _label(data: bytes, t_field: int, label_field: int) -> tuple[int, str]:
    """(t_ns, label) of a TerrainLabel message, as its protobuf class reads them (absent
    fields are 0 and ""; a label that is not UTF-8 is damage).

    Raises
    ------
    ValueError
        Malformed message.
    """
    fixed: dict[int, bytes] = {}
    got = packed_slices(data, fixed64=fixed)
    t = int.from_bytes(fixed.get(t_field, bytes(8)), "little", signed=True)
    return t, bytes(got.get(label_field, b"")).decode("utf-8")


@dataclass(frozen=True)
class _Layout:
    time_field: int
    columns: dict[int, tuple[str, np.dtype]]


_LAYOUTS: dict[str, _Layout] = {}


def _layout(schema: str) -> _Layout:
    got = _LAYOUTS.get(schema)
    if got is None:
        layout = wire_layout(schema)
        time_field = next(num for num, (name, _) in layout.items() if name == "t_ns")
        cols = {n: (name, np.dtype(dt)) for n, (name, dt) in layout.items() if n != time_field}
        got = _LAYOUTS[schema] = _Layout(time_field, cols)
    return got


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
        :class:`CanFrameBlock` / :class:`SerialBlock`, see :func:`raw_block`).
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
        for item in self.walk:
            if isinstance(item, DamagedChunk):
                self._damaged(item.span.number, item.span.start_ns, item.span.end_ns, item.reason)
                continue
            decoded = self._decode(item)
            if decoded is not None:
                yield decoded
        if len(self.warnings) > MAX_WARNINGS:
            self.on_warning(f"{self.path}: {len(self.warnings) - MAX_WARNINGS} more warnings")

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
                if channel.message_encoding != topics.MESSAGE_ENCODING_PROTOBUF:
                    self.foreign_encoding = channel.message_encoding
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
            if self._runs_on(topic, blocks):  # as nearly always: nothing to join or drop
                out.pieces[topic] = blocks
                continue
            kept = self._forward(topic, *join_blocks(blocks))
            if kept is not None:
                out.pieces[topic] = [kept]
        return out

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
            out.labels.append(_label(data, *self._label_fields))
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
                part = packed_slices(data).get(_layout(topics.TOPIC_SCHEMAS[topic]).time_field)
                if part is not None and len(part) % 8 == 0:
                    out.raw_times.setdefault(topic, []).append(np.frombuffer(part, "<i8"))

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
                self.warn(
                    f"{self.path}: {topic}: time goes back {(step.at_ns - step.to_ns) / 1e9:.6f} "
                    f"s at {self.seconds(step.at_ns):.3f} s; the samples until it passes "
                    "that time again are dropped"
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


def require_tracksense(stream: RecordingStream, *, allow_unfinished: bool) -> None:
    """Refuse what the walk found unreadable, after the chunks were consumed."""
    info = stream.info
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
