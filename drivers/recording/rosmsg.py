"""Numeric columns out of many serialised ROS messages of one type, through ``rosbags``.

Deserialising every message into Python objects costs ~11 us each (an hour of a 400 Hz IMU
is 1.44 M messages), so the messages of a topic are decoded in batches, column-wise:

- Messages of one **layout** (same length, same bytes everywhere but in their numeric
  fields) place each numeric field at the same byte offset. The offsets come from rosbags
  itself: the batch's first message of that length is deserialised (the *probe*), each of
  its numeric leaves in turn has the lowest bit of its value flipped, and the probe is
  serialised again; the one byte that changes is where that leaf starts.
- A message joins the layout only if every byte outside the numeric leaves (encapsulation
  header, string and sequence lengths, string bytes) equals the probe's. Parsing positions
  depend on those bytes alone, so the offsets hold for it exactly; its columns are then a
  numpy view of the joined messages.
- Anything else (a probe that rosbags does not serialise back to the same bytes, big-endian
  CDR, more than ``MAX_LAYOUTS`` layouts in a batch, a few messages) is deserialised one by
  one by rosbags. Both paths give the same numbers (tests/drivers/test_rosmsg.py).

Columns are asked for by *path* from a probe message: ``("linear_acceleration", "x")``,
``("velocity", 2)``, so a path may depend on the message (a JointState's joint order).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tracksense.errors import RecordingError

__all__ = ["ColumnDecoder", "Path_", "get_path", "parse_path"]

Path_ = tuple[str | int, ...]
# A function of a probe message -> {column: path}; raises RecordingError when it cannot map.
Resolver = Callable[[Any], dict[str, Path_]]

NUMERIC = {
    "bool": "?",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}
MAX_LAYOUTS = 8  # layouts tried per length in a batch before falling back to rosbags
MAX_LEAVES = 4096  # a message with more numeric leaves is decoded by rosbags
MIN_FAST = 32  # fewer messages of one length: not worth probing
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags.typesys Nodetype values


def parse_path(text: str) -> Path_:
    """``"a.b[2].c"`` -> ``("a", "b", 2, "c")``."""
    out: list[str | int] = []
    for part in text.split("."):
        name, _, rest = part.partition("[")
        if not name:
            raise ValueError(f"bad field path {text!r}")
        out.append(name)
        while rest:
            index, _, rest = rest.partition("]")
            if not index.isdigit():
                raise ValueError(f"bad field path {text!r}")
            out.append(int(index))
            rest = rest.removeprefix("[")
    return tuple(out)


def get_path(msg: Any, path: Path_) -> Any:
    for step in path:
        msg = msg[step] if isinstance(step, int) else getattr(msg, step)
    return msg


def _set_path(msg: Any, path: Path_, value: Any) -> None:
    parent = get_path(msg, path[:-1])
    if isinstance(path[-1], int):
        parent[path[-1]] = value
    else:
        setattr(parent, path[-1], value)


def _leaves(fielddefs: dict[str, Any], typename: str, msg: Any, path: Path_ = ()) -> list:
    """(path, ros base type) of every numeric leaf of ``msg``."""
    out: list[tuple[Path_, str]] = []
    for name, (node, detail) in fielddefs[typename][1]:
        value = getattr(msg, name)
        here = (*path, name)
        if node == _NAME:
            out += _leaves(fielddefs, detail, value, here)
        elif node == _BASE and detail[0] in NUMERIC:
            out.append((here, detail[0]))
        elif node in (_ARRAY, _SEQUENCE):
            (inner, idetail), _ = detail
            if inner == _BASE and idetail[0] in NUMERIC:
                out += [((*here, i), idetail[0]) for i in range(len(value))]
            elif inner == _NAME:
                for i, item in enumerate(value):
                    out += _leaves(fielddefs, idetail, item, (*here, i))
    return out


def _flipped(value: Any, base: str) -> Any:
    """``value`` with the lowest bit of its representation flipped."""
    dtype = np.dtype(NUMERIC[base])
    if base == "bool":
        return not value
    arr = np.array([value], dtype=dtype)
    as_int = arr.view(f"<u{dtype.itemsize}") if dtype.itemsize > 1 else arr.view("u1")
    as_int ^= 1
    out = arr[0]
    return float(out) if dtype.kind == "f" else int(out)


class _Layout:
    """Byte offsets of the numeric leaves of one message layout, found through rosbags."""

    def __init__(self, decoder: ColumnDecoder, raw: bytes) -> None:
        msg = decoder.deserialize(raw)
        self.paths = decoder.resolve(msg)
        raw_arr = np.frombuffer(raw, np.uint8)
        leaves = _leaves(decoder.fielddefs, decoder.msgtype, msg)
        if len(leaves) > MAX_LEAVES or decoder.serialize(msg) != raw:
            raise _NoLayout
        offsets: dict[Path_, tuple[int, str]] = {}
        structure = np.ones(len(raw), bool)
        for path, base in leaves:
            probe = copy.deepcopy(msg)
            _set_path(probe, path, _flipped(get_path(msg, path), base))
            changed = np.flatnonzero(np.frombuffer(decoder.serialize(probe), np.uint8) != raw_arr)
            if len(changed) != 1:
                raise _NoLayout
            off = int(changed[0])
            offsets[path] = (off, NUMERIC[base])
            structure[off : off + np.dtype(NUMERIC[base]).itemsize] = False
        missing = [p for p in self.paths.values() if p not in offsets]
        if missing:
            raise _NoLayout
        self.structure = structure
        self.reference = raw_arr[structure]
        names = list(self.paths)
        self.dtype = np.dtype(
            {
                "names": names,
                "formats": [offsets[self.paths[n]][1] for n in names],
                "offsets": [offsets[self.paths[n]][0] for n in names],
                "itemsize": len(raw),
            }
        )


class _NoLayout(Exception):
    """This message cannot be decoded column-wise; rosbags deserialises it."""


class ColumnDecoder:
    """Columns of one topic's messages (one message type), decoded batch by batch.

    Parameters
    ----------
    typestore
        The typestore the bag's reader built (``AnyReader.typestore``).
    msgtype
        The topic's message type, e.g. ``"sensor_msgs/msg/Imu"``.
    ros1
        ROS 1 serialisation (else CDR).
    resolve
        probe message -> {column: path}.
    """

    def __init__(self, typestore: Any, msgtype: str, *, ros1: bool, resolve: Resolver) -> None:
        self.typestore = typestore
        self.fielddefs = typestore.fielddefs
        self.msgtype = msgtype
        self.ros1 = ros1
        self.resolve = resolve
        self.fast = 0  # messages decoded column-wise
        self.slow = 0  # messages deserialised one by one

    def deserialize(self, raw: bytes) -> Any:
        try:
            if self.ros1:
                return self.typestore.deserialize_ros1(raw, self.msgtype)
            return self.typestore.deserialize_cdr(raw, self.msgtype)
        except Exception as err:  # rosbags raises several types on bad bytes
            raise RecordingError(f"cannot decode a {self.msgtype} message: {err}") from err

    def serialize(self, msg: Any) -> bytes:
        if self.ros1:
            return bytes(self.typestore.serialize_ros1(msg, self.msgtype))
        return bytes(self.typestore.serialize_cdr(msg, self.msgtype))

    def decode(self, raws: Sequence[bytes]) -> dict[str, np.ndarray]:
        """{column: float64 or int64 array}, one value per message, in the order given."""
        n = len(raws)
        out: dict[str, np.ndarray] = {}
        lengths = np.fromiter(map(len, raws), np.int64, n)
        for length in np.unique(lengths):
            index = np.flatnonzero(lengths == length)
            rest = (
                self._decode_fast(raws, index, int(length), out)
                if len(index) >= MIN_FAST
                else index
            )
            for i in rest.tolist():
                self._decode_one(raws[i], i, n, out)
        return out

    def _store(
        self, out: dict[str, np.ndarray], name: str, index: Any, values: Any, n: int
    ) -> None:
        col = out.get(name)
        if col is None:
            kind = np.asarray(values).dtype.kind
            col = out[name] = np.full(n, np.nan) if kind in "fb" else np.zeros(n, np.int64)
        col[index] = values

    def _decode_fast(
        self, raws: Sequence[bytes], index: np.ndarray, length: int, out: dict[str, np.ndarray]
    ) -> np.ndarray:
        """Decode what joins a layout; return the indices left to rosbags."""
        n = len(raws)
        for _ in range(MAX_LAYOUTS):
            if len(index) == 0:
                break
            try:
                layout = _Layout(self, raws[int(index[0])])
            except _NoLayout:
                return index
            block = np.frombuffer(b"".join([raws[i] for i in index.tolist()]), np.uint8)
            block = block.reshape(len(index), length)
            same = (block[:, layout.structure] == layout.reference).all(axis=1)
            taken = index[same]
            values = block[same].copy().view(layout.dtype).ravel()
            for name in layout.paths:
                column = values[name]
                self._store(
                    out,
                    name,
                    taken,
                    column if column.dtype.kind == "f" else column.astype(np.int64),
                    n,
                )
            self.fast += len(taken)
            index = index[~same]
        return index

    def _decode_one(self, raw: bytes, i: int, n: int, out: dict[str, np.ndarray]) -> None:
        msg = self.deserialize(raw)
        for name, path in self.resolve(msg).items():
            value = get_path(msg, path)
            self._store(out, name, i, float(value) if isinstance(value, float) else value, n)
        self.slow += 1
