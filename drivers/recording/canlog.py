"""CAN logs (candump ``.log``, Vector ``.asc`` / ``.blf``, PEAK ``.trc``) through python-can.

``can.LogReader`` reads the file; the frames become one :class:`CanFrameBlock` (kept in the
recording as the recorder keeps its raw frames) and are decoded with the vehicle's DBC by
the recorder's own decoder (:meth:`MotorDecoder.decode_frames`), so an imported log gives
the same motor samples the recorder would have written.

Times: python-can's absolute times (candump: epoch seconds; BLF and ASC: the header's start
time plus each frame's offset; TRC: ``$STARTTIME`` plus offset), to the nanosecond nearest
its float seconds: candump, ASC and TRC store microseconds, BLF nanoseconds. Remote, error
and CAN FD frames longer than 8 bytes are not motor frames: they are counted and left out.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrameBlock, MotorBlock
from tracksense.errors import RecordingError

__all__ = ["CAN_LOG_KINDS", "CanLogRead", "can_log_kind", "read_can_frames", "read_can_log"]

CAN_LOG_KINDS = {
    ".log": "candump log",
    ".asc": "Vector ASC log",
    ".blf": "Vector BLF log",
    ".trc": "PEAK TRC log",
}
BLF_MAGIC = b"LOGG"
MAX_DATA = 8  # a CanFrameBlock row holds a classic frame


@dataclass
class CanLogRead:
    """The raw frames of a log, the motor samples decoded from them, what was left out."""

    kind: str
    frames: CanFrameBlock
    motors: MotorBlock
    skipped: dict[str, int] = field(default_factory=dict)  # "error", "remote", "fd"
    decode_errors: int = 0
    unknown_ids: dict[int, int] = field(default_factory=dict)
    dbc_name: str = ""
    dbc_digest: str = ""


def can_log_kind(path: str | Path) -> str | None:
    """The CAN log kind of ``path`` by its suffix (BLF also by its magic), or None."""
    p = Path(path)
    kind = CAN_LOG_KINDS.get(p.suffix.lower())
    if kind is None:
        try:
            with open(p, "rb") as f:
                if f.read(4) == BLF_MAGIC:
                    return CAN_LOG_KINDS[".blf"]
        except OSError:
            return None
    return kind


def _reader(path: Path) -> Any:  # a python-can reader (can.io.generic.MessageReader)
    import can

    if path.suffix.lower() == ".asc":  # absolute times from the header's date
        return can.ASCReader(str(path), relative_timestamp=False)
    return can.LogReader(str(path))


class _CountedLines:
    """A text reader's file, counting the lines python-can takes from it (its readers
    iterate ``self.file``), so that an error can name its line."""

    def __init__(self, file: Any) -> None:
        self.file = file
        self.line = 0

    def __iter__(self) -> Iterator[str]:
        for text in self.file:
            self.line += 1
            yield text

    def __getattr__(self, name: str) -> Any:
        return getattr(self.file, name)


class _Complaints(logging.Handler):
    """python-can's warnings while it reads (TRC: "Failed to parse message", ASC: a DLC
    that is not the data's length), kept to be raised as one error instead of printed."""

    def __init__(self, lines: _CountedLines | None) -> None:
        super().__init__(logging.WARNING)
        self.lines = lines
        self.first: str | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.first is None:
            where = f"line {self.lines.line}: " if self.lines is not None else ""
            self.first = where + record.getMessage().removeprefix("TRCReader: ")


def _truncation(path: Path, kind: str, reader: Any) -> str | None:
    """Why the file looks cut short, or None: a BLF shorter than its header says, a text
    log whose last line has no end of line (a record cut in the middle)."""
    size = path.stat().st_size
    if kind == CAN_LOG_KINDS[".blf"]:
        declared = int(getattr(reader, "file_size", 0) or 0)
        if declared > size:
            return f"truncated at byte {size}: its header gives {declared} bytes"
        return None
    if size == 0:
        return None
    with open(path, "rb") as f:
        f.seek(size - 1)
        if f.read(1) in (b"\n", b"\r"):
            return None
        f.seek(0)
        lines = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) + 1
    return f"line {lines} (the last) is cut short at byte {size}: the log is truncated"


