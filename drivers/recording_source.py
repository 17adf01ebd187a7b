"""A recording as a driver: the raw CAN frames or serial reads of an MCAP file, chunk by
chunk, so that a recording goes through the same
:class:`~tracksense.drivers.engine.AcquisitionEngine` as the hardware (replay = live).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from tracksense.drivers.base import Driver
from tracksense.drivers.recording import topics
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import RecordingError

__all__ = ["RecordingDriver", "ReplayClock"]


class ReplayClock:
    """Data time -> wall time of a paced replay, shared by a recording's drivers so that
    every stream keeps one time base: the first item any of them hands over is due at once,
    the others ``speed`` data seconds per wall second after it."""

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed {speed!r}: > 0")
        self.speed = float(speed)
        self._origin: tuple[int, float] | None = None
        self._lock = threading.Lock()

    def data_now(self, t_first_ns: int) -> int:
        """The data time due now (the origin set at ``t_first_ns`` by the first call)."""
        with self._lock:
            if self._origin is None:
                self._origin = (t_first_ns, time.monotonic())
            t0, wall0 = self._origin
        return t0 + int((time.monotonic() - wall0) * self.speed * 1e9)

    def wait_s(self, t_ns: int, now_ns: int) -> float:
        """Wall seconds until data time ``t_ns`` is due (data time ``now_ns`` is now)."""
        return (t_ns - now_ns) / 1e9 / self.speed


class RecordingDriver(Driver[CanFrame | SerialChunk]):
    """The raw items of one stream of a recording (``"can"`` or ``"imu"``).

    Parameters
    ----------
    path : str or Path
        A finished tracksense recording with raw streams.
    stream : {"can", "imu"}
    realtime : bool
        Hand each item over no earlier than its own time (relative to the first item), as
        the hardware would; else each chunk's items as fast as they are read.
    speed : float
        Data seconds per wall second when ``realtime`` (as ``live --sim --speed``).
    clock : ReplayClock, optional
        Shared by the drivers of one replay (default: one of its own at ``speed``).
    on_warning : callable, optional
        Gets the reader's warning lines (a damaged chunk); default: the reader's own.

    Attributes
    ----------
    done : bool
        Every item has been handed over.
    recording : RecordingStream or None
        The stream read (its ``info`` once consumed: finished, damaged chunks).
    """

    def __init__(
        self,
        path: str | Path,
        stream: str,
        *,
        realtime: bool = False,
        speed: float = 1.0,
        clock: ReplayClock | None = None,
        on_warning: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__()
        if stream not in ("can", "imu"):
            raise ValueError(f"stream {stream!r}: 'can' or 'imu'")
        self.path = Path(path)
        self.stream = stream
        self.realtime = realtime
        self.clock = clock if clock is not None else ReplayClock(speed)
        self.on_warning = on_warning
        self.done = False
        self.recording: Any = None
        self._chunks: Iterator[list[CanFrame | SerialChunk]] | None = None
        self._ahead: list[CanFrame | SerialChunk] = []  # read, not yet due (realtime)

    def _open_internal(self) -> None:
        from tracksense.drivers.recording.reader import open_stream

        if self._chunks is None:  # a reopen continues where it was
            self.recording = open_stream(self.path, raw=True, on_warning=self.on_warning)
            self._chunks = self._items(self.recording)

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
        if not self._ahead:
            items = next(self._chunks, None)
            if items is None:
                self.done = True
                time.sleep(min(timeout or 0.0, 0.01))  # nothing more: as an idle bus
                return []
            if not self.realtime:
                return items
            self._ahead = items
        return self._due(timeout)

    def _due(self, timeout: float | None) -> list[CanFrame | SerialChunk]:
        """The items read ahead whose time has come, after waiting (up to ``timeout``) for
        the first of them; the rest stay for the next read."""
        now = self.clock.data_now(self._ahead[0].t_ns)
        wait = self.clock.wait_s(self._ahead[0].t_ns, now)
        if wait > 0:
            if timeout is not None and wait > timeout:
                time.sleep(timeout)
                return []
            time.sleep(wait)
            now = self.clock.data_now(self._ahead[0].t_ns)
        n = 1
        while n < len(self._ahead) and self._ahead[n].t_ns <= now:
            n += 1
        out, self._ahead = self._ahead[:n], self._ahead[n:]
        return out
