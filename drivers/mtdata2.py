"""MTData2, the Xbus measurement payload (MID 0x36): items, values, frames of reference.

:func:`decode_mtdata2` turns an MTData2 payload into values (:class:`MTData2`); the
encoders (:func:`encode_mtdata2`, its vectorised :func:`encode_mtdata2_frames`) build the
same frames for the simulator and the tests. DATA is a run of
``XDI (2, BE) | size (1) | value[size]`` items, every value big-endian; the framing is in
xbus.py.

Output-frame conventions (XDI bits 2-3)
---------------------------------------
Every decoded vector is returned in ENU. A vector tagged with another local frame is
relabelled with the axis mapping (the Xsens "RotLocal" matrices, rows = ENU axes)::

    NED -> ENU : (x, y, z) -> ( y, x, -z)        (E = y_NED, N = x_NED, U = -z_NED)
    NWU -> ENU : (x, y, z) -> (-y, x,  z)        (E = -y_NWU, N = x_NWU, U = z_NWU)

Both are proper rotations, so they apply to rates as well as to accelerations. The
quaternion (w, x, y, z) rotates the sensor frame into the local frame; a change of local
frame only changes its left side: ``q_ENU = q_R * q`` with ``q_R`` the rotation above
(NED: (0, 1/sqrt2, 1/sqrt2, 0); NWU: (1/sqrt2, 0, 0, 1/sqrt2)). Euler angles are returned as
the device reports them (their frame is kept in :attr:`MTData2.frame`).

Fixed-point precisions (XDI bits 0-1)
-------------------------------------
* fixed 12.20: 4 bytes, signed two's complement, value = int32 / 2**20.
* fixed 16.32: 6 bytes, the 4-byte unsigned fraction first, then the 2-byte signed integer
  part: value = (int16 * 2**32 + uint32) / 2**32. This follows the Xsens low-level
  communication protocol (fraction word first), the layout the Xsens SDK uses too.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from tracksense.drivers.xbus import BID_MASTER, PREAMBLE, Mid, build_frame
from tracksense.errors import ProtocolError

__all__ = [
    "PACKET_COUNTER_MODULO",
    "SAMPLE_TIME_FINE_MODULO",
    "SAMPLE_TIME_FINE_NS",
    "Frame",
    "FrameName",
    "MTData2",
    "Precision",
    "PrecisionName",
    "Xdi",
    "as_frame",
    "as_precision",
    "bulk_dtype",
    "decode_mtdata2",
    "encode_item",
    "encode_mtdata2",
    "encode_mtdata2_frames",
    "enu_to_frame",
    "frame_to_enu",
    "quat_from_enu",
    "quat_to_enu",
]

SAMPLE_TIME_FINE_NS = 100_000  # one SampleTimeFine tick is 0.1 ms
PACKET_COUNTER_MODULO = 1 << 16
SAMPLE_TIME_FINE_MODULO = 1 << 32

XDI_TYPE_MASK = 0xFFF0
XDI_PRECISION_MASK = 0x0003
XDI_FRAME_MASK = 0x000C


class Xdi(IntEnum):
    """MTData2 data identifiers (type part, format nibble zero)."""

    TEMPERATURE = 0x0810
    PACKET_COUNTER = 0x1020
    SAMPLE_TIME_FINE = 0x1060
    QUATERNION = 0x2010
    EULER_ANGLES = 0x2030
    BARO_PRESSURE = 0x3010
    DELTA_V = 0x4010
    ACCELERATION = 0x4020
    FREE_ACCELERATION = 0x4030
    RATE_OF_TURN = 0x8020
    DELTA_Q = 0x8030
    MAGNETIC_FIELD = 0xC020
    STATUS_WORD = 0xE020


class Precision(IntEnum):
    """XDI bits 0-1: how a real value is stored."""

    FLOAT32 = 0
    FP1220 = 1
    FP1632 = 2
    FLOAT64 = 3


class Frame(IntEnum):
    """XDI bits 2-3: the local frame a value is expressed in."""

    ENU = 0x0
    NED = 0x4
    NWU = 0x8


PrecisionName = Literal["float32", "fp1220", "fp1632", "float64"]
FrameName = Literal["ENU", "NED", "NWU"]

_PRECISION_BY_NAME = {p.name.lower(): p for p in Precision}
_VALUE_SIZE = {Precision.FLOAT32: 4, Precision.FP1220: 4, Precision.FP1632: 6, Precision.FLOAT64: 8}
_FP1220_SCALE = float(1 << 20)
_FP1632_SCALE = float(1 << 32)
_SQRT_HALF = math.sqrt(0.5)
# q_R of the change of local frame X -> ENU (w, x, y, z); see the module docstring.
_Q_TO_ENU = {
    Frame.NED: (0.0, _SQRT_HALF, _SQRT_HALF, 0.0),
    Frame.NWU: (_SQRT_HALF, 0.0, 0.0, _SQRT_HALF),
}

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def as_precision(value: PrecisionName | Precision | int) -> Precision:
    if isinstance(value, str):
        try:
            return _PRECISION_BY_NAME[value.lower()]
        except KeyError:
            raise ProtocolError(f"unknown MTData2 precision {value!r}") from None
    return Precision(value)


def as_frame(value: FrameName | Frame | int) -> Frame:
    if isinstance(value, str):
        try:
            return Frame[value.upper()]
        except KeyError:
            raise ProtocolError(f"unknown MTData2 frame {value!r} (ENU, NED, NWU)") from None
    return Frame(value)


# -- frames of reference -------------------------------------------------------------------
def frame_to_enu(v: Sequence[float], frame: FrameName | Frame | int) -> Vec3:
    """Relabel a 3-vector expressed in ``frame`` into ENU (mapping in the module docstring)."""
    f = as_frame(frame)
    if f is Frame.NED:
        return (v[1], v[0], -v[2])
    if f is Frame.NWU:
        return (-v[1], v[0], v[2])
    return (v[0], v[1], v[2])


def enu_to_frame(v: Sequence[float], frame: FrameName | Frame | int) -> Vec3:
    """Inverse of :func:`frame_to_enu`: express an ENU 3-vector in ``frame``."""
    f = as_frame(frame)
    if f is Frame.NED:
        return (v[1], v[0], -v[2])
    if f is Frame.NWU:
        return (v[1], -v[0], v[2])
    return (v[0], v[1], v[2])


def _qmul(a: Sequence[float], b: Sequence[float]) -> Quat:
    # Hamilton product a * b, (w, x, y, z).
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_to_enu(q: Sequence[float], frame: Frame) -> Quat:
    qr = _Q_TO_ENU.get(frame)
    return (q[0], q[1], q[2], q[3]) if qr is None else _qmul(qr, q)


def quat_from_enu(q: Sequence[float], frame: Frame) -> Quat:
    qr = _Q_TO_ENU.get(frame)
    if qr is None:
        return (q[0], q[1], q[2], q[3])
    return _qmul((qr[0], -qr[1], -qr[2], -qr[3]), q)


# -- MTData2 values --------------------------------------------------------------------------
def _decode_reals(value: bytes, precision: Precision, count: int) -> tuple[float, ...]:
    if precision is Precision.FLOAT32:
        return struct.unpack(f">{count}f", value)
    if precision is Precision.FLOAT64:
        return struct.unpack(f">{count}d", value)
    if precision is Precision.FP1220:
        return tuple(v / _FP1220_SCALE for v in struct.unpack(f">{count}i", value))
    raw = struct.unpack(">" + "Ih" * count, value)  # fraction word first, then integer part
    return tuple(
        (raw[2 * i + 1] * _FP1632_SCALE + raw[2 * i]) / _FP1632_SCALE for i in range(count)
    )


def _encode_reals(values: Sequence[float], precision: Precision) -> bytes:
    count = len(values)
    if precision is Precision.FLOAT32:
        return struct.pack(f">{count}f", *values)
    if precision is Precision.FLOAT64:
        return struct.pack(f">{count}d", *values)
    if precision is Precision.FP1220:
        ints = [round(float(v) * _FP1220_SCALE) for v in values]
        if any(not -(1 << 31) <= i < (1 << 31) for i in ints):
            raise ProtocolError(f"value out of range for fixed 12.20: {list(values)}")
        return struct.pack(f">{count}i", *ints)
    out = bytearray()
    for v in values:
        i = round(float(v) * _FP1632_SCALE)
        if not -(1 << 47) <= i < (1 << 47):
            raise ProtocolError(f"value {v} out of range for fixed 16.32")
        out += struct.pack(">Ih", i & 0xFFFFFFFF, i >> 32)
    return bytes(out)


# type -> (MTData2 attribute, kind, value count)
_ITEMS: dict[int, tuple[str, str, int]] = {
    Xdi.TEMPERATURE: ("temperature", "real", 1),
    Xdi.PACKET_COUNTER: ("packet_counter", "u16", 1),
    Xdi.SAMPLE_TIME_FINE: ("sample_time_fine", "u32", 1),
    Xdi.QUATERNION: ("quaternion", "quat", 4),
    Xdi.EULER_ANGLES: ("euler", "euler", 3),
    Xdi.BARO_PRESSURE: ("baro_pressure", "u32", 1),
    Xdi.DELTA_V: ("delta_v", "vec3", 3),
    Xdi.ACCELERATION: ("acc", "vec3", 3),
    Xdi.FREE_ACCELERATION: ("free_acc", "vec3", 3),
    Xdi.RATE_OF_TURN: ("gyro", "vec3", 3),
    Xdi.DELTA_Q: ("delta_q", "quat", 4),
    Xdi.MAGNETIC_FIELD: ("mag", "vec3", 3),
    Xdi.STATUS_WORD: ("status_word", "u32", 1),
}


@dataclass(slots=True)
class MTData2:
    """The decoded items of one MTData2 message; absent items are None.

    Units: acc, free_acc m/s^2; gyro rad/s; delta_v m/s; euler deg (roll, pitch, yaw);
    temperature degC; baro_pressure Pa; sample_time_fine ticks of 0.1 ms. Vectors and
    quaternions are in ENU (see the module docstring); ``frame`` is the frame the device
    tagged the last real-valued item with.
    """

    packet_counter: int | None = None
    sample_time_fine: int | None = None
    acc: Vec3 | None = None
    gyro: Vec3 | None = None
    free_acc: Vec3 | None = None
    delta_v: Vec3 | None = None
    mag: Vec3 | None = None
    quaternion: Quat | None = None
    delta_q: Quat | None = None
    euler: Vec3 | None = None
    temperature: float | None = None
    status_word: int | None = None
    baro_pressure: int | None = None
    unknown_items: int = 0
    frame: Frame = Frame.ENU


def decode_mtdata2(data: bytes, *, default_frame: FrameName | Frame = Frame.ENU) -> MTData2:
    """Decode an MTData2 payload (the DATA of a MID 0x36 message).

    Parameters
    ----------
    data : bytes
        The item run ``XDI | size | value``.
    default_frame : {"ENU", "NED", "NWU"}
        Frame of items whose frame bits are 00: a device aligned to another local frame
        (RotLocal) still tags its data 00.

    Raises
    ------
    ProtocolError
        A truncated item, or a known item whose size does not match its precision.
    """
    out = MTData2()
    base_frame = as_frame(default_frame)
    pos, n = 0, len(data)
    while pos < n:
        if n - pos < 3:
            raise ProtocolError(f"MTData2: truncated item header at byte {pos} of {n}")
        xdi = (data[pos] << 8) | data[pos + 1]
        size = data[pos + 2]
        pos += 3
        if pos + size > n:
            raise ProtocolError(f"MTData2: item 0x{xdi:04X} needs {size} bytes, {n - pos} left")
        value = data[pos : pos + size]
        pos += size
        spec = _ITEMS.get(xdi & XDI_TYPE_MASK)
        if spec is None:
            out.unknown_items += 1
            continue
        name, kind, count = spec
        if kind in ("u16", "u32"):
            want = 2 if kind == "u16" else 4
            if size != want:
                raise ProtocolError(f"MTData2: item 0x{xdi:04X} has {size} bytes, expected {want}")
            setattr(out, name, int.from_bytes(value, "big"))
            continue
        precision = Precision(xdi & XDI_PRECISION_MASK)
        want = _VALUE_SIZE[precision] * count
        if size != want:
            raise ProtocolError(f"MTData2: item 0x{xdi:04X} has {size} bytes, expected {want}")
        bits = xdi & XDI_FRAME_MASK
        if bits == 0xC:
            raise ProtocolError(f"MTData2: item 0x{xdi:04X} has reserved frame bits 11")
        frame = Frame(bits) if bits else base_frame
        reals = _decode_reals(value, precision, count)
        out.frame = frame
        if kind == "vec3":
            setattr(out, name, frame_to_enu(reals, frame))
        elif kind == "quat":
            setattr(out, name, quat_to_enu(reals, frame))
        elif kind == "euler":
            setattr(out, name, (reals[0], reals[1], reals[2]))
        else:
            setattr(out, name, reals[0])
    return out


def encode_item(xdi: int, value: bytes) -> bytes:
    """One MTData2 item ``XDI | size | value`` (any XDI, for tests and custom layouts)."""
    if len(value) > 0xFF:
        raise ProtocolError(f"MTData2: item 0x{xdi:04X} value of {len(value)} bytes > 255")
    return struct.pack(">HB", xdi, len(value)) + bytes(value)


def encode_mtdata2(
    *,
    packet_counter: int,
    sample_time_fine: int,
    acc: Sequence[float],
    gyro: Sequence[float],
    quaternion: Sequence[float] | None = None,
    precision: PrecisionName | Precision = "float32",
    frame: FrameName | Frame = "ENU",
    bid: int = BID_MASTER,
) -> bytes:
    """A complete MTData2 frame; ``acc``, ``gyro`` and ``quaternion`` are given in ENU.

    Items, in order: PacketCounter (uint16, wrapped), SampleTimeFine (uint32, wrapped),
    Acceleration (m/s^2), RateOfTurn (rad/s), then Quaternion (w, x, y, z) when given. The
    real values are written with ``precision`` and tagged (and converted) to ``frame``.
    """
    p = as_precision(precision)
    f = as_frame(frame)
    fmt = p | f
    parts = [
        encode_item(Xdi.PACKET_COUNTER, struct.pack(">H", packet_counter % PACKET_COUNTER_MODULO)),
        encode_item(
            Xdi.SAMPLE_TIME_FINE, struct.pack(">I", sample_time_fine % SAMPLE_TIME_FINE_MODULO)
        ),
        encode_item(Xdi.ACCELERATION | fmt, _encode_reals(enu_to_frame(acc, f), p)),
        encode_item(Xdi.RATE_OF_TURN | fmt, _encode_reals(enu_to_frame(gyro, f), p)),
    ]
    if quaternion is not None:
        q = quat_from_enu(quaternion, f)
        parts.append(encode_item(Xdi.QUATERNION | fmt, _encode_reals(q, p)))
    return build_frame(Mid.MTDATA2, b"".join(parts), bid)


def bulk_dtype(with_q: bool) -> np.dtype:
    """Record layout of one MTData2 frame as the encoders (and a typically configured MTi)
    send it: PacketCounter, SampleTimeFine, float32 acceleration and rate (and quaternion)."""
    fields: list[tuple] = [
        ("head", "u1", (4,)),
        ("h_pc", "u1", (3,)),
        ("pc", ">u2"),
        ("h_stf", "u1", (3,)),
        ("stf", ">u4"),
        ("h_acc", "u1", (3,)),
        ("acc", ">f4", (3,)),
        ("h_gyro", "u1", (3,)),
        ("gyro", ">f4", (3,)),
    ]
    if with_q:
        fields += [("h_q", "u1", (3,)), ("q", ">f4", (4,))]
    return np.dtype([*fields, ("cs", "u1")])  # packed: no alignment padding


def encode_mtdata2_frames(
    packet_counter: ArrayLike,
    sample_time_fine: ArrayLike,
    acc: ArrayLike,
    gyro: ArrayLike,
    quaternion: ArrayLike | None = None,
    bid: int = BID_MASTER,
) -> list[bytes]:
    """Vectorised :func:`encode_mtdata2` (float32, ENU): one frame per row.

    Parameters
    ----------
    packet_counter, sample_time_fine : (n,) integer arrays (wrapped to uint16 / uint32)
    acc, gyro : (n, 3) float arrays, m/s^2 and rad/s
    quaternion : (n, 4) float array (w, x, y, z) or None

    Returns
    -------
    list of bytes
        Frames byte-identical to ``encode_mtdata2(..., precision="float32")``.
    """
    pc = np.asarray(packet_counter, dtype=np.int64).reshape(-1)
    n = pc.shape[0]
    acc_a = np.asarray(acc, dtype=np.float64).reshape(n, 3)
    gyro_a = np.asarray(gyro, dtype=np.float64).reshape(n, 3)
    dtype = bulk_dtype(quaternion is not None)
    size = dtype.itemsize
    data_len = size - 5  # minus preamble, BID, MID, LEN and CS
    rec = np.empty(n, dtype=dtype)
    rec["head"] = (PREAMBLE, bid, Mid.MTDATA2, data_len)
    rec["h_pc"] = (0x10, 0x20, 2)
    rec["h_stf"] = (0x10, 0x60, 4)
    rec["h_acc"] = (0x40, 0x20, 12)
    rec["h_gyro"] = (0x80, 0x20, 12)
    rec["pc"] = pc % PACKET_COUNTER_MODULO
    rec["stf"] = np.asarray(sample_time_fine, dtype=np.int64).reshape(n) % SAMPLE_TIME_FINE_MODULO
    rec["acc"] = acc_a
    rec["gyro"] = gyro_a
    if quaternion is not None:
        rec["h_q"] = (0x20, 0x10, 16)
        rec["q"] = np.asarray(quaternion, dtype=np.float64).reshape(n, 4)
    raw = rec.view(np.uint8).reshape(n, size)
    # CS = -(sum of BID .. last data byte) mod 256
    rec["cs"] = (-raw[:, 1:-1].sum(axis=1, dtype=np.int64)) & 0xFF
    blob = rec.tobytes()
    return [blob[i : i + size] for i in range(0, n * size, size)]
