"""Chunk-by-chunk walk of an MCAP file, in bounded memory, surviving damaged chunks.

A finished file is walked through its summary (the chunk index): each chunk is read from its
indexed offset, so a damaged chunk costs that chunk only and the walk goes on with the next.
A file without a readable summary (a killed recorder, a damaged footer) is walked with the
mcap library's stream reader; a chunk whose CRC or decompression fails is skipped there too,
and the walk stops only at the first record it cannot frame (the end of what was written).

Memory is one chunk at a time (the writer closes a chunk every second of data and at 8 MiB),
whatever the size or time span of the file.
"""

from __future__ import annotations

import array
import io
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from tracksense.errors import RecordingError

__all__ = [
    "CHUNK_SIZE_LIMIT",
    "ChunkData",
    "ChunkSpan",
    "ChunkWalk",
    "DamagedChunk",
    "check_mcap_file",
    "records_problem",
    "shown_name",
    "summary_crc_problem",
    "summary_problem",
]

# The writer closes a chunk once it holds 8 MiB (RecordingWriter's chunk_size; a chunk
# passes it by one message, a 0.5 s block of at most a few hundred KB).
WRITER_CHUNK_BYTES = 8 * 1024 * 1024
# Largest chunk (compressed or not) read into memory [bytes]: 4x what the writer writes. A
# size beyond it is damage (or a decompression bomb), not data, and must not size an
# allocation: the chunk is skipped as damaged.
CHUNK_SIZE_LIMIT = 4 * WRITER_CHUNK_BYTES
_MAGIC = b"\x89MCAP0\r\n"
_OPCODE_CHUNK = 0x06
_OPCODE_DATA_END = 0x0F
_OPCODE_MAX = 0x10  # the largest opcode the MCAP spec defines
_RECORD_HEADER = 9  # opcode (1) + length (8)
_CRC_READ = 1 << 20  # bytes hashed at a time


@dataclass(frozen=True)
class ChunkSpan:
    """Where a chunk is: its place in file order (from 1) and its message times [ns]."""

    number: int
    start_ns: int
    end_ns: int


@dataclass
class ChunkData:
    """The records of one intact chunk, in file order (channels, schemas, messages)."""

    span: ChunkSpan
    records: list[Any]


@dataclass
class DamagedChunk:
    """A chunk that could not be read: its CRC, decompression or framing failed."""

    span: ChunkSpan
    reason: str


@dataclass
class WalkInfo:
    """What the walk learned about the file besides its chunks."""

    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    header_profile: str = ""
    header_library: str = ""
    finished: bool = False
    indexed: bool = False  # walked through the summary's chunk index
    error: str = ""  # why the walk stopped before the end of the data, if it did
    chunks: int = 0  # intact chunks
    damaged: list[DamagedChunk] = field(default_factory=list)
    message_counts: dict[int, int] = field(default_factory=dict)  # summary statistics
    index_note: str = ""  # why the summary's chunk index was not used, when it was not
    notes: list[str] = field(default_factory=list)  # summary records the data overruled
    origin_ns: int | None = None  # earliest message time known (for relative times)


def check_mcap_file(path: str | Path) -> tuple[int, bool]:
    """Size of ``path`` [bytes] and whether it ends with the closing magic (a finished
    file does); :class:`RecordingError` (one line) when it is no MCAP file."""
    import stat

    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError as err:
        raise RecordingError(f"{p}: no such file") from err
    except OSError as err:
        raise RecordingError(f"{p}: cannot read: {err.strerror}") from err
    if not stat.S_ISREG(mode):  # a FIFO or a device would block the open or the read
        kind = "a directory" if stat.S_ISDIR(mode) else _file_kind(mode)
        raise RecordingError(f"{p}: is {kind}, not a recording (a regular file)")
    try:
        with open(p, "rb") as f:
            magic = f.read(len(_MAGIC))
            size = f.seek(0, io.SEEK_END)
            f.seek(max(0, size - len(_MAGIC)))
            tail = f.read()
    except FileNotFoundError as err:
        raise RecordingError(f"{p}: no such file") from err
    except IsADirectoryError as err:
        raise RecordingError(f"{p}: is a directory, not a recording") from err
    except OSError as err:
        raise RecordingError(f"{p}: cannot read: {err.strerror}") from err
    if size == 0:
        raise RecordingError(f"{p}: empty file, not an MCAP recording")
    if not magic.startswith(b"\x89MCAP"):
        raise RecordingError(f"{p}: not an MCAP file (bad magic bytes)")
    return size, size > 2 * len(_MAGIC) and tail == _MAGIC


