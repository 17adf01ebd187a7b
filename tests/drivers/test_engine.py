"""The acquisition engine's passes: a listener failure on the feed thread stops every pass,
including the ones a reader runs itself (``feed_now``), before ``on_stop`` closes the file."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

from tracksense.drivers.engine import AcquisitionEngine, Source
from tracksense.drivers.samples import CanFrame


class _Bus:
    """A driver that always has a frame (duck-typed as the engine uses a Driver)."""

    is_open = True

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def recv_all(self, timeout: float | None = None) -> list[CanFrame]:
        time.sleep(0.002)
        return [CanFrame(time.time_ns(), 1, b"\0")]


class _FailsOnTheFeed:
    """Fails in the feed thread's pass (a full disk); records passes near on_stop."""

    def __init__(self) -> None:
        self.stopping = self.stopped = False
        self.late: list[str] = []

    def on_items(self, items: Iterable[CanFrame]) -> None:
        list(items)
        if threading.current_thread().name.endswith("-feed"):
            raise OSError("disk full")
        if self.stopping or self.stopped:
            self.late.append(threading.current_thread().name)

    def on_pass(self) -> None:
        pass

    def on_stop(self) -> None:
        self.stopping = True
        time.sleep(0.3)  # closing a file takes a while
        self.stopping, self.stopped = False, True


def test_no_reader_pass_beside_or_after_on_stop_once_the_feed_failed():
    listener = _FailsOnTheFeed()
    engine: AcquisitionEngine | None = None
    reads = [0]

    def on_read(_src: Source, _items: list) -> None:
        reads[0] += 1
        assert engine is not None
        engine.feed_now() if reads[0] % 2 == 0 else engine.wake()

    engine = AcquisitionEngine(
        [Source("can", _Bus())], listener, name="t", feed_name="feed", idle_s=0.001,
        on_read=on_read,
    )  # fmt: skip
    engine.open()
    engine.start()
    deadline = time.monotonic() + 30
    while not listener.stopped and time.monotonic() < deadline:
        time.sleep(0.01)
    engine.stop()
    assert isinstance(engine.error, OSError) and listener.stopped
    assert reads[0] >= 1 and listener.late == []
