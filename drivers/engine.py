"""One acquisition engine: driver sources in, one time-ordered feed of raw items out.

Modelled on python-can's ``Notifier``: one reader thread per source (a
:class:`~tracksense.drivers.base.Driver`) puts raw items (:class:`CanFrame`,
:class:`SerialChunk`, host receive time in ``t_ns``) into its own bounded queue (full: a
counted drop, the reader never blocks); one feed thread drains the queues, merges them by
time and hands the items to a :class:`Listener` (a reader whose item matters now may run
that pass itself, :meth:`AcquisitionEngine.feed_now`). The recorder (a listener that writes MCAP)
and the live loop (a listener that decodes and classifies) share it, so backoff, drop
counting, silence detection and the stop sequence exist once.

Faults: a :class:`DriverError` or :class:`OSError` in a reader is an event; the other
sources keep going and the reader reopens its driver with exponential backoff. A source with
no data for its ``silence_s`` is reported once (``"imu silent for 0.3 s"``) and again when
data comes back (``"imu: data again"``).
"""

from __future__ import annotations

import contextlib
import heapq
import queue
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from tracksense.drivers.base import Driver
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import DriverError

__all__ = ["DEFAULT_QUEUE_SIZE", "AcquisitionEngine", "DataClock", "Listener", "Source"]

DEFAULT_QUEUE_SIZE = 65_536  # items per source: ~30 s of CAN at 10x nominal rates
READ_TIMEOUT_S = 0.1  # a reader notices stop() within this
FEED_BATCH = 4096  # most items taken from one queue before looking at the next

Item = CanFrame | SerialChunk


def _t_ns(item: Item) -> int:
    return item.t_ns


class DataClock:
    """Host time -> data time. Hardware played ``speed`` times faster than real time (the
    simulator) stretches host time about the start, so that every stream (CAN times,
    serial read times) stays on one base, the data's own."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = float(speed)
        self.t0 = time.time_ns()
        # where the data ends, when it is known to (a simulated schedule): the data clock
        # stops there, so that the end of the data is no silence of the sensors
        self.end_ns: int | None = None

    def scale(self, t_ns: int) -> int:
        if self.speed == 1.0:
            return t_ns
        return self.t0 + int((t_ns - self.t0) * self.speed)

    def unscale(self, t_ns: int) -> int:
        if self.speed == 1.0:
            return t_ns
        return self.t0 + int((t_ns - self.t0) / self.speed)

    def now(self) -> int:
        now = self.scale(time.time_ns())
        return now if self.end_ns is None else min(now, self.end_ns)

    def frame(self, f: CanFrame) -> CanFrame:
        """``f`` stamped on the data's clock."""
        return CanFrame(self.scale(f.t_ns), f.arbitration_id, f.data, f.is_extended, f.channel)

    def chunk(self, c: SerialChunk) -> SerialChunk:
        """``c`` stamped on the data's clock."""
        return SerialChunk(self.scale(c.t_ns), c.data, c.port)


class Listener(Protocol):
    """What the feed calls, in this order, one call at a time: on the feed thread, or on a
    reader's in a pass it runs (:meth:`AcquisitionEngine.feed_now`); ``on_stop`` on the feed."""

    def on_items(self, items: Iterable[Item]) -> None:
        """Raw items of every source, in time order (ties: source order)."""

    def on_pass(self) -> None:
        """After each pass over the queues (flush partial blocks, periodic work)."""

    def on_stop(self) -> None:
        """After the last items, once the readers have stopped (close what is open)."""


@dataclass
class Source:
    """One driver and its live state, shared by its reader, the feed and status lines.

    ``raw_sink``: the driver hands its reads to a sink (an IMU driver's serial chunks)
    instead of returning them; the engine takes the sink over (an existing one is still
    called). ``transform`` maps each item before it is queued (e.g. a clock scale).
    """

    name: str
    driver: Driver[Any]
    silence_s: float = float("inf")
    queue_size: int = DEFAULT_QUEUE_SIZE
    transform: Callable[[Item], Item] | None = None
    queue: queue.Queue[Item] = field(init=False)
    items: int = 0
    drops: int = 0
    faults: int = 0
    reconnects: int = 0
    connected: bool = False
    last_error: str = ""
    last_item: float = 0.0  # time.monotonic() of the last item queued
    silent: bool = False
    via_sink: bool = False

    def __post_init__(self) -> None:
        self.queue = queue.Queue(self.queue_size)

    def put(self, item: Item) -> Item:
        """Queue one item (transformed); the item as queued (or dropped)."""
        if self.transform is not None:
            item = self.transform(item)
        try:
            self.queue.put_nowait(item)  # never block the reader: a full queue is a drop
        except queue.Full:
            self.drops += 1
            return item
        self.items += 1
        self.last_item = time.monotonic()
        return item

    def take_over_sink(self, after: Callable[[Item], None] | None = None) -> None:
        """Queue what the driver hands its ``raw_sink`` (and decode nothing in the driver:
        the listener decodes the raw stream once); ``after`` gets each item as queued."""
        drv: Any = self.driver
        if not hasattr(drv, "raw_sink"):
            return
        self.via_sink = True
        if hasattr(drv, "decode"):
            drv.decode = False
        previous = drv.raw_sink

        def sink(chunk: SerialChunk) -> None:
            if previous is not None:
                previous(chunk)
            queued = self.put(chunk)
            if after is not None:
                after(queued)

        drv.raw_sink = sink


