"""An MTi serial byte stream -> :class:`~tracksense.drivers.samples.ImuSample` (ENU).

:class:`ImuStreamDecoder` frames the bytes with :class:`~tracksense.drivers.xbus.XbusParser`,
decodes MTData2 payloads (one ``struct`` unpack for the layout a configured MTi and the
simulator send, :func:`~tracksense.drivers.xbus.decode_mtdata2` for any other), unwraps the
device clock and counts lost packets. The protocol itself is in :mod:`.xbus`.
"""

from __future__ import annotations

import math
import struct
from collections import deque

from tracksense.drivers.samples import ImuSample
from tracksense.drivers.xbus import (
    PACKET_COUNTER_MODULO,
    SAMPLE_TIME_FINE_MODULO,
    SAMPLE_TIME_FINE_NS,
    Frame,
    FrameName,
    Mid,
    XbusMessage,
    XbusParser,
    Xdi,
    _frame,
    _quat_to_enu,
    decode_mtdata2,
    frame_to_enu,
)
from tracksense.errors import ProtocolError

__all__ = ["ImuStreamDecoder"]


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
        self.port_frame = _frame(port_frame)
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
                    quat = None if quat is None else _quat_to_enu(quat, frame)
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
