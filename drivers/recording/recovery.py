"""Inspection and recovery of recordings, one chunk at a time.

``inspect_recording`` summarises a file in one streaming pass (finished files through their
chunk index, unfinished ones with the stream reader): channels, rates, gaps, drops, damaged
chunks and time going backwards. ``recover_recording`` copies every intact chunk of a file
(unfinished, or finished with damaged chunks) into a new, finished file with its summary.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.stream import RecordingStream
from tracksense.errors import RecordingError

__all__ = [
    "DamagedSpan",
    "RecordingReport",
    "StreamReport",
    "inspect_recording",
    "recover_recording",
]

# Gap threshold: a step longer than 3 median sample periods (at least 1 ms); the median is
# taken over a stream's first GAP_MEDIAN_SAMPLES periods, so memory does not grow with time.
GAP_PERIODS = 3.0
GAP_FLOOR_S = 1e-3
GAP_MEDIAN_SAMPLES = 4096


@dataclass
class StreamReport:
    topic: str
    schema: str
    message_encoding: str
    messages: int
    samples: int = 0
    first_s: float = 0.0
    last_s: float = 0.0
    rate_hz: float = 0.0
    gaps: int = 0
    longest_gap_s: float = 0.0
    dropped: int = 0
    backwards: int = 0  # times the stream's time went back
    longest_back_s: float = 0.0


@dataclass
class DamagedSpan:
    """A chunk skipped as damaged: its number and time range [s from the file's start]."""

    number: int
    start_s: float
    end_s: float
    reason: str


@dataclass
class RecordingReport:
    path: str
    finished: bool
    error: str
    duration_s: float
    chunks: int
    profile: str
    library: str
    metadata: dict[str, dict[str, str]]
    streams: list[StreamReport] = field(default_factory=list)
    decode_errors: int = 0
    damaged: list[DamagedSpan] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what the reader overruled or left out
    # channels whose declared schema or encoding is not tracksense's for their topic: their
    # messages are not decoded (readers refuse the file), one line each
    schema_mismatches: list[str] = field(default_factory=list)

    @property
    def state(self) -> str:
        """``finished``, ``finished, N damaged chunks (t1-t2 s, ...)`` or ``UNFINISHED``."""
        text = "finished" if self.finished else "UNFINISHED"
        if self.damaged:
            spans = ", ".join(f"{d.start_s:.3f}-{d.end_s:.3f} s" for d in self.damaged[:5])
            more = f", +{len(self.damaged) - 5} more" if len(self.damaged) > 5 else ""
            n = len(self.damaged)
            text += f", {n} damaged chunk{'s' if n > 1 else ''} ({spans}{more})"
        return text

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["state"] = self.state
        for rec in d["metadata"].values():  # the TOML text left out, its size said
            toml = rec.pop(topics.META_VEHICLE_TOML, None)
            if toml is not None:
                rec["toml_chars"] = len(toml)
        return d


class _Times:
    """Streaming statistics of one stream's sample times [ns]: count, range, gaps, steps
    back; memory does not grow with the recording."""

    def __init__(self, gaps: bool) -> None:
        self.gaps_wanted = gaps
        self.n = 0
        self.lo = self.hi = 0
        self.last: int | None = None
        self.held: list[np.ndarray] = []  # periods [s] until the median is known
        self.n_held = 0
        self.threshold: float | None = None
        self.gaps = 0
        self.longest_gap = 0.0
        self.backwards = 0
        self.longest_back = 0.0

    def add(self, t: np.ndarray) -> None:
        if not len(t):
            return
        t = np.asarray(t, np.int64)
        self.lo = int(t.min()) if self.n == 0 else min(self.lo, int(t.min()))
        self.hi = int(t.max()) if self.n == 0 else max(self.hi, int(t.max()))
        self.n += len(t)
        prev = np.concatenate(([self.last], t)) if self.last is not None else t
        self.last = int(t[-1])
        dt = np.diff(prev) / 1e9
        back = dt < 0
        if back.any():
            self.backwards += int(back.sum())
            self.longest_back = max(self.longest_back, float(-dt[back].min()))
        if not self.gaps_wanted:
            return
        dt = dt[~back]
        if self.threshold is None:
            self.held.append(dt)
            self.n_held += len(dt)
            if self.n_held >= GAP_MEDIAN_SAMPLES:
                self._fix()
        else:
            self._count(dt)

    def _fix(self) -> None:
        held = np.concatenate(self.held) if self.held else np.zeros(0)
        self.held = []
        self.threshold = max(GAP_PERIODS * float(np.median(held)), GAP_FLOOR_S) if len(held) else 0
        self._count(held)

    def _count(self, dt: np.ndarray) -> None:
        gap = dt > self.threshold
        if gap.any():
            self.gaps += int(gap.sum())
            self.longest_gap = max(self.longest_gap, float(dt[gap].max()))

    def finish(self) -> None:
        if self.gaps_wanted and self.threshold is None and self.n_held >= 2:
            self._fix()


def inspect_recording(path: str | Path) -> RecordingReport:
    """Channels, schemas, counts, duration, per-stream rates, gaps, drops, decode errors,
    damaged chunks and time going backwards, from one streaming pass."""
    no_columns = {topic: () for topic in topics.DECODED_TOPICS}  # times are enough here
    stream = RecordingStream(path, times=True, columns=no_columns, on_warning=lambda _line: None)
    stats: dict[str, _Times] = {}
    dropped = 0

    def times_of(topic: str) -> _Times:
        if topic not in stats:
            stats[topic] = _Times(gaps=topic in topics.DECODED_TOPICS)
        return stats[topic]

    for chunk in stream:
        dropped += chunk.dropped
        for topic, times in chunk.log_times.items():
            if topic in topics.DECODED_TOPICS:
                continue  # their sample times come below (after the backwards check)
            if topic in chunk.raw_times:
                for t in chunk.raw_times[topic]:
                    times_of(topic).add(t)
            else:
                times_of(topic).add(np.asarray(times, np.int64))
        for topic, (t, _cols) in chunk.blocks.items():
            times_of(topic).add(t)
    info = stream.info
    if not info.channels and not info.metadata and (info.error or not info.chunks):
        raise RecordingError(f"{path}: {info.error or 'no MCAP records after the header'}")
    for st in stats.values():
        st.finish()
    for topic, (steps, longest_ns) in stream.backwards.items():  # what the reader dropped
        st = times_of(topic)
        st.backwards += steps
        st.longest_back = max(st.longest_back, longest_ns / 1e9)
    t0 = min((s.lo for s in stats.values() if s.n), default=0)
    t1 = max((s.hi for s in stats.values() if s.n), default=0)
    streams = []
    for channel in sorted(info.channels.values(), key=lambda c: c.topic):
        schema = info.schemas.get(channel.schema_id)
        rep = StreamReport(
            topic=channel.topic,
            schema=schema.name if schema else "",
            message_encoding=channel.message_encoding,
            messages=stream.counts.get(channel.topic, 0),
            dropped=dropped if channel.topic == topics.TOPIC_IMU else 0,
        )
        st = stats.get(channel.topic)
        if st is not None and st.n:
            rep.samples = st.n
            rep.first_s, rep.last_s = (st.lo - t0) / 1e9, (st.hi - t0) / 1e9
            span = (st.hi - st.lo) / 1e9
            rep.rate_hz = (st.n - 1) / span if span > 0 else 0.0
            rep.gaps, rep.longest_gap_s = st.gaps, st.longest_gap
            rep.backwards, rep.longest_back_s = st.backwards, st.longest_back
        streams.append(rep)
    origin = info.origin_ns if info.origin_ns is not None else t0
    damaged = [
        DamagedSpan(d.span.number, (d.span.start_ns - origin) / 1e9,
                    (d.span.end_ns - origin) / 1e9, d.reason)
        for d in info.damaged
    ]  # fmt: skip
    if stream.decode_errors:  # chunks skipped for an undecodable message
        damaged += _undecodable(stream, origin)
    damaged.sort(key=lambda d: d.number)
    return RecordingReport(
        path=str(path),
        finished=info.finished,
        error=info.error,
        duration_s=(t1 - t0) / 1e9,
        chunks=info.chunks,
        profile=info.header_profile,
        library=info.header_library,
        metadata=info.metadata,
        streams=streams,
        decode_errors=stream.decode_errors,
        damaged=damaged,
        warnings=list(stream.warnings),
        notes=_notes(stream),
        schema_mismatches=list(stream.schema_mismatch.values()),
    )


def _notes(stream: RecordingStream) -> list[str]:
    """The index, summary, schema and time-stamp problems the reader worked around."""
    info = stream.info
    notes = [f"{info.index_note}; every chunk read from the data section"] * bool(info.index_note)
    notes += info.notes + list(stream.schema_mismatch.values())
    notes += [
        f"{topic}: {n} sample{'s' if n > 1 else ''} stamped far from the neighbours dropped"
        for topic, n in stream.bad_times.items()
    ]
    return notes


def _undecodable(stream: RecordingStream, origin: int) -> list[DamagedSpan]:
    return [
        DamagedSpan(number, (a - origin) / 1e9, (b - origin) / 1e9, "undecodable message")
        for number, a, b in stream.undecodable
    ]


def recover_recording(path: str | Path, out: str | Path) -> RecordingReport:
    """Write every intact chunk of ``path`` (finished or not) into a finished file ``out``.

    Chunks that fail their CRC, decompression or decoding are left out (each with a warning
    naming its time range); every other message is copied as it was, chunk by chunk.
    """
    from mcap.records import Message
    from mcap.writer import CompressionType, Writer

    if Path(out).resolve() == Path(path).resolve():
        raise RecordingError(f"{out}: recovery must write a new file, not overwrite its input")
    stream = RecordingStream(path)
    info = stream.info
    try:
        sink = open(out, "wb")  # noqa: SIM115 - closed below
    except OSError as err:
        raise RecordingError(f"{out}: cannot write: {err.strerror}") from err
    written = 0
    with sink:
        writer = Writer(sink, compression=CompressionType.ZSTD, chunk_size=64 * 1024 * 1024)
        started = False
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        meta_done: set[str] = set()

        def start() -> None:
            nonlocal started
            if not started:
                writer.start(
                    profile=info.header_profile or topics.PROFILE, library=info.header_library
                )
                started = True
            for name, record in info.metadata.items():
                if name not in meta_done:
                    writer.add_metadata(name, record)
                    meta_done.add(name)

        def channel_id(cid: int) -> int:
            if cid not in channel_ids:
                c = info.channels[cid]
                if c.schema_id and c.schema_id not in schema_ids and c.schema_id in info.schemas:
                    s = info.schemas[c.schema_id]
                    schema_ids[c.schema_id] = writer.register_schema(
                        name=s.name, encoding=s.encoding, data=s.data
                    )
                channel_ids[cid] = writer.register_channel(
                    topic=c.topic,
                    message_encoding=c.message_encoding,
                    schema_id=schema_ids.get(c.schema_id, 0),
                    metadata=dict(c.metadata),
                )
            return channel_ids[cid]

        for chunk in stream:
            start()
            for rec in chunk.records:
                if isinstance(rec, Message):
                    writer.add_message(
                        channel_id=channel_id(rec.channel_id),
                        log_time=rec.log_time,
                        publish_time=rec.publish_time,
                        data=rec.data,
                        sequence=rec.sequence,
                    )
                    written += 1
            writer.flush()  # one chunk out for one chunk in: the same crash-safety points
        if not started and not info.channels:
            sink.close()
            Path(out).unlink(missing_ok=True)
            raise RecordingError(f"{path}: nothing to recover ({info.error or 'no channels'})")
        start()
        for cid in info.channels:  # channels without an intact message keep their place
            channel_id(cid)
        writer.finish()
    return inspect_recording(out)
