"""A recording as a driver: the raw CAN frames or serial reads of an MCAP file, chunk by
chunk, so that a recording goes through the same
:class:`~tracksense.drivers.engine.AcquisitionEngine` as the hardware (replay = live).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

from tracksense.drivers.base import Driver
from tracksense.drivers.recording import topics
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import RecordingError

__all__ = ["RecordingDriver"]


class RecordingDriver(Driver[CanFrame | SerialChunk]):
    """The raw items of one stream of a recording (``"can"`` or ``"imu"``).

    Parameters
    ----------
    path : str or Path
        A finished tracksense recording with raw streams.
    stream : {"can", "imu"}
    realtime : bool
        Hand each chunk's items over no earlier than their own times (from the first item
        at the first read), as the hardware would; else as fast as they are read.

    Attributes
    ----------
    done : bool
        Every item has been handed over.
    """

    def __init__(self, path: str | Path, stream: str, *, realtime: bool = False) -> None:
        super().__init__()
        if stream not in ("can", "imu"):
            raise ValueError(f"stream {stream!r}: 'can' or 'imu'")
        self.path = Path(path)
        self.stream = stream
        self.realtime = realtime
        self.done = False
        self._chunks: Iterator[list[CanFrame | SerialChunk]] | None = None
        self._origin: tuple[int, float] | None = None

    def _open_internal(self) -> None:
        from tracksense.drivers.recording.reader import open_stream

        if self._chunks is None:  # a reopen continues where it was
            self._chunks = self._items(open_stream(self.path, raw=True))

    def _items(self, stream: object) -> Iterator[list[CanFrame | SerialChunk]]:
        from tracksense.drivers.recording.reader import can_block_of, serial_block_of

        topic = topics.TOPIC_CAN_RAW if self.stream == "can" else topics.TOPIC_SERIAL_RAW
        seen = False
        for chunk in stream:  # type: ignore[attr-defined]
            parts = chunk.raw.get(topic, [])
            if not parts:
                continue
            seen = True
            block = can_block_of(parts) if self.stream == "can" else serial_block_of(parts)
            yield list(block.frames() if self.stream == "can" else block.chunks())
        if not seen:
            raise RecordingError(f"{self.path}: no raw {self.stream} stream to replay")

    def _recv_internal(self, timeout: float | None) -> list[CanFrame | SerialChunk]:
        assert self._chunks is not None
        items = next(self._chunks, None)
        if items is None:
            self.done = True
            time.sleep(min(timeout or 0.0, 0.01))  # nothing more: as an idle bus
            return []
        if self.realtime and items:
            if self._origin is None:
                self._origin = (items[0].t_ns, time.monotonic())
            due = self._origin[1] + (items[-1].t_ns - self._origin[0]) / 1e9
            time.sleep(max(0.0, due - time.monotonic()))
        return items
