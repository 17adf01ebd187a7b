"""CAN logs (candump ``.log``, Vector ``.asc`` / ``.blf``, PEAK ``.trc``) through python-can.

``can.LogReader`` reads the file; the frames become one :class:`CanFrameBlock` (kept in the
recording as the recorder keeps its raw frames) and are decoded with the vehicle's DBC by
the recorder's own decoder (:meth:`MotorDecoder.decode_frames`), so an imported log gives
the same motor samples the recorder would have written.

Times: python-can's absolute times (candump: epoch seconds; BLF and ASC: the header's start
time plus each frame's offset; TRC: ``$STARTTIME`` plus offset), to the nanosecond nearest
its float seconds: candump, ASC and TRC store microseconds, BLF nanoseconds. Remote, error
and CAN FD frames longer than 8 bytes are not motor frames: they are counted and left out.
A log of several channels (python-can's ``msg.channel``: candump's interface name, ASC's
and BLF's channel number less one, TRC's bus) gives the frames of the vehicle file's
``can.channel`` only, matched by name or, for numbered channels, by the number python-can's
writers give an interface name (``can1``, ``vcan1``: the file's 2; named as the file numbers
them); one of a single channel is read
whole, whatever its name. Lines python-can reads no frame from (TRC records of a type it
does not read, which it logs; ASC lines it cannot match, which it passes over without a
word) are counted with the first of them, so that the importer says how many were left
out; a log of nothing else is refused. Each DBC message a role is mapped to must have
frames that decode, else the import is refused naming it (the role would be NaN). Frame
times are checked before they are written (:mod:`.frame_times`): the frames come in time
order, or the log is refused.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tracksense.config import FeaturesConfig, VehicleConfig
from tracksense.drivers.recording import frame_times
from tracksense.drivers.recording.can_roles import check_roles_decoded
from tracksense.drivers.samples import CanFrameBlock, MotorBlock
from tracksense.errors import RecordingError

__all__ = [
    "CAN_LOG_KINDS",
    "CanFramesRead",
    "CanLogRead",
    "SkippedLines",
    "asc_frame_record",
    "can_log_kind",
    "read_can_frames",
    "read_can_log",
]

CAN_LOG_KINDS = {
    ".log": "candump log",
    ".asc": "Vector ASC log",
    ".blf": "Vector BLF log",
    ".trc": "PEAK TRC log",
}
BLF_MAGIC = b"LOGG"
MAX_DATA = 8  # a CanFrameBlock row holds a classic frame
# python-can's ASC and BLF readers give the file's channel less one; its TRC reader the bus
_ZERO_BASED = (CAN_LOG_KINDS[".asc"], CAN_LOG_KINDS[".blf"])


@dataclass
class SkippedLines:
    """Lines of a text log that look like CAN frame records and that python-can read and
    gave no frame for: how many, the first (data left out: said). ``events`` counts the
    log's event records (ASC bus statistics, chip status, J1939 transport summaries; TRC
    status, error-counter and bus-info records), which hold no CAN frame to lose."""

    count: int = 0
    first_line: int = 0
    first_text: str = ""
    events: int = 0

    def add(self, line: int, text: str) -> None:
        if not self.count:
            self.first_line, self.first_text = line, text.strip()
        self.count += 1

    def describe(self) -> str:
        """``N lines ... (the first: line L: 'text')``, for a warning or an error."""
        text = self.first_text if len(self.first_text) <= 60 else self.first_text[:57] + "..."
        lines = "line" if self.count == 1 else "lines"
        return (
            f"{self.count} {lines} python-can reads no CAN frame from skipped "
            f"(the first: line {self.first_line}: {text!r})"
        )


class CanFramesRead(NamedTuple):
    """What :func:`read_can_frames` gives (indexable as before: frames, skipped, kind)."""

    frames: CanFrameBlock
    skipped: dict[str, int]
    kind: str
    skipped_lines: SkippedLines
    other_channels: dict[str, int]  # frames of channels left out, by channel
    time_fixes: frame_times.FrameTimeFixes  # frames dropped or sorted by their times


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
    skipped_lines: SkippedLines = field(default_factory=SkippedLines)
    other_channels: dict[str, int] = field(default_factory=dict)  # frames left out, by channel
    time_fixes: frame_times.FrameTimeFixes = field(default_factory=frame_times.FrameTimeFixes)
    role_notes: list[str] = field(default_factory=list)  # optional roles left NaN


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
    iterate ``self.file``), so that an error can name its line. With ``silent`` (ASC,
    whose reader passes over a line it cannot match without a word), each line that gave
    no frame (``frame_line``, set by the caller on each frame) and is none of the format's
    own structure lines is counted in ``skipped``."""

    def __init__(
        self, file: Any, skipped: SkippedLines, silent: Callable[[str], bool] | None = None
    ) -> None:
        self.file = file
        self.line = 0
        self.last = ""
        self.frame_line = 0
        self.skipped = skipped
        self.silent = silent

    def _settle(self) -> None:
        """Judge the line python-can took last, now that it asks for the next one."""
        silent, at = self.silent, self.line
        if silent is not None and at and self.frame_line != at and not silent(self.last):
            if asc_frame_record(self.last):
                self.skipped.add(at, self.last)
            else:
                self.skipped.events += 1

    def __iter__(self) -> Iterator[str]:
        for text in self.file:
            self._settle()
            self.line += 1
            self.last = text
            yield text
        self._settle()
        self.silent = None  # judged once

    def __getattr__(self, name: str) -> Any:
        return getattr(self.file, name)