class _Frames:
    """Frames gathered as Python lists, packed into arrays every ``PACK`` frames (a list
    entry costs ~10x its packed bytes)."""

    PACK = 1 << 16

    def __init__(self) -> None:
        self.t: list[float] = []
        self.ids: list[int] = []
        self.ext: list[bool] = []
        self.dlc: list[int] = []
        self.data: list[bytes] = []
        self.packed: list[tuple[np.ndarray, ...]] = []

    def add(self, msg: Any, payload: bytes) -> None:
        self.t.append(msg.timestamp)
        self.ids.append(msg.arbitration_id)
        self.ext.append(msg.is_extended_id)
        self.dlc.append(len(payload))
        self.data.append(payload + _PAD[len(payload) :])
        if len(self.t) >= self.PACK:
            self.pack()

    def pack(self) -> None:
        n = len(self.t)
        if n:
            self.packed.append(
                (
                    np.rint(np.array(self.t, dtype=np.float64) * 1e9).astype(np.int64),
                    np.array(self.ids, dtype=np.uint32),
                    np.array(self.ext, dtype=np.bool_),
                    np.array(self.dlc, dtype=np.uint8),
                    np.frombuffer(b"".join(self.data), dtype=np.uint8).reshape(n, MAX_DATA),
                )
            )
            self.t, self.ids, self.ext, self.dlc, self.data = [], [], [], [], []

    def block(self, channel: str) -> CanFrameBlock:
        self.pack()
        cols = [np.concatenate(c) for c in zip(*self.packed, strict=True)]
        self.packed = []
        t_ns = cols[0]
        if (np.diff(t_ns) < 0).any():  # a merged multi-channel log: put it in time order
            order = np.argsort(t_ns, kind="stable")
            cols = [c[order] for c in cols]
        return CanFrameBlock(*cols, channel=channel)


_PAD = bytes(MAX_DATA)


def read_can_frames(path: str | Path) -> tuple[CanFrameBlock, dict[str, int], str]:
    """Every classic data frame of a CAN log, its skipped-frame counts and its kind."""
    p = Path(path)
    kind = can_log_kind(p)
    if kind is None:
        known = ", ".join(f"{k} ({s})" for s, k in CAN_LOG_KINDS.items())
        raise RecordingError(f"{p}: not a CAN log python-can reads here (known: {known})")
    frames = _Frames()
    skipped = {"error": 0, "remote": 0, "fd": 0}
    channel = ""
    n = 0
    lines: _CountedLines | None = None
    complaints: _Complaints | None = None
    try:
        reader = _reader(p)
        cut = _truncation(p, kind, reader)
        if cut is not None:
            reader.stop()
            raise RecordingError(f"{p}: {kind}: {cut}")
        if kind != CAN_LOG_KINDS[".blf"]:
            lines = reader.file = _CountedLines(reader.file)
        complaints = _Complaints(lines)
        can_logger = logging.getLogger("can")
        can_logger.addHandler(complaints)
        propagate, can_logger.propagate = can_logger.propagate, False
        with reader:
            for msg in reader:
                if complaints.first is not None:
                    break
                if msg.is_error_frame:
                    skipped["error"] += 1
                    continue
                if msg.is_remote_frame:
                    skipped["remote"] += 1
                    continue
                payload = bytes(msg.data)
                if len(payload) > MAX_DATA:
                    skipped["fd"] += 1
                    continue
                frames.add(msg, payload)
                n += 1
                if not channel and msg.channel is not None:
                    channel = str(msg.channel)
    except RecordingError:
        raise
    except Exception as err:  # python-can raises ValueError, struct.error, ... on bad files
        text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        where = f"line {lines.line}: " if lines is not None and lines.line else ""
        raise RecordingError(f"{p}: not a readable {kind}: {where}{text}") from err
    finally:
        if complaints is not None:
            logging.getLogger("can").removeHandler(complaints)
            logging.getLogger("can").propagate = propagate
    if complaints is not None and complaints.first is not None:
        raise RecordingError(f"{p}: not a readable {kind}: {complaints.first}")
    if n == 0:
        raise RecordingError(f"{p}: {kind} holds no CAN data frame")
    return frames.block(channel), {k: v for k, v in skipped.items() if v}, kind


def read_can_log(path: str | Path, config: VehicleConfig) -> CanLogRead:
    """Read a CAN log and decode its motor frames with the vehicle's DBC (``[can]``)."""
    from tracksense.drivers.can_bus import MotorDecoder
    from tracksense.drivers.recording.writer import file_digest

    frames, skipped, kind = read_can_frames(path)
    decoder = MotorDecoder(config)
    motors = decoder.decode_frames(frames)
    if len(motors) == 0:
        pairs = zip(frames.arbitration_id.tolist(), frames.is_extended.tolist(), strict=True)
        seen = sorted(set(pairs))
        ids = ", ".join(f"0x{i:x}{' (extended)' if ext else ''}" for i, ext in seen[:8])
        raise RecordingError(
            f"{path}: no motor frame of {config.can.dbc} (can.signals) in the log; ids: {ids}"
        )
    dbc = config.dbc_path()
    return CanLogRead(
        kind=kind,
        frames=frames,
        motors=motors,
        skipped=skipped,
        decode_errors=decoder.decode_errors,
        unknown_ids=dict(decoder.unknown_ids),
        dbc_name=dbc.name,
        dbc_digest=file_digest(dbc),
    )
