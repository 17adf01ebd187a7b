"""Block messages of a recording sliced from their protobuf wire bytes.

The column blocks (IMU, motors), raw CAN and serial blocks and labels are read as numpy
views of the message bytes, with the protobuf runtime only as the fallback where a packed
varint column holds values over 127; a block parses as its protobuf class would read it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.schemas import message_class, wire_layout
from tracksense.drivers.samples import CanFrameBlock, SerialBlock

__all__ = ["block_times", "decode_block", "decode_label", "packed_slices", "raw_block"]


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


def decode_label(data: bytes, t_field: int, label_field: int) -> tuple[int, str]:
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


def block_times(schema: str, data: bytes) -> np.ndarray | None:
    """The time column [ns] of a block message (a read-only view of ``data``), or None
    where it is not a whole number of int64.

    Raises
    ------
    ValueError
        Malformed message.
    """
    part = packed_slices(data).get(_layout(schema).time_field)
    if part is None or len(part) % 8:
        return None
    return np.frombuffer(part, "<i8")