class _Complaints(logging.Handler):
    """python-can's warnings while it reads (TRC: "Failed to parse message", ASC: a DLC
    that is not the data's length), kept to be raised as one error instead of printed."""

    def __init__(self, lines: _CountedLines | None, skipped: SkippedLines) -> None:
        super().__init__(logging.INFO)
        self.lines = lines
        self.skipped = skipped
        self.first: str | None = None
        self.line = 0
        self.dropped = 0  # the last line python-can read and dropped on purpose

    def emit(self, record: logging.LogRecord) -> None:
        if record.levelno < logging.WARNING:
            # TRC status/error-counter/bus-info lines: read whole, not frames tracksense uses
            if self.lines is not None and str(record.msg).startswith(_DROPS):
                self.dropped = self.lines.line
                self.skipped.events += 1  # a TRC record of a type that holds no data frame
            return
        args = record.args if isinstance(record.args, tuple) else ()
        if args and str(args[0]).startswith(";"):
            return  # a TRC header line python-can tried as a frame: not a damaged record
        if self.first is None:
            self.line = self.lines.line if self.lines is not None else 0
            where = f"line {self.line}: " if self.line else ""
            self.first = where + record.getMessage().removeprefix("TRCReader: ")


def _blf_cut(path: Path, reader: Any) -> str | None:
    """Why a BLF looks cut short (shorter than its header says), or None."""
    size = path.stat().st_size
    declared = int(getattr(reader, "file_size", 0) or 0)
    if declared > size:
        return f"truncated at byte {size}: its header gives {declared} bytes"
    return None


def _open_end(path: Path) -> bool:
    """The text file's last line has no end of line (a writer's last record may be cut)."""
    size = path.stat().st_size
    if size == 0:
        return False
    with open(path, "rb") as f:
        f.seek(size - 1)
        return f.read(1) not in (b"\n", b"\r")


def _line_count(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) + 1


def _cut_message(path: Path, kind: str) -> str:
    size = path.stat().st_size
    return (
        f"{path}: {kind}: line {_line_count(path)} (the last) is cut short at byte {size}: "
        "the log is truncated"
    )


# Last lines without an end of line that are not a cut record.
_BENIGN_ENDS = (";", "end triggerblock")
# python-can's info messages for a line it parsed and dropped (not a frame).
_DROPS = ("TRCReader: Unsupported type", "TRCReader: Dropping bus info line")


