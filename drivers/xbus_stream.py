"""An MTi serial byte stream -> :class:`~tracksense.drivers.samples.ImuSample` (ENU).

:class:`ImuStreamDecoder` frames the bytes with :class:`~tracksense.drivers.xbus.XbusParser`,
decodes MTData2 payloads (one ``struct`` unpack for the layout a configured MTi and the
simulator send, :func:`~tracksense.drivers.mtdata2.decode_mtdata2` for any other), unwraps the
device clock and counts lost packets. The protocol itself is in :mod:`.xbus`.
"""

from __future__ import annotations

import functools
import math
import struct
from collections import deque
from dataclasses import dataclass

import numpy as np

from tracksense.drivers.mtdata2 import (
    PACKET_COUNTER_MODULO,
    SAMPLE_TIME_FINE_MODULO,
    SAMPLE_TIME_FINE_NS,
    Frame,
    FrameName,
    Xdi,
    as_frame,
    bulk_dtype,
    decode_mtdata2,
    frame_to_enu,
    quat_to_enu,
)
from tracksense.drivers.samples import ImuSample
from tracksense.drivers.xbus import PREAMBLE, Mid, XbusMessage, XbusParser
from tracksense.errors import ProtocolError

__all__ = ["ImuBatch", "ImuStreamDecoder"]


def _header(xdi: int, size: int) -> bytes:
    return struct.pack(">HB", xdi, size)


# The layout the encoders (and a typically configured MTi) produce, decoded in one unpack.
_FAST = struct.Struct(">3sH3sI3s3f3s3f")
_FAST_Q = struct.Struct(">3sH3sI3s3f3s3f3s4f")
_FAST_HEADERS = (
    _header(Xdi.PACKET_COUNTER, 2),
    _header(Xdi.SAMPLE_TIME_FINE, 4),
    _header(Xdi.ACCELERATION, 12),
    _header(Xdi.RATE_OF_TURN, 12),
)
_FAST_Q_HEADER = _header(Xdi.QUATERNION, 16)
_NAN3 = (math.nan, math.nan, math.nan)
_BULK = {42: bulk_dtype(False), 61: bulk_dtype(True)}  # by payload size
_BULK_HEADERS = {"h_pc": _FAST_HEADERS[0], "h_stf": _FAST_HEADERS[1], "h_acc": _FAST_HEADERS[2],
                 "h_gyro": _FAST_HEADERS[3], "h_q": _FAST_Q_HEADER}  # fmt: skip


@dataclass
class ImuBatch:
    """Samples of many serial reads, column-wise; ``read`` is the read each completed in."""

    read: np.ndarray  # (n,) int64 index into the reads
    acc: np.ndarray  # (n, 3) m/s^2, ENU
    gyro: np.ndarray  # (n, 3) rad/s
    packet_counter: np.ndarray  # (n,) int64, -1 when absent
    device_t_ns: np.ndarray  # (n,) int64, -1 when absent
    quaternion: np.ndarray  # (n, 4), NaN when absent

    def __len__(self) -> int:
        return len(self.read)

    @classmethod
    def of_samples(cls, samples: list[ImuSample], reads: list[int]) -> ImuBatch:
        n = len(samples)
        nan4 = (math.nan,) * 4
        return cls(
            np.asarray(reads, dtype=np.int64),
            np.array([s.acc for s in samples], dtype=np.float64).reshape(n, 3),
            np.array([s.gyro for s in samples], dtype=np.float64).reshape(n, 3),
            np.fromiter((s.packet_counter for s in samples), np.int64, n),
            np.fromiter((s.device_t_ns for s in samples), np.int64, n),
            np.array([s.quaternion or nan4 for s in samples], dtype=np.float64).reshape(n, 4),
        )