def records_problem(path: str | Path) -> str:
    """Why the file's records, read in order from its start, do not make one MCAP file
    ending at its last byte ("" when they do): garbage or a second file's bytes in the data
    section (two writers on one file), which a finished file's footer and index hide.

    The mcap stream reader frames each record (chunks not decompressed) up to the footer
    and the closing magic: it fails in unframeable bytes, or ends before the file does.
    """
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        try:
            for _ in StreamReader(f, emit_chunks=True).records:
                pass
        except Exception as err:  # mcap raises its own errors, struct's and EOFError
            return f"its records cannot be read past byte {f.tell()} ({type(err).__name__})"
        end = f.tell()
    if end < size:
        return (
            f"a complete MCAP file ends at byte {end} and {size - end} more bytes follow it "
            "(a second file written over this one?)"
        )
    return ""


def summary_problem(path: str | Path) -> str:
    """Why the summary of a finished file cannot be trusted ("" when it can, or the file
    has no footer): :func:`summary_crc_problem` of its footer."""
    from mcap import records as rec
    from mcap.reader import FOOTER_SIZE
    from mcap.stream_reader import MAGIC_SIZE, StreamReader

    with open(path, "rb") as f:
        try:
            f.seek(-(FOOTER_SIZE + MAGIC_SIZE), io.SEEK_END)
            footer = next(iter(StreamReader(f, skip_magic=True).records))
        except Exception:  # no footer (unfinished, or too short): nothing to check
            return ""
        if not isinstance(footer, rec.Footer):
            return ""
        return summary_crc_problem(f, footer.summary_start, footer.summary_crc)


def summary_crc_problem(f: IO[bytes], summary_start: int, summary_crc: int) -> str:
    """Why the footer's summary CRC fails ("" when it holds, or the writer wrote none: 0).

    The CRC covers the summary and summary-offset sections and the footer up to the CRC
    itself (the MCAP spec); the mcap readers do not check it, so a flipped byte in a
    schema's opcode or the chunk index would be read as the file's own.
    """
    import zlib

    if not summary_crc or not summary_start:
        return ""
    end = os.fstat(f.fileno()).st_size - len(_MAGIC) - 4
    f.seek(summary_start)
    crc = 0
    for _ in range(summary_start, end, _CRC_READ):
        crc = zlib.crc32(f.read(min(_CRC_READ, end - f.tell())), crc)
    if crc == summary_crc:
        return ""
    return f"the summary's CRC does not match its bytes (from byte {summary_start})"


def _file_kind(mode: int) -> str:
    import stat

    for test, kind in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):  # fmt: skip
        if test(mode):
            return kind
    return "not a regular file"


