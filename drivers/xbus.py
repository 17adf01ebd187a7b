"""The Xsens Xbus protocol (MTi serial IMUs): framing and the control messages.

Pure bytes, no I/O: :class:`XbusParser` cuts a byte stream into checked messages;
:func:`build_frame` and the control helpers build the frames and set-up messages. The
payload of an MTData2 message (MID 0x36) is decoded and encoded in mtdata2.py
(:class:`~tracksense.drivers.xbus_stream.ImuStreamDecoder` uses both and yields samples).

Frame (see ``shared/reference/protocols.md``)::

    FA | BID | MID | LEN | DATA[LEN] | CS          LEN = 0xFF: two more bytes (BE) hold LEN

The checksum makes the low byte of ``sum(BID .. CS)`` zero.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from enum import IntEnum
from typing import NamedTuple

from tracksense.errors import ProtocolError

__all__ = [
    "BID_MASTER",
    "MAX_DATA_LEN",
    "PREAMBLE",
    "RATE_EVERY_SAMPLE",
    "Mid",
    "XbusMessage",
    "XbusParser",
    "ack_mid",
    "build_frame",
    "go_to_config",
    "go_to_measurement",
    "output_configuration_data",
    "req_did",
    "set_output_configuration",
]

PREAMBLE = 0xFA
BID_MASTER = 0xFF
LEN_EXTENDED = 0xFF  # LEN byte value announcing a 2-byte big-endian length
MAX_DATA_LEN = 2048
RATE_EVERY_SAMPLE = 0xFFFF  # SetOutputConfiguration rate: output with every sample


class Mid(IntEnum):
    """Message identifiers used here; the device answers a request MID with MID + 1."""

    REQ_DID = 0x00
    DEVICE_ID = 0x01
    GO_TO_MEASUREMENT = 0x10
    GO_TO_MEASUREMENT_ACK = 0x11
    GO_TO_CONFIG = 0x30
    GO_TO_CONFIG_ACK = 0x31
    MTDATA2 = 0x36
    ERROR = 0x42
    SET_OUTPUT_CONFIGURATION = 0xC0
    SET_OUTPUT_CONFIGURATION_ACK = 0xC1


# -- framing ---------------------------------------------------------------------------------
def build_frame(mid: int, data: bytes = b"", bid: int = BID_MASTER) -> bytes:
    """One Xbus frame: preamble, BID, MID, LEN (extended when ``len(data) >= 255``), CS.

    Raises
    ------
    ProtocolError
        ``data`` longer than :data:`MAX_DATA_LEN` bytes, or MID/BID not a byte.
    """
    n = len(data)
    if n > MAX_DATA_LEN:
        raise ProtocolError(f"Xbus: {n} data bytes exceed the maximum of {MAX_DATA_LEN}")
    if not (0 <= mid <= 0xFF and 0 <= bid <= 0xFF):
        raise ProtocolError(f"Xbus: MID 0x{mid:X} / BID 0x{bid:X} must be bytes")
    header = bytes((bid, mid, n)) if n < LEN_EXTENDED else bytes((bid, mid, 0xFF, n >> 8, n & 0xFF))
    body = header + bytes(data)
    return bytes((PREAMBLE,)) + body + bytes(((-sum(body)) & 0xFF,))


def ack_mid(mid: int) -> int:
    """The MID a device answers a request with (request MID + 1)."""
    return (mid + 1) & 0xFF


class XbusMessage(NamedTuple):
    """One checked Xbus message."""

    mid: int
    data: bytes
    bid: int = BID_MASTER


class XbusParser:
    """Streaming Xbus framer: bytes in, checked messages out; never raises on input.

    It finds the next preamble, checks LEN (extended lengths up to :data:`MAX_DATA_LEN`) and
    the checksum. On a bad checksum or an impossible length it drops that one preamble byte
    and searches again, so valid frames next to a corrupt one are never lost. A frame cut
    by the end of a chunk waits for the next :meth:`feed`.

    Attributes
    ----------
    frames, checksum_errors, oversize : int
        Good frames, frames with a bad checksum, extended lengths above the maximum.
    garbage_bytes, resyncs : int
        Bytes skipped while searching a preamble, and the number of such skips.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.checksum_errors = 0
        self.oversize = 0
        self.garbage_bytes = 0
        self.resyncs = 0

    @property
    def buffered(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def take_buffered(self) -> bytes:
        """The bytes held back, handed over and cleared (a bulk reader frames them itself
        and feeds back what it leaves)."""
        out = bytes(self._buf)
        self._buf.clear()
        return out

    def feed(self, data: bytes | bytearray | memoryview) -> list[XbusMessage]:
        """Add bytes; return the messages they complete, in stream order."""
        buf = self._buf
        buf += data
        n = len(buf)
        out: list[XbusMessage] = []
        pos = 0
        while True:
            start = buf.find(PREAMBLE, pos)
            if start < 0:
                start = n
            if start > pos:
                self.garbage_bytes += start - pos
                self.resyncs += 1
            pos = start
            if n - pos < 4:
                break
            length = buf[pos + 3]
            header = 4
            if length == LEN_EXTENDED:
                if n - pos < 6:
                    break
                length = (buf[pos + 4] << 8) | buf[pos + 5]
                header = 6
                if length > MAX_DATA_LEN:
                    self.oversize += 1
                    pos += 1
                    continue
            end = pos + header + length + 1
            if end > n:
                break
            if sum(buf[pos + 1 : end]) & 0xFF:
                # Drop only this preamble: the next frame may start inside the bad one.
                self.checksum_errors += 1
                pos += 1
                continue
            out.append(XbusMessage(buf[pos + 2], bytes(buf[pos + header : end - 1]), buf[pos + 1]))
            self.frames += 1
            pos = end
        if pos:
            del buf[:pos]
        return out


# -- control messages ------------------------------------------------------------------------
def go_to_config() -> bytes:
    """GoToConfig (``FA FF 30 00 D1``): stop measuring, accept settings."""
    return build_frame(Mid.GO_TO_CONFIG)


def go_to_measurement() -> bytes:
    """GoToMeasurement: start streaming MTData2."""
    return build_frame(Mid.GO_TO_MEASUREMENT)


def req_did() -> bytes:
    """ReqDID: ask the device ID (answered by MID 0x01 with 4 bytes)."""
    return build_frame(Mid.REQ_DID)


def output_configuration_data(items: Iterable[tuple[int, int]]) -> bytes:
    """DATA of SetOutputConfiguration: (XDI, rate in Hz) pairs, 2 + 2 bytes big-endian."""
    data = bytearray()
    for xdi, rate in items:
        if not (0 <= xdi <= 0xFFFF and 0 <= rate <= 0xFFFF):
            raise ProtocolError(f"SetOutputConfiguration: XDI 0x{xdi:X} rate {rate} not uint16")
        data += struct.pack(">HH", xdi, rate)
    return bytes(data)


def set_output_configuration(items: Iterable[tuple[int, int]]) -> bytes:
    """SetOutputConfiguration: pairs of (XDI, rate in Hz; :data:`RATE_EVERY_SAMPLE` = all)."""
    return build_frame(Mid.SET_OUTPUT_CONFIGURATION, output_configuration_data(items))


# -- stream decoder --------------------------------------------------------------------------