class AcquisitionEngine:
    """Sources -> reader threads -> bounded queues -> one feed thread -> a listener.

    Parameters
    ----------
    sources : sequence of Source
    listener : Listener
    name : str
        Thread name prefix (``{name}-{source}`` readers, ``{name}-{feed_name}`` the feed).
    feed_name : str
    idle_s : float
        Feed pause when every queue is empty (:meth:`wake` ends it early).
    backoff_initial_s, backoff_max_s : float
        Reconnect backoff: first wait and cap, s.
    pause_s : callable, optional
        ``pause_s(source)``: seconds a reader sleeps after a read (0: read again at once);
        it then takes what piled up in one read instead of waking for every item.
    on_read : callable, optional
        ``on_read(source, items)`` on the reader thread after each read that queued items.
    on_event : callable
        One line per fault, reconnect or silence.
    """

    def __init__(
        self,
        sources: Sequence[Source],
        listener: Listener,
        *,
        name: str,
        feed_name: str,
        idle_s: float,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 2.0,
        pause_s: Callable[[Source], float] | None = None,
        on_read: Callable[[Source, list[Item]], None] | None = None,
        on_event: Callable[[str], None] = lambda _line: None,
    ) -> None:
        self.sources = list(sources)
        self.listener = listener
        self.name, self.feed_name = name, feed_name
        self.idle_s = idle_s
        self.backoff_initial_s, self.backoff_max_s = backoff_initial_s, backoff_max_s
        self.pause_s, self.on_read, self.on_event = pause_s, on_read, on_event
        self.error: BaseException | None = None
        self.started = 0.0
        self._wake = threading.Event()
        self._pass_lock = threading.Lock()  # one pass at a time (the feed's or a reader's)
        self._listener_failed = False
        self._stop = threading.Event()
        self._readers_done = threading.Event()
        self._readers: list[threading.Thread] = []
        self._feed: threading.Thread | None = None
        self._stopped = False

    # -- life cycle --------------------------------------------------------------------
    def open(self) -> None:
        """Open every driver (DriverError naming the first that cannot be reached)."""
        for src in self.sources:
            try:
                src.driver.open()
            except (DriverError, OSError) as err:
                for other in self.sources:
                    with contextlib.suppress(DriverError, OSError):
                        other.driver.close()
                if isinstance(err, DriverError):
                    raise
                raise DriverError(f"{src.name}: cannot open: {err}") from err
            src.connected = True
            src.reconnects = 1

    def start(self) -> AcquisitionEngine:
        """Start the readers and the feed (after :meth:`open`)."""
        self.started = time.monotonic()
        for src in self.sources:
            src.last_item = 0.0
            t = threading.Thread(
                target=self._read_loop, args=(src,), name=f"{self.name}-{src.name}"
            )
            self._readers.append(t)
        self._feed = threading.Thread(target=self._feed_loop, name=f"{self.name}-{self.feed_name}")
        for t in (*self._readers, self._feed):
            t.daemon = True
            t.start()
        return self

    @property
    def threads(self) -> list[threading.Thread]:
        return [*self._readers, *([self._feed] if self._feed is not None else [])]

    @property
    def stopping(self) -> threading.Event:
        return self._stop

    def wake(self) -> None:
        """End the feed's idle pause now (an item that matters has been queued)."""
        self._wake.set()

    def feed_now(self) -> None:
        """Run a pass over the queues on the calling thread (a reader that queued an item
        that matters) when the feed is not in one, else wake it: the item reaches the
        listener without waiting for the feed thread to be scheduled and take the GIL."""
        if not self._listener_failed and self._pass_lock.acquire(blocking=False):
            try:
                if self._listener_failed or self._stop.is_set():
                    return  # failed or stopping since the check: the feed finishes alone
                self._pass()
            except BaseException as err:  # the listener's failure, not the reader's driver
                self._listener_failed = True
                self.fail(err)
            finally:
                self._pass_lock.release()
        else:
            self._wake.set()

    def stop(self) -> None:
        """Stop reading, feed what is queued, let the listener finish, close the drivers."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        for t in self._readers:
            t.join()
        self._readers_done.set()
        self._wake.set()
        if self._feed is not None:
            self._feed.join()
        for src in self.sources:
            with contextlib.suppress(DriverError, OSError):
                src.driver.close()
            src.connected = False

    def fail(self, err: BaseException) -> None:
        """Stop the run for a listener failure (kept in :attr:`error`)."""
        self.error = self.error or err
        self._stop.set()

    # -- threads -----------------------------------------------------------------------
    def _reopen(self, src: Source, backoff: float) -> float | None:
        """Reopen a closed driver: None once open, else the next backoff."""
        try:
            src.driver.open()
        except (DriverError, OSError) as err:
            src.last_error = str(err)
            self.on_event(f"{src.name}: reconnect failed ({err}); next try in {backoff:.1f} s")
            self._stop.wait(backoff)
            return min(backoff * 2, self.backoff_max_s)
        src.connected = True
        src.reconnects += 1
        self.on_event(f"{src.name}: reconnected")
        return None

    def _read_loop(self, src: Source) -> None:
        try:
            self._read(src)
        except BaseException as err:  # not a driver fault (bad data, a bug): stop the run
            self.fail(err)

    def _read(self, src: Source) -> None:
        driver = src.driver
        backoff = self.backoff_initial_s
        while not self._stop.is_set():
            if not driver.is_open:
                after = self._reopen(src, backoff)
                if after is not None:
                    backoff = after
                    continue
                backoff = self.backoff_initial_s
            try:
                items = driver.recv_all(timeout=READ_TIMEOUT_S)
            except (DriverError, OSError) as err:
                src.faults += 1
                src.connected = False
                src.last_error = str(err)
                self.on_event(f"{src.name}: fault: {err}; the other streams go on, reconnecting")
                with contextlib.suppress(DriverError, OSError):
                    driver.close()
                self._stop.wait(backoff)
                continue
            if items and not src.via_sink:
                for item in items:
                    src.put(item)
                if self.on_read is not None:
                    self.on_read(src, items)
            pause = self.pause_s(src) if self.pause_s is not None else 0.0
            if pause > 0:
                self._stop.wait(pause)

    def _drain(self) -> list[list[Item]]:
        out = []
        for src in self.sources:
            batch: list[Item] = []
            for _ in range(FEED_BATCH):
                try:
                    batch.append(src.queue.get_nowait())
                except queue.Empty:
                    break
            out.append(batch)
        return out

    def _check_silence(self) -> None:
        now = time.monotonic()
        for src in self.sources:
            gap = now - (src.last_item or self.started)
            if not src.silent and gap > src.silence_s:
                src.silent = True
                self.on_event(f"{src.name} silent for {gap:.1f} s")
            elif src.silent and gap <= src.silence_s:
                src.silent = False
                self.on_event(f"{src.name}: data again")

    def _pass(self) -> bool:
        """One pass over the queues into the listener (under the pass lock); any items."""
        batches = [b for b in self._drain() if b]
        # each source is in time order; merged, splits and chunks cut by data time
        if len(batches) > 1:
            self.listener.on_items(heapq.merge(*batches, key=_t_ns))
        elif batches:
            self.listener.on_items(batches[0])
        self._check_silence()
        self.listener.on_pass()
        return bool(batches)

    def _feed_loop(self) -> None:
        try:
            while not self._listener_failed:  # in a pass a reader ran (feed_now)
                done = self._readers_done.is_set()
                with self._pass_lock:
                    found = self._pass()
                if not found:
                    if done:
                        break
                    self._wake.wait(self.idle_s)
                    self._wake.clear()
        except BaseException as err:  # disk full, bad data: stop, keep what was written
            self._listener_failed = True  # no reader runs a pass after this
            self.fail(err)
        finally:
            # under the pass lock: a reader's feed_now never runs a pass beside on_stop
            with self._pass_lock:
                try:
                    self.listener.on_stop()
                except BaseException as err:
                    self.error = self.error or err