def _asc_structure(text: str) -> bool:
    """An ASC line that is the format's own structure, not data: blank, a ``//`` comment,
    the header (date, base, internal events), the trigger block's begin (python-can's
    ``ASC_TRIGGER_REGEX``) and end, "Start of measurement" (the lines ``ASCWriter``
    writes around the frames)."""
    from can.io.asc import ASC_TRIGGER_REGEX

    line = text.strip()
    low = line.lower()
    return (
        not line
        or line.startswith("//")
        or low.startswith(_ASC_HEADER)
        or ASC_TRIGGER_REGEX.match(line) is not None
        or low.endswith(("internal events logged", "start of measurement"))
    )


def asc_frame_record(text: str) -> bool:
    """Whether an ASC line has the shape of a CAN frame record: ``time channel id Rx|Tx
    ...`` (classic) or ``time CANFD channel Rx|Tx ...``; event records (``Statistic:``,
    ``Status:``, ``J1939TP``, system variables) have not."""
    tokens = text.split()
    if len(tokens) < 4:
        return False
    try:
        float(tokens[0])
    except ValueError:
        return False
    if tokens[1].upper() == "CANFD":
        return tokens[3] in ("Rx", "Tx")
    frame = tokens[1].isdigit() and tokens[3] in ("Rx", "Tx")
    return frame and _HEX_ID.match(tokens[2]) is not None


_HEX_ID = re.compile(r"^[0-9A-Fa-f]{1,8}x?$")

# ASC header and end lines (python-can's ASCReader._extract_header reads these).
_ASC_HEADER = ("date ", "base ", "end triggerblock")


class _Tail:
    """Where the last frame came from, to judge an open last line: a cut record fails to
    parse (python-can warns), is skipped, or gives fewer data bytes than its DLC says
    (TRC, ASC) or than the frame before it of its id (candump, which has no DLC field)."""

    def __init__(self, by_dlc: bool) -> None:
        self.by_dlc = by_dlc
        self.line = 0
        self.short = False
        self.sizes: dict[tuple[int, bool], int] = {}

    def add(self, msg: Any, size: int) -> None:
        if self.by_dlc:
            self.short = size < msg.dlc
            return
        key = (msg.arbitration_id, msg.is_extended_id)
        before = self.sizes.get(key)
        self.short = before is not None and size < before
        self.sizes[key] = size

    def cut(self, lines: _CountedLines, dropped: int) -> bool:
        text = lines.last.strip().lower()
        if self.line != lines.line:  # the last line gave no frame
            if dropped == lines.line:  # python-can read it whole and dropped it
                return False
            return bool(text) and not text.startswith(_BENIGN_ENDS)
        return self.short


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
        self.chan: list[int] = []  # index into ``channels``
        self.channels: dict[Any, int] = {}  # python-can's msg.channel -> its index
        self.packed: list[tuple[np.ndarray, ...]] = []
        self.first_bad: float | None = None  # the first time a recording cannot hold [s]

    def add(self, msg: Any, payload: bytes) -> None:
        self.chan.append(self.channels.setdefault(msg.channel, len(self.channels)))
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
            t_ns, ok = frame_times.seconds_to_ns(np.array(self.t, dtype=np.float64))
            if self.first_bad is None and not ok.all():
                self.first_bad = float(self.t[int(np.argmin(ok))])
            self.packed.append(
                (
                    t_ns,
                    np.array(self.ids, dtype=np.uint32),
                    np.array(self.ext, dtype=np.bool_),
                    np.array(self.dlc, dtype=np.uint8),
                    np.frombuffer(b"".join(self.data), dtype=np.uint8).reshape(n, MAX_DATA),
                    np.array(self.chan, dtype=np.uint32),
                )
            )
            self.t, self.ids, self.ext, self.dlc, self.data, self.chan = [], [], [], [], [], []

    def columns(self, keep: int | None) -> tuple[list[np.ndarray], np.ndarray, str]:
        """The frames' columns in file order (times, ids, extended, dlc, data, channel index;
        of the channel of index ``keep`` only, if given), the frame count of each channel
        index and the kept channel's name."""
        self.pack()
        cols = [np.concatenate(c) for c in zip(*self.packed, strict=True)]
        self.packed = []
        chan = cols.pop()
        counts = np.bincount(chan, minlength=len(self.channels))
        if keep is not None:
            cols = [c[chan == keep] for c in cols]
        name = next((c for c, i in self.channels.items() if i == keep), None)
        cols.append(chan if keep is None else chan[chan == keep])
        return cols, counts, "" if name is None else str(name)