def _records_of_chunk(chunk: Any, zstd: Any = None) -> list[Any]:
    """Records inside a chunk, CRC checked; sizes checked before anything is allocated.

    ``zstd``, a ``zstandard.ZstdDecompressor`` kept by the caller, decompresses a zstd
    chunk (the mcap library makes a new one per chunk, ~15 % of the decompression's time
    for a one-second chunk); the library then frames the records and checks the CRC.
    """
    import dataclasses

    from mcap.stream_reader import breakup_chunk

    if chunk.uncompressed_size > CHUNK_SIZE_LIMIT:
        raise ValueError(
            f"chunk inflates to {chunk.uncompressed_size / 2**20:.1f} MiB, over the "
            f"{CHUNK_SIZE_LIMIT / 2**20:.0f} MiB a chunk may hold (the recorder writes "
            f"{WRITER_CHUNK_BYTES / 2**20:.0f} MiB chunks); not inflated"
        )
    if chunk.compression == "zstd":
        import zstandard

        size = zstandard.frame_content_size(chunk.data)
        if size >= 0 and size != chunk.uncompressed_size:
            raise ValueError(f"zstd frame holds {size} bytes, chunk says {chunk.uncompressed_size}")
        # inflated here in any case: the library's own call would trust the frame's size
        z = zstd if zstd is not None else zstandard.ZstdDecompressor()
        data = z.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        chunk = dataclasses.replace(chunk, compression="", data=data)
    elif chunk.compression == "lz4":
        import lz4.frame

        # bounded: the library's lz4 call inflates to whatever the frame holds
        inflater = lz4.frame.LZ4FrameDecompressor()
        data = inflater.decompress(chunk.data, max_length=chunk.uncompressed_size)
        if not inflater.eof:
            raise ValueError(f"lz4 data inflates past the chunk's {chunk.uncompressed_size} bytes")
        chunk = dataclasses.replace(chunk, compression="", data=data)
    elif chunk.compression != "":
        raise ValueError(f"unknown chunk compression {chunk.compression[:20]!r}")
    return breakup_chunk(chunk, validate_crc=True)