@functools.cache
def _fixed_bytes(dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and values of the bytes every frame of the bulk layout ``dtype`` shares."""
    at: list[int] = [0, 2, 3]
    want: list[int] = [PREAMBLE, Mid.MTDATA2, dtype.itemsize - 5]
    for name, header in _BULK_HEADERS.items():
        if name in (dtype.names or ()):
            offset = dtype.fields[name][1]
            at += range(offset, offset + len(header))
            want += header
    return np.array(at), np.array(want, dtype=np.uint8)


def _joined(parts: list[ImuBatch]) -> ImuBatch:
    if len(parts) == 1:
        return parts[0]
    return ImuBatch(*(np.concatenate([getattr(p, f) for p in parts]) for f in _BATCH_FIELDS))


_BATCH_FIELDS = ("read", "acc", "gyro", "packet_counter", "device_t_ns", "quaternion")


class ImuStreamDecoder:
    """Bytes from an MTi serial port -> :class:`ImuSample` (ENU, m/s^2, rad/s).

    Parameters
    ----------
    port_frame : {"ENU", "NED", "NWU"}
        Frame of items tagged 00 (a device aligned to another frame with RotLocal).

    Attributes
    ----------
    parser : XbusParser
        The framer and its counters.
    samples, dropped, parse_errors, unknown_items, incomplete, counter_jumps : int
        Samples out; samples lost (PacketCounter gaps, wrap at 65536); MTData2 payloads that
        failed to decode; unknown XDIs skipped; samples missing acc or gyro (NaN there);
        PacketCounter steps backwards or by >= 32768 (a device restart, not counted as lost).
    other_messages : dict[int, int]
        Count of non-MTData2 messages per MID (acks, errors, ...).
    controls : deque[XbusMessage]
        The last non-MTData2 messages (for set-up handshakes), newest last.
    last_error : int or None
        Code of the last Error (MID 0x42) message.
    """

    def __init__(self, port_frame: FrameName | Frame = "ENU") -> None:
        self.port_frame = as_frame(port_frame)
        self.parser = XbusParser()
        self.samples = 0
        self.dropped = 0
        self.parse_errors = 0
        self.unknown_items = 0
        self.incomplete = 0
        self.counter_jumps = 0
        self.other_messages: dict[int, int] = {}
        self.controls: deque[XbusMessage] = deque(maxlen=256)
        self.last_error: int | None = None
        self._last_pc: int | None = None
        self._last_stf: int | None = None
        self._stf_unwrapped = 0

    def _device_t_ns(self, stf: int | None) -> int:
        if stf is None:
            return -1
        last = self._last_stf
        if last is None:
            self._stf_unwrapped = stf
        else:
            step = (stf - last) % SAMPLE_TIME_FINE_MODULO
            # A step of more than half the range is a small step backwards, not a wrap.
            if step >= SAMPLE_TIME_FINE_MODULO // 2:
                step -= SAMPLE_TIME_FINE_MODULO
            self._stf_unwrapped += step
        self._last_stf = stf
        return self._stf_unwrapped * SAMPLE_TIME_FINE_NS

    def _count_gap(self, pc: int) -> None:
        last = self._last_pc
        self._last_pc = pc
        if last is None:
            return
        gap = (pc - last - 1) % PACKET_COUNTER_MODULO
        if gap < PACKET_COUNTER_MODULO // 2:
            self.dropped += gap
        else:
            self.counter_jumps += 1

    def feed(self, t_ns: int, data: bytes | bytearray | memoryview) -> list[ImuSample]:
        """Add bytes received at host time ``t_ns``; return the samples they complete."""
        out: list[ImuSample] = []
        frame = self.port_frame
        h_pc, h_stf, h_acc, h_gyro = _FAST_HEADERS
        for mid, payload, _bid in self.parser.feed(data):
            if mid != Mid.MTDATA2:
                self.other_messages[mid] = self.other_messages.get(mid, 0) + 1
                self.controls.append(XbusMessage(mid, payload, _bid))
                if mid == Mid.ERROR and payload:
                    self.last_error = payload[0]
                continue
            size = len(payload)
            u = None
            if size == 42:
                u = _FAST.unpack(payload)
            elif size == 61:
                u = _FAST_Q.unpack(payload)
                if u[12] != _FAST_Q_HEADER:
                    u = None
            if (
                u is not None
                and u[0] == h_pc
                and u[2] == h_stf
                and u[4] == h_acc
                and u[8] == h_gyro
            ):
                pc, stf = u[1], u[3]
                acc, gyro = u[5:8], u[9:12]
                quat = u[13:17] if size == 61 else None
                if frame is not Frame.ENU:
                    acc, gyro = frame_to_enu(acc, frame), frame_to_enu(gyro, frame)
                    quat = None if quat is None else quat_to_enu(quat, frame)
            else:
                try:
                    m = decode_mtdata2(payload, default_frame=frame)
                except ProtocolError:
                    self.parse_errors += 1
                    continue
                self.unknown_items += m.unknown_items
                pc, stf, quat = m.packet_counter, m.sample_time_fine, m.quaternion
                acc, gyro = m.acc, m.gyro
                if acc is None or gyro is None:
                    self.incomplete += 1
                    acc = _NAN3 if acc is None else acc
                    gyro = _NAN3 if gyro is None else gyro
            if pc is not None:
                self._count_gap(pc)
            out.append(
                ImuSample(t_ns, acc, gyro, -1 if pc is None else pc, self._device_t_ns(stf), quat)
            )
        self.samples += len(out)
        return out

    # -- many reads at once ------------------------------------------------------------------
    def feed_block(self, lengths: np.ndarray, data: bytes) -> ImuBatch:
        """Reads of ``lengths`` bytes each, concatenated in ``data``: the samples that
        :meth:`feed` read by read would give (with the same counters and state after),
        each tagged with the read it completes in.

        The run of well-formed MTData2 frames of the usual layout at the start is framed and
        decoded with numpy; from the first other byte on, the reads go through :meth:`feed`
        (other messages, damage and resynchronisation are handled there, as always).
        """
        lead = self.parser.take_buffered()
        buf = lead + bytes(data)
        ends = len(lead) + np.cumsum(np.asarray(lengths, dtype=np.int64))
        if not len(ends):
            self.parser.feed(lead)  # held back again, as it was
            return ImuBatch.of_samples([], [])
        parts: list[ImuBatch] = []
        k, size = self._chain(buf)
        if k:
            parts.append(self._decode_chain(buf, k, size, ends))
        done = k * size
        first = int(np.searchsorted(ends, done, side="right"))  # first read not all framed
        samples: list[ImuSample] = []
        reads: list[int] = []
        start = done
        for j in range(first, len(ends)):
            got = self.feed(0, memoryview(buf)[start : int(ends[j])])
            samples += got
            reads += [j] * len(got)
            start = int(ends[j])
        if samples or not parts:
            parts.append(ImuBatch.of_samples(samples, reads))
        return _joined(parts)

    def _chain(self, buf: bytes) -> tuple[int, int]:
        """(count, size) of the well-formed usual-layout MTData2 frames from offset 0."""
        if len(buf) < 4 or buf[0] != PREAMBLE or buf[2] != Mid.MTDATA2 or buf[3] not in _BULK:
            return 0, 0
        dtype = _BULK[buf[3]]
        if dtype is _BULK[61] and self.port_frame is not Frame.ENU:
            return 0, 0  # quaternions in another frame: the exact per-frame rotation
        size = dtype.itemsize
        m = len(buf) // size
        raw = np.frombuffer(buf, dtype=np.uint8, count=m * size).reshape(m, size)
        at, want = _fixed_bytes(dtype)
        ok = (raw[:, at] == want).all(axis=1)  # preamble, MID, LEN and the item headers
        ok &= np.add.reduce(raw[:, 1:], axis=1, dtype=np.uint8) == 0  # checksum (mod 256)
        bad = np.flatnonzero(~ok)
        return (int(bad[0]) if len(bad) else m), size

    def _decode_chain(self, buf: bytes, k: int, size: int, ends: np.ndarray) -> ImuBatch:
        rec = np.frombuffer(buf, dtype=_BULK[size - 5], count=k)
        read = np.searchsorted(ends, np.arange(1, k + 1, dtype=np.int64) * size, side="left")
        acc = rec["acc"].astype(np.float64)
        gyro = rec["gyro"].astype(np.float64)
        frame = self.port_frame
        if frame is Frame.NED:  # (x, y, z) -> (y, x, -z), as frame_to_enu
            acc, gyro = (np.stack([v[:, 1], v[:, 0], -v[:, 2]], axis=1) for v in (acc, gyro))
        elif frame is Frame.NWU:  # (x, y, z) -> (-y, x, z)
            acc, gyro = (np.stack([-v[:, 1], v[:, 0], v[:, 2]], axis=1) for v in (acc, gyro))
        quat = rec["q"].astype(np.float64) if size == 66 else np.full((k, 4), math.nan)
        pc = rec["pc"].astype(np.int64)
        self._count_gaps(pc)
        dev = self._device_times(rec["stf"].astype(np.int64))
        self.parser.frames += k
        self.samples += k
        return ImuBatch(read.astype(np.int64), acc, gyro, pc, dev, quat)

    def _count_gaps(self, pc: np.ndarray) -> None:
        """:meth:`_count_gap` over many counters."""
        prev = np.concatenate(([self._last_pc], pc[:-1])) if self._last_pc is not None else pc[:-1]
        cur = pc if self._last_pc is not None else pc[1:]
        gap = (cur - prev - 1) % PACKET_COUNTER_MODULO
        lost = gap < PACKET_COUNTER_MODULO // 2
        self.dropped += int(gap[lost].sum())
        self.counter_jumps += int((~lost).sum())
        self._last_pc = int(pc[-1])

    def _device_times(self, stf: np.ndarray) -> np.ndarray:
        """:meth:`_device_t_ns` over many SampleTimeFine values."""
        m = SAMPLE_TIME_FINE_MODULO
        if self._last_stf is None:
            base, prev = int(stf[0]), stf[:-1]
            step = (stf[1:] - prev) % m
        else:
            base, prev = self._stf_unwrapped, np.concatenate(([self._last_stf], stf[:-1]))
            step = (stf - prev) % m
        step = np.where(step >= m // 2, step - m, step)
        unwrapped = base + np.cumsum(step)
        if self._last_stf is None:
            unwrapped = np.concatenate(([base], unwrapped))
        self._stf_unwrapped = int(unwrapped[-1])
        self._last_stf = int(stf[-1])
        return unwrapped * SAMPLE_TIME_FINE_NS