_PAD = bytes(MAX_DATA)


def _channel_name(channel: Any, kind: str) -> str:
    """The channel as the file numbers it (python-can's ASC/BLF index is the file's less one)."""
    if channel is None:
        return "(none)"
    return str(channel + 1) if isinstance(channel, int) and kind in _ZERO_BASED else str(channel)


def _pick_channel(
    path: Path, kind: str, channels: dict[Any, int], wanted: str | None
) -> int | None:
    """The index of the channel to read (None: all): ``wanted``'s in a log of several
    channels; a log of one is read whole. A log of several without ``wanted`` among them is
    refused, naming them. A numbered channel (ASC, BLF, TRC) is the file's number python-can's
    writers give an interface name (``can1``, ``vcan1``: channel2int + 1, the file's 2)."""
    named = [c for c in channels if c is not None]
    if len(channels) < 2 or wanted is None:
        return None
    numbered = re.fullmatch(r"(?:[a-z]*can)?(\d+)", wanted.lower())
    number = int(numbered.group(1)) + 1 if numbered else None  # as the file numbers it
    for c in named:
        if str(c) == wanted and not isinstance(c, int):
            return channels[c]
        if isinstance(c, int) and c + (1 if kind in _ZERO_BASED else 0) == number:
            return channels[c]
    found = ", ".join(_channel_name(c, kind) for c in channels)
    raise RecordingError(
        f"{path}: {kind} holds frames of {len(channels)} channels ({found}) and the vehicle "
        f"file's can.channel {wanted!r} is none of them: set can.channel to the motor "
        "controllers' channel"
    )