def _reason(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"[:200] if str(err) else type(err).__name__


class ChunkWalk:
    """Iterate the chunks of an MCAP file: :class:`ChunkData` or :class:`DamagedChunk`.

    Parameters
    ----------
    path : str or Path
        The MCAP file.

    Attributes
    ----------
    info : WalkInfo
        Schemas, channels, metadata, header and state; complete once iteration has ended
        (channels found inside chunks are added as the walk meets them).

    Notes
    -----
    Iterate once. Each intact chunk's channels and schemas are merged into ``info`` before
    the chunk is yielded, so ``info.channels`` resolves every message of a yielded chunk.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.size, self.closed = check_mcap_file(path)
        self.info = WalkInfo()
        # the chunk index, compact: (offset, length, message start, end) rows by offset;
        # None before the summary is read, empty when the file has none
        self._index: np.ndarray | None = None
        self._zstd: Any = None  # one decompressor for the walk's zstd chunks
        self._stats_chunks: int | None = None  # chunk count of the summary's statistics
        self._data_end: int | None = None  # where the summary starts (the footer says)

    def _decompressor(self) -> Any:
        if self._zstd is None:
            import zstandard

            self._zstd = zstandard.ZstdDecompressor()
        return self._zstd

    def read_summary(self) -> WalkInfo:
        """Read the summary now (before iterating): ``info`` then holds what it lists, and
        ``info.indexed`` says whether the walk will go through the chunk index."""
        if self._index is None:
            with open(self.path, "rb") as f:
                index = self._summary(f)
                index = np.zeros((0, 5), np.uint64) if index is None else index
                index = index[np.argsort(index[:, 0], kind="stable")]
                note = self._index_problem(f, index) if len(index) else ""
            if note:  # the data section has what the index does not list: walk it all
                self.info.index_note = note
                index = index[:0]
            self._index = index
            self.info.indexed = bool(len(self._index))
        return self.info

    def _index_problem(self, f: IO[bytes], index: np.ndarray) -> str:
        """Why the chunk index cannot be trusted to list every chunk ("" when it can): a
        chunk listed twice, a count other than the statistics', or a chunk record in the
        data section it does not list (the record headers are hopped, one read a chunk)."""
        offsets = index[:, 0]
        twice = offsets[1:][offsets[1:] == offsets[:-1]]
        if len(twice):
            return f"the summary's chunk index lists the chunk at byte {int(twice[0])} twice"
        if self._stats_chunks is not None and self._stats_chunks != len(index):
            return (
                f"the summary's chunk index lists {len(index)} chunks, its statistics count "
                f"{self._stats_chunks}"
            )
        import struct

        rows = {int(r[0]): (int(r[1]), int(r[4])) for r in index}
        end = min(self._data_end or self.size, self.size)
        pos = len(_MAGIC)
        fd = f.fileno()  # pread: nine bytes a record, not a buffer refill each
        while pos + _RECORD_HEADER <= end:
            opcode, length = struct.unpack("<BQ", os.pread(fd, _RECORD_HEADER, pos))
            if opcode == _OPCODE_CHUNK:
                if pos not in rows:
                    return f"the summary's chunk index does not list the chunk at byte {pos}"
                chunk_length, index_length = rows[pos]
                pos += chunk_length + index_length
            elif opcode == _OPCODE_DATA_END:
                break
            elif 0 < opcode <= _OPCODE_MAX and pos + _RECORD_HEADER + length <= end:
                pos += _RECORD_HEADER + length
            else:  # damage that cannot be framed: the index walk survives it, go on after it
                later = offsets[offsets > pos]
                if not len(later):
                    break
                pos = int(later[0])
        return ""

    def __iter__(self) -> Iterator[ChunkData | DamagedChunk]:
        self.read_summary()
        assert self._index is not None
        with open(self.path, "rb") as f:
            if len(self._index):
                yield from self._indexed(f, self._index)
            else:
                f.seek(0)
                yield from self._streamed(f)

    # -- finished files: through the chunk index -----------------------------------------
    def _summary(self, f: IO[bytes]) -> np.ndarray | None:
        """The chunk index of the summary section as (offset, length, message start, end)
        rows, or None when the file has none or it cannot be read.

        The summary's records are read one at a time with the mcap stream reader and the
        chunk indexes kept as numbers (``SeekingReader.get_summary`` holds every one as an
        object: ~1 KB a chunk, ~16 MiB for 4 h of one-second chunks).
        """
        from mcap import records as rec
        from mcap.reader import FOOTER_SIZE, SeekingReader
        from mcap.stream_reader import MAGIC_SIZE, StreamReader

        def records_at(offset: int, whence: int = io.SEEK_SET) -> Iterator[Any]:
            f.seek(offset, whence)
            return iter(StreamReader(f, skip_magic=True, record_size_limit=self.size).records)

        info = WalkInfo()
        index = array.array("Q")
        stats_chunks: int | None = None
        try:
            header = SeekingReader(f, record_size_limit=self.size).get_header()
            footer = next(records_at(-(FOOTER_SIZE + MAGIC_SIZE), io.SEEK_END))
            if not isinstance(footer, rec.Footer) or footer.summary_start == 0:
                return None
            if problem := summary_crc_problem(f, footer.summary_start, footer.summary_crc):
                self.info.index_note = problem  # the data section is read instead
                return None
            metadata_at: list[int] = []
            for r in records_at(footer.summary_start):
                if isinstance(r, rec.ChunkIndex):
                    length, start = r.chunk_length, r.message_start_time
                    index.extend((r.chunk_start_offset, length, start, r.message_end_time))
                    index.append(r.message_index_length)
                elif isinstance(r, rec.Schema):
                    info.schemas[r.id] = r
                elif isinstance(r, rec.Channel):
                    info.channels[r.id] = r
                elif isinstance(r, rec.Statistics):
                    info.message_counts = dict(r.channel_message_counts)
                    stats_chunks = r.chunk_count
                    if r.message_count:
                        info.origin_ns = r.message_start_time
                elif isinstance(r, rec.MetadataIndex):
                    metadata_at.append(r.offset)
                elif isinstance(r, rec.Footer):
                    break
            for offset in metadata_at:
                m = next(records_at(offset))
                if not isinstance(m, rec.Metadata):
                    raise ValueError("no metadata record at its indexed offset")
                info.metadata[m.name] = dict(m.metadata)
        except Exception:  # any damage to the summary: walk the stream instead
            return None
        self.info.header_profile, self.info.header_library = header.profile, header.library
        self.info.schemas.update(info.schemas)
        self.info.channels.update(info.channels)
        self.info.metadata.update(info.metadata)
        self.info.message_counts = info.message_counts
        if info.origin_ns is not None:
            self.info.origin_ns = info.origin_ns
        self._stats_chunks, self._data_end = stats_chunks, footer.summary_start
        return np.frombuffer(index, dtype=np.uint64).reshape(-1, 5).copy()

    def _indexed(self, f: IO[bytes], index: np.ndarray) -> Iterator[ChunkData | DamagedChunk]:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk

        info = self.info
        info.finished = info.indexed = True
        if info.origin_ns is None:
            info.origin_ns = int(index[:, 2].min())
        for number in range(1, len(index) + 1):
            # a row at a time: the whole index as Python ints would be ~220 B a chunk
            offset, length, start_ns, end_ns, _ = index[number - 1].tolist()
            span = ChunkSpan(number, start_ns, end_ns)
            try:
                if not (_RECORD_HEADER < length <= CHUNK_SIZE_LIMIT):
                    raise ValueError(f"indexed chunk length {length}")
                if offset + length > self.size:
                    raise ValueError("indexed chunk lies past the end of the file")
                f.seek(offset)
                raw = f.read(length)
                if raw[0] != _OPCODE_CHUNK:
                    raise ValueError("no chunk record at the indexed offset")
                body = io.BytesIO(raw)  # shares the bytes read: no copy of the chunk
                body.seek(_RECORD_HEADER)
                chunk = Chunk.read(ReadDataStream(body))
                del raw, body  # the compressed bytes once, not twice, beside the inflated
                records = _records_of_chunk(chunk, self._decompressor())
            except Exception as err:  # any failure of one chunk is its damage
                damaged = DamagedChunk(span, _reason(err))
                info.damaged.append(damaged)
                yield damaged
                continue
            yield self._accept(span, records)

    # -- unfinished files: the stream reader ---------------------------------------------
    def _streamed(self, f: IO[bytes]) -> Iterator[ChunkData | DamagedChunk]:
        """Records in file order; past a record it cannot frame (a damaged length or opcode)
        the walk looks for the next well-formed chunk header and goes on from there."""
        info = self.info
        number = 0
        offset, skip_magic = 0, False
        prev_end: int | None = None
        while True:
            f.seek(offset)
            walk = self._records_from(f, skip_magic)
            for record, end in walk:
                number, prev_end, item = self._streamed_record(record, number, prev_end)
                offset = end
                if item is not None:
                    yield item
                if info.finished:
                    return
            if walk.error is None:
                return
            found = _next_chunk_header(f, offset + 1, self.size)
            if found is None:  # nothing framable after it: the end of what was written
                info.error = f"file ends mid-record ({walk.error})"
                return
            number += 1
            header = _chunk_times(f, found)
            start = prev_end if prev_end is not None else header[0]
            span = ChunkSpan(number, start, max(start, header[0]))
            damaged = DamagedChunk(span, f"{found - offset} unframed bytes ({walk.error})")
            info.damaged.append(damaged)
            yield damaged
            offset, skip_magic = found, True

    def _records_from(self, f: IO[bytes], skip_magic: bool) -> _Records:
        # a damaged length may claim up to the file size: no record beyond a chunk's limit
        return _Records(f, skip_magic, min(self.size, CHUNK_SIZE_LIMIT))

    def _streamed_record(
        self, record: Any, number: int, prev_end: int | None
    ) -> tuple[int, int | None, ChunkData | DamagedChunk | None]:
        from mcap import records as rec

        info = self.info
        if isinstance(record, rec.Chunk):
            number += 1
            span = ChunkSpan(number, record.message_start_time, record.message_end_time)
            if info.origin_ns is None:
                info.origin_ns = record.message_start_time
            try:
                records = _records_of_chunk(record, self._decompressor())
            except Exception as err:  # CRC, zstd or framing inside it
                damaged = DamagedChunk(span, _reason(err))
                info.damaged.append(damaged)
                return number, span.end_ns, damaged
            return number, span.end_ns, self._accept(span, records)
        if isinstance(record, rec.Channel):
            info.channels[record.id] = record
        elif isinstance(record, rec.Schema):
            info.schemas[record.id] = record
        elif isinstance(record, rec.Metadata):
            info.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, rec.Header):
            info.header_profile, info.header_library = record.profile, record.library
        elif isinstance(record, rec.Message):  # a message outside any chunk
            t = record.log_time
            return number + 1, t, self._accept(ChunkSpan(number + 1, t, t), [record])
        elif isinstance(record, rec.DataEnd | rec.Footer):
            info.finished = True
        return number, prev_end, None

    def _accept(self, span: ChunkSpan, records: Iterable[Any]) -> ChunkData:
        from mcap import records as rec

        out = list(records)
        info = self.info
        for r in out:  # the chunk's own records win over the summary's copies
            if isinstance(r, rec.Channel):
                known = info.channels.get(r.id)
                if known is not None and known != r:
                    _note(info, f"channel {r.id}", known.topic, r.topic)
                info.channels[r.id] = r
            elif isinstance(r, rec.Schema):
                known = info.schemas.get(r.id)
                if known is not None and known != r:
                    _note(info, f"schema {r.id}", known.name, r.name)
                info.schemas[r.id] = r
        self.info.chunks += 1
        return ChunkData(span, out)


def shown_name(name: str, most: int = 40) -> str:
    """A name from the file for a one-line message: as it is when short and printable, else
    its first ``most`` characters quoted (repr escapes newlines and control characters)."""
    return name if len(name) <= most and name.isprintable() else repr(name[:most])


def _note(info: WalkInfo, what: str, summary: str, data: str) -> None:
    summary, data = shown_name(summary, 60), shown_name(data, 60)
    text = (
        f"the summary's {what} ({summary}) disagrees with the data section's ({data}): "
        "the data section's is used"
    )
    if text not in info.notes:
        info.notes.append(text)


class _Records:
    """The stream reader's records with the file offset after each; ``error`` says why it
    stopped early (None at a clean end)."""

    def __init__(self, f: IO[bytes], skip_magic: bool, size: int) -> None:
        self.f, self.skip_magic, self.size = f, skip_magic, size
        self.error: str | None = None

    def __iter__(self) -> Iterator[tuple[Any, int]]:
        from mcap.stream_reader import StreamReader

        reader = StreamReader(
            self.f, skip_magic=self.skip_magic, emit_chunks=True, record_size_limit=self.size
        )
        it = iter(reader.records)
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except Exception as err:  # truncation or a record it cannot frame
                self.error = _reason(err)
                return
            yield record, self.f.tell()


_COMPRESSIONS = (b"", b"zstd", b"lz4")
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4  # the chunk record's fixed fields before its compression
_SCAN_BYTES = 1 << 20


def _next_chunk_header(f: IO[bytes], start: int, size: int) -> int | None:
    """Offset of the next well-formed chunk record at or after ``start`` (opcode, a length
    that fits the file, a known compression, a data length that fills the record)."""
    import struct

    pos = start
    while pos < size - _RECORD_HEADER:
        f.seek(pos)
        window = f.read(_SCAN_BYTES + 64)
        i = window.find(bytes([_OPCODE_CHUNK]))
        while 0 <= i < min(len(window), _SCAN_BYTES):
            # opcode, length, then start, end, uncompressed size, crc, compression length
            head = window[i : i + _RECORD_HEADER + _CHUNK_FIXED]
            if len(head) < _RECORD_HEADER + _CHUNK_FIXED:
                break
            (length,) = struct.unpack_from("<Q", head, 1)
            t0, t1, _usize, _crc, clen = struct.unpack_from("<QQQII", head, _RECORD_HEADER)
            if pos + i + _RECORD_HEADER + length <= size and clen <= 4 and t0 <= t1:
                at = i + _RECORD_HEADER + _CHUNK_FIXED
                comp, tail = window[at : at + clen], window[at + clen : at + clen + 8]
                if comp in _COMPRESSIONS and len(tail) == 8:
                    (dlen,) = struct.unpack("<Q", tail)
                    if dlen == length - (_CHUNK_FIXED + clen + 8):
                        return pos + i
            i = window.find(bytes([_OPCODE_CHUNK]), i + 1)
        pos += _SCAN_BYTES
    return None


def _chunk_times(f: IO[bytes], offset: int) -> tuple[int, int]:
    """(message start, end) [ns] of the chunk record at ``offset``."""
    import struct

    f.seek(offset + _RECORD_HEADER)
    return struct.unpack("<QQ", f.read(16))