def read_can_frames(
    path: str | Path,
    channel: str | None = None,
    *,
    features: FeaturesConfig | None = None,
    ids: dict[tuple[int, bool], str] | None = None,
    order: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> CanFramesRead:
    """Every classic data frame of a CAN log (of ``channel`` only if the log has several:
    see the module's notes), its skipped-frame counts, its kind, the lines python-can read
    no frame from (:class:`SkippedLines`) and the frames of other channels left out.

    A damaged log is one RecordingError naming the file and the line (text logs) or byte
    (BLF): a last record cut short, a line python-can cannot parse or warns about; so is a
    log with no data frame (naming the lines skipped, if any). Frame times are checked
    (:mod:`.frame_times`, with ``features``' window and gap; the order of the frames of
    ``ids`` (id, extended) -> name, or of every id): the frames come in time order."""
    p = Path(path)
    kind = can_log_kind(p)
    if kind is None:
        known = ", ".join(f"{k} ({s})" for s, k in CAN_LOG_KINDS.items())
        raise RecordingError(f"{p}: not a CAN log python-can reads here (known: {known})")
    frames = _Frames()
    skipped = {"error": 0, "remote": 0, "fd": 0}
    n = 0
    text = kind != CAN_LOG_KINDS[".blf"]
    tail = _Tail(by_dlc=kind != CAN_LOG_KINDS[".log"]) if text and _open_end(p) else None
    lines: _CountedLines | None = None
    skipped_lines = SkippedLines()
    complaints = _Complaints(None, skipped_lines)
    can_logger = logging.getLogger("can")
    propagate, level = can_logger.propagate, can_logger.level
    try:
        reader = _reader(p)
        cut = None if text else _blf_cut(p, reader)
        if cut is not None:
            reader.stop()
            raise RecordingError(f"{p}: {kind}: {cut}")
        if text:
            silent = _asc_structure if kind == CAN_LOG_KINDS[".asc"] else None
            lines = _CountedLines(reader.file, skipped_lines, silent)
            complaints.lines = reader.file = lines
        can_logger.addHandler(complaints)
        can_logger.propagate = False  # python-can's warnings become the error below
        can_logger.setLevel(logging.INFO)  # and its info on dropped lines is seen
        with reader:
            for msg in reader:
                if complaints.first is not None:
                    break
                if lines is not None:
                    lines.frame_line = lines.line
                if tail is not None:
                    tail.line, tail.short = lines.line, False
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
                if tail is not None:
                    tail.add(msg, len(payload))
                n += 1
    except RecordingError:
        raise
    except Exception as err:  # python-can raises ValueError, struct.error, ... on bad files
        if tail is not None and lines is not None and lines.line == _line_count(p):
            raise RecordingError(_cut_message(p, kind)) from err
        why = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        where = f"line {lines.line}: " if lines is not None and lines.line else ""
        raise RecordingError(f"{p}: not a readable {kind}: {where}{why}") from err
    finally:
        can_logger.removeHandler(complaints)
        can_logger.propagate = propagate
        can_logger.setLevel(level)
    if complaints.first is not None:
        if tail is not None and complaints.line == _line_count(p):
            raise RecordingError(_cut_message(p, kind))
        raise RecordingError(f"{p}: not a readable {kind}: {complaints.first}")
    if tail is not None and lines is not None and tail.cut(lines, complaints.dropped):
        raise RecordingError(_cut_message(p, kind))
    if n == 0:
        why = f": {skipped_lines.describe()}" if skipped_lines.count else ""
        if skipped_lines.events:
            why += f" ({skipped_lines.events} event records, which hold none)"
        raise RecordingError(f"{p}: {kind} holds no CAN data frame{why}")
    kept = {k: v for k, v in skipped.items() if v}
    keep = _pick_channel(p, kind, frames.channels, channel)
    names = list(frames.channels)  # in index order
    cols, counts, name = frames.columns(keep)
    cols, fixes = frame_times.checked_times(
        p, kind, cols, frames.first_bad, features or FeaturesConfig(), ids, order
    )
    block = CanFrameBlock(*cols[:5], channel=name)
    if keep is None:  # the log's (first) channel name
        block.channel = next((str(c) for c in names if c is not None), "")
    others = {
        _channel_name(c, kind): int(counts[i])
        for i, c in enumerate(names)
        if keep is not None and i != keep
    }
    return CanFramesRead(block, kept, kind, skipped_lines, others, fixes)


def read_can_log(path: str | Path, config: VehicleConfig) -> CanLogRead:
    """Read a CAN log and decode its motor frames with the vehicle's DBC (``[can]``)."""
    from tracksense.drivers.can_bus import MotorDecoder
    from tracksense.drivers.recording.writer import file_digest

    decoder = MotorDecoder(config)
    frames, skipped, kind, skipped_lines, others, fixes = read_can_frames(
        path,
        config.can.channel,
        features=config.features,
        ids=_motor_ids(config, decoder.db),
        order=decoder.frame_order,  # a cycle's frames stay together, paired as sent
    )
    motors = decoder.decode_frames(frames)
    if len(motors) == 0:
        pairs = zip(frames.arbitration_id.tolist(), frames.is_extended.tolist(), strict=True)
        seen = sorted(set(pairs))
        ids = ", ".join(f"0x{i:x}{' (extended)' if ext else ''}" for i, ext in seen[:8])
        raise RecordingError(
            f"{path}: no motor frame of {config.can.dbc} (can.signals) in the log; ids: {ids}"
        )
    role_notes = check_roles_decoded(path, frames, config, decoder.db)
    motors, fixes.same_time = frame_times.forward_only(motors)
    back = int((np.diff(motors.t_ns) <= 0).sum())
    if back:  # never write what inspect calls damaged
        raise RecordingError(
            f"{path}: {back} of the {len(motors)} motor samples decoded from the log do not "
            "come after the one before: the log's frames are out of order"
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
        skipped_lines=skipped_lines,
        other_channels=others,
        time_fixes=fixes,
        role_notes=role_notes,
    )


def _motor_ids(config: VehicleConfig, db: Any) -> dict[tuple[int, bool], str]:
    """(id, extended) -> "Message (id 0x..)" of each DBC message a role is mapped to."""
    from tracksense.drivers.can_bus import resolve_roles

    out = {}
    for message, _signal in resolve_roles(config, db).values():
        key = (int(message.frame_id), bool(message.is_extended_frame))
        out[key] = f"{message.name} (id 0x{message.frame_id:x})"
    return out
