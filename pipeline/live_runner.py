"""The live loop's threads: drivers -> StreamLogger (+ recording) -> LiveClassifier.

The drivers' reads go through the one acquisition engine
(:class:`~tracksense.drivers.engine.AcquisitionEngine`: a reader thread per driver, bounded
queues, backoff, the time-ordered feed) into this runner as its listener: the feed (logger)
thread decodes them with :class:`~tracksense.drivers.logger.StreamLogger` (the one decode +
record path), whose callbacks fill small numpy blocks
(:class:`~tracksense.pipeline.sample_blocks.SampleBlocks`) for a bounded block queue; one
classifier thread runs :class:`~tracksense.pipeline.live_core.LiveClassifier` on them and
sends every decision out: to the sinks (JSON lines), as the TerrainStatus CAN frame, and
(through a bounded outbox the logger thread drains) into the recording's classification
channel. A full queue drops and counts. The data that may close a window takes no thread
hand-over when the classifier is idle: its reader runs the feed's pass
(:meth:`~tracksense.drivers.engine.AcquisitionEngine.feed_now`) and the block is
classified there (each hand-over waits for a thread to be scheduled and take the GIL);
then the recording waits for that window's few ms of work. Shortly before each window end
the classifier thread runs a throwaway window of the path
(:class:`~tracksense.pipeline.live_warm.WindowWarmer`), so that the window's own work does
not start on cold caches after a hop of idling.
"""

from __future__ import annotations

import gc
import math
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.engine import DEFAULT_QUEUE_SIZE, AcquisitionEngine, DataClock, Source
from tracksense.drivers.logger import StreamLogger
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import DriverError, TracksenseError
from tracksense.pipeline.decision import Decision
from tracksense.pipeline.live_core import (
    NOT_DUE_NS,
    STREAM_IMU,
    STREAM_MOTORS,
    LiveClassifier,
)
from tracksense.pipeline.live_replay import ClassifyListener, replay_through_engine
from tracksense.pipeline.live_warm import WindowWarmer
from tracksense.pipeline.sample_blocks import SampleBlocks

__all__ = [
    "RAW_QUEUE_SIZE",
    "ClassifyListener",
    "LiveRunner",
    "live_source",
    "replay_through_engine",
]

RAW_QUEUE_SIZE = DEFAULT_QUEUE_SIZE  # items per raw stream (the engine's)
BLOCK_QUEUE_SIZE = 4096  # sample blocks waiting for the classifier
# A block that may close a window takes up to this many blocks queued before it on its own
# thread (a classifier thread not awake yet); behind more, that thread is busy, not asleep,
# and the reader goes back to its device (its kernel buffer holds well under a second)
TAKE_QUEUED_MAX = 16
OUTBOX_SIZE = 4096  # decisions waiting to be recorded
BACKOFF_MAX_S = 2.0  # longest wait between reconnect attempts
# Far from a window end nobody waits for a sample: a reader sleeps this long between reads
# and takes what piled up in one read, the logger drains the queues at the same pace. One
# wake-up per batch instead of one per frame or serial read is most of the live threads'
# CPU (a wake-up costs about as much as decoding the frame it brings).
BATCH_S = 0.05
TICK_S = 0.05  # classifier thread: stale checks at least this often (wall)
SWITCH_INTERVAL_S = 0.001  # GIL hand-over while live (see LiveRunner)
# ... and while the classifier computes a window (features + decision, a few ms): a timed
# hand-over to a reader would send it to the back of the OS run queue, which on a busy
# machine costs more than the whole window; the readers' data waits in kernel buffers.
HOLD_SWITCH_INTERVAL_S = 0.05
# From this long before a stream's next window end its reader reads at once and wakes the
# logger: the next sample may complete the window. Covers one batch sleep and the
# transport delay of a serial read.
PROMPT_MARGIN_NS = 60_000_000
FLUSH_INTERVAL_S = 1.0  # wall-time bound on what a crash can lose of the recording
# The classifier thread warms the window path (live_warm.WindowWarmer, ~2-3 ms CPU) this
# long before the data can complete the next window (wall): close to it, so that the
# caches (and a power-managed core's clock) are still warm then, but with room for the
# warm-up to end before the closing sample comes (it holds the classifier's lock) ...
WARM_BEFORE_S = 0.012
# ... and not at all with less than this left (a late wake-up would delay the window)
WARM_MIN_S = 0.005
# On a busy machine a warm-up's wall time stretches (preempted, or waiting for the GIL) and
# the window's data would wait for it under the lock: the warm-up starts at least this many
# times its longest recent wall time before the data can come, and not with less than
# that time left. Its longest time decays by this factor a warm-up, so that one slow hop
# does not move the warm-ups away from the window ends for good.
WARM_WALL_SLACK = 2.0
WARM_WALL_DECAY = 0.9
_END = object()
_SINKS = object()  # block queue marker: decisions held for the sinks (see _emit)


class LiveRunner:
    """Drivers -> StreamLogger (+ recording) -> LiveClassifier, each on its own thread.

    Parameters
    ----------
    classifier : LiveClassifier
    config : VehicleConfig
    can_driver : CanDriver
        Motor frames in; the TerrainStatus frame goes out on it (``send_status``).
    imu_driver : XsensImuDriver
        Its ``raw_sink`` is taken over (an existing sink is still called).
    writer : RecordingWriter, optional
        Raw + decoded streams and the classifier output are recorded into it.
    sinks : sequence of callables
        Called with every :class:`Decision`, one at a time, on the classifier thread or on
        the thread whose data closed the window (e.g. print JSON).
    speed : float
        Data seconds per wall second (simulation); 1 on hardware.
    send_status : bool
        Send the TerrainStatus frame on the CAN bus for every decision.
    model_name : str
        Stored with every classification record.
    queue_size : int
        Capacity of each raw queue, items.
    switch_interval_s : float or None
        The interpreter's GIL switch interval while the runner runs (restored by
        :meth:`stop`; None leaves it alone). A thread that wants the GIL waits up to one
        interval for a busy reader thread to hand it over: Python's default 5 ms is most of
        the decision and latency budget, 1 ms costs well under 1 % of a core here.
    close_early : bool
        Close a window on a stream's last sample before its end where the stream's timing
        allows it (:class:`~tracksense.features.windows.StreamingExtractor` ``close_early``:
        its next sample cannot come before the end, :mod:`~tracksense.features.early_close`):
        the IMU (its times are the device clock's, slewed) and the motors unless the CAN
        driver stamps frames on the host when it reads them (such times come in bursts).
        Else each stream's first sample after the end closes the window, up to one sample
        period later.
    warm_windows : bool
        Shortly before each window end (:data:`WARM_BEFORE_S`), the classifier thread runs a
        throwaway window of features and decision (:class:`~.live_warm.WindowWarmer`):
        on a quiet machine the window's own work then finds the caches warm. No output
        changes.
    freeze_gc : bool
        After the warm-up, move every object alive (the model, the libraries) out of the
        garbage collector's reach (``gc.freeze``) while the runner runs: a full collection
        then walks only what the loop allocated, not ~1e5 long-lived objects (tens of ms
        with the GIL held, on any thread). Undone by :meth:`stop`.
    """

    def __init__(
        self,
        classifier: LiveClassifier,
        config: VehicleConfig,
        can_driver: Any,
        imu_driver: Any,
        *,
        writer: Any = None,
        sinks: Sequence[Callable[[Decision], None]] = (),
        speed: float = 1.0,
        send_status: bool = True,
        model_name: str = "",
        queue_size: int = RAW_QUEUE_SIZE,
        switch_interval_s: float | None = SWITCH_INTERVAL_S,
        close_early: bool = True,
        warm_windows: bool = True,
        freeze_gc: bool = True,
    ) -> None:
        self.classifier = classifier
        if not classifier.extractor.source:  # its rate warnings name the bus and port
            classifier.extractor.source = live_source(can_driver, imu_driver)
        self.warmer = WindowWarmer(classifier) if warm_windows else None
        self._warmed_ns = NOT_DUE_NS  # the due time warmed for
        self._warm_wall_s = 0.0  # the longest recent warm-up, wall [s] (decaying)
        if close_early:
            host_stamped = getattr(can_driver, "timestamps", "") == "host"
            early = {STREAM_IMU} if host_stamped else {STREAM_IMU, STREAM_MOTORS}
            classifier.extractor.close_early = frozenset(early)
        self.freeze_gc = freeze_gc
        self._frozen = False
        self.switch_interval_s = switch_interval_s
        self._saved_switch_interval: float | None = None
        self.config = config
        self.can_driver = can_driver
        self.imu_driver = imu_driver
        self.writer = writer
        self.sinks = list(sinks)
        self.clock = DataClock(speed)
        self.send_status = send_status
        self.model_name = model_name
        # blocks (and markers) for the classifier, in order: appended by the feed's passes,
        # taken under the classifier's lock only (by its thread, or by the thread whose
        # block may close a window, see _put_block), so that they are pushed in order
        self.inbox: deque[Any] = deque()
        self._inbox_ready = threading.Event()
        self.outbox: queue.Queue[Decision] = queue.Queue(OUTBOX_SIZE)
        self.drops = {"blocks": 0, "outbox": 0}
        # data time data last came in from each stream (its reader's view, for the stale
        # check: samples on their way through a batch are not silence)
        self.arrived_ns = {STREAM_IMU: 0, STREAM_MOTORS: 0}
        self.send_errors = 0
        self.events: list[str] = []
        self.decisions: deque[Decision] = deque(maxlen=100_000)
        self.blocks = SampleBlocks(self._put_block)
        self.logger = StreamLogger(
            writer, config, on_motor=self.blocks.on_motor, on_imu=self.blocks.on_imu
        )
        self._status_db = _status_db(config)
        self._counter = 0
        self._clf_thread: threading.Thread | None = None
        # the classifier runs on its thread, or on the logger's for a block that may close
        # a window (see _put_block)
        self._clf_lock = threading.Lock()
        self._for_sinks: deque[Decision] = deque()  # sent out, for the sinks (see _emit)
        self._error: BaseException | None = None
        self._summary: dict[str, Any] | None = None
        self._next_flush = 0.0
        can = Source("can", can_driver, queue_size=queue_size, transform=self.clock.frame)
        imu = Source("imu", imu_driver, queue_size=queue_size, transform=self.clock.chunk)
        imu.take_over_sink(after=lambda c: self._arrived(STREAM_IMU, c.t_ns))
        # host-stamped frames take their time at the read: no batching for them
        self._batch_s = {
            "can": 0.0 if getattr(can_driver, "timestamps", "") == "host" else BATCH_S,
            "imu": BATCH_S,
        }
        self.engine = AcquisitionEngine(
            [can, imu], self, name="live", feed_name="logger", idle_s=BATCH_S,
            backoff_max_s=BACKOFF_MAX_S, pause_s=self._pause_s,
            on_read=lambda src, items: self._arrived(STREAM_MOTORS, items[-1].t_ns),
            on_event=self.events.append,
        )  # fmt: skip

    # -- queues ------------------------------------------------------------------------
    def _put(self, q: queue.Queue[Any], name: str, item: Any) -> None:
        try:
            q.put_nowait(item)  # never block a reader: a full queue is a counted drop
        except queue.Full:
            self.drops[name] += 1

    def _arrived(self, stream: str, t_ns: int) -> None:
        """A read of ``stream`` was queued (reader thread): note it; near the stream's next
        window end, wake the logger at once (the sample may complete the window)."""
        self.arrived_ns[stream] = self.clock.now()
        if t_ns >= self.blocks.due_ns[stream]:
            self.engine.feed_now()  # it may close a window: decoded and classified here
        elif t_ns >= self.blocks.due_ns[stream] - PROMPT_MARGIN_NS:
            self.engine.wake()

    def _pause_s(self, src: Source) -> float:
        """Wall seconds a reader may sleep before its next read: up to its batch time,
        never past the prompt margin before the stream's next window end."""
        batch_s = self._batch_s[src.name]
        due = self.blocks.due_ns[STREAM_MOTORS if src.name == "can" else STREAM_IMU]
        if due == NOT_DUE_NS:
            # until the first window is under way, read at once: the first reads set the
            # IMU's host-clock alignment (the smallest read delay seen), which later reads
            # cannot move back; a first read late by a batch would shift the IMU for good
            return 0.0
        if batch_s <= 0:
            return batch_s
        left_ns = due - PROMPT_MARGIN_NS - self.clock.now()
        return min(batch_s, max(0.0, left_ns / 1e9 / self.clock.speed))

    def _put_block(
        self, stream: str, t_ns: np.ndarray, data: np.ndarray, device_ns: np.ndarray | None
    ) -> None:
        """A block for the classifier (logger thread). One that may close a window is
        pushed here, after the blocks still queued before it, when the classifier's lock
        is free: handed over, it would wait for the classifier thread to wake and for the
        GIL (0.2-2 ms, several on a busy machine), on the path to the label; the recording
        waits a few ms every hop."""
        item = (stream, t_ns, data, device_ns)
        due = int(t_ns[-1]) >= self.blocks.due_ns[stream]
        if due and len(self.inbox) <= TAKE_QUEUED_MAX and self._clf_lock.acquire(blocking=False):
            try:
                self._take_inbox(defer_sinks=bool(self.sinks))  # queued before it
                self._push_block(item, defer_sinks=bool(self.sinks))
                self._update_due()
                return
            finally:
                self._clf_lock.release()
        self._enqueue(item)

    def _enqueue(self, item: Any) -> None:
        """Into the classifier's inbox (the feed's passes); a full inbox is a counted drop."""
        if len(self.inbox) >= BLOCK_QUEUE_SIZE:
            self.drops["blocks"] += 1
            return
        self.inbox.append(item)
        self._inbox_ready.set()

    def _take_inbox(self, *, defer_sinks: bool) -> None:
        """Push every block queued, in order (under the classifier's lock, off its thread):
        the sinks' markers wait for the classifier thread (one is queued again)."""
        marker = False
        while self.inbox:
            item = self.inbox.popleft()
            if item is _END:  # only the classifier thread finishes
                self.inbox.appendleft(item)
                break
            if item is _SINKS:
                marker = True
                continue
            self._push_block(item, defer_sinks=defer_sinks)
            self._update_due()
        if marker:
            self._enqueue(_SINKS)

    def _update_due(self) -> None:
        for stream in (STREAM_IMU, STREAM_MOTORS):  # where the next window ends
            self.blocks.due_ns[stream] = self.classifier.due_ns(stream)

    # -- the engine's listener (the logger thread) --------------------------------------
    def on_items(self, items: Iterable[CanFrame | SerialChunk]) -> None:
        logger = self.logger
        for item in items:
            if isinstance(item, CanFrame):
                logger.on_can_frame(item)
            else:
                logger.on_serial_chunk(item)

    def on_pass(self) -> None:
        # small blocks, handed over within BLOCK_AGE_S: fewer pushes, bounded delay
        self.blocks.flush(force=False)
        self._write_outbox()
        if self.writer is not None and time.monotonic() >= self._next_flush:
            self.logger.flush()
            self.writer.flush()
            self._next_flush = time.monotonic() + FLUSH_INTERVAL_S

    def on_stop(self) -> None:
        if self.engine.error is None:
            self.blocks.flush()
        self.inbox.append(_END)  # never dropped
        self._inbox_ready.set()
        while self._clf_thread is not None and self._clf_thread.is_alive():
            self._write_outbox()
            time.sleep(0.01)
        self._write_outbox()
        self.logger.close()

    def _write_outbox(self) -> None:
        if self.writer is None:
            return
        for d in _drain(self.outbox):
            self.writer.write_classification(
                d.t_ns,
                label=d.label,
                classes=list(d.probabilities),
                probabilities=list(d.probabilities.values()),
                valid=d.valid,
                reason=d.reason,
                model=self.model_name,
                t_start_ns=_ns(self.classifier.t0_ns, d.t_start),
                t_end_ns=_ns(self.classifier.t0_ns, d.t_end),
            )

    def _classify_loop(self) -> None:
        clf = self.classifier
        next_check = time.monotonic()
        try:
            while True:
                wait_s = self._warm_in_s()
                if not self.inbox:
                    self._inbox_ready.wait(timeout=min(TICK_S, max(wait_s, 0.0)))
                self._inbox_ready.clear()  # what was appended before is in the inbox
                item = None
                with self._clf_lock:
                    if self.inbox and self.inbox[0] is _END:  # every block before it pushed
                        self._emit(clf.finish(), live=False)
                        break
                    if self.inbox:
                        item = self.inbox.popleft()
                        if item is not _SINKS:
                            self._push_block(item)
                            self._update_due()
                if item is None and wait_s <= TICK_S:
                    self._warm()
                if item is _SINKS:
                    self._deliver_held()
                now = time.monotonic()
                # only when caught up: a backlog is not a silent sensor
                if now >= next_check and not self.inbox:
                    with self._clf_lock:
                        self._emit(clf.check_stale(self.clock.now(), self.arrived_ns))
                    next_check = now + TICK_S
        except BaseException as err:  # a model failure stops the run, recording kept
            self._error = err
            self.engine.fail(err)

    def _warm_in_s(self) -> float:
        """Wall seconds until the window path is to be warmed for the next window end
        (``inf``: not now; with no warmer, before the ends are known, or done)."""
        due = max(self.blocks.due_ns.values())
        if self.warmer is None or due == NOT_DUE_NS or due == self._warmed_ns:
            return math.inf
        end_ns = self.clock.end_ns
        if end_ns is not None and due > end_ns:
            # the data clock stops first: that window closes only at finish(), and the
            # wait would stay a small constant (a near-busy loop): wait with the tick
            return math.inf
        return (due - self.clock.now()) / 1e9 / self.clock.speed - self._warm_before_s()

    def _warm_before_s(self) -> float:
        """Wall seconds before the data can complete a window that its warm-up starts."""
        return max(WARM_BEFORE_S, WARM_WALL_SLACK * self._warm_wall_s)

    def _warm(self) -> None:
        """Warm the window path once per window end, when nothing is queued and the data
        cannot complete the window within :data:`WARM_MIN_S` (classifier thread)."""
        due = max(self.blocks.due_ns.values())
        if self.warmer is None or due == NOT_DUE_NS or due == self._warmed_ns:
            return
        left_s = (due - self.clock.now()) / 1e9 / self.clock.speed
        if left_s > self._warm_before_s():
            return
        self._warmed_ns = due
        if left_s < max(WARM_MIN_S, self._warm_wall_s) or self.inbox:
            return
        with self._clf_lock:
            if due == max(self.blocks.due_ns.values()):  # no window closed meanwhile
                tick = time.perf_counter()
                self.warmer.run(stop=lambda: bool(self.inbox))
                wall = time.perf_counter() - tick
                self._warm_wall_s = max(wall, WARM_WALL_DECAY * self._warm_wall_s)

    def _push_block(
        self,
        item: tuple[str, np.ndarray, np.ndarray, np.ndarray | None],
        *,
        defer_sinks: bool = False,
    ) -> None:
        """One block into the classifier; the windows it completes are computed and sent
        out without handing the GIL over on the switch timer (see HOLD_SWITCH_INTERVAL_S):
        restored before the send, it went to a waiting thread first (+1-6 ms under load)."""
        if self.switch_interval_s is None:
            self._emit(self.classifier.push_block(*item), defer_sinks=defer_sinks)
            return
        sys.setswitchinterval(HOLD_SWITCH_INTERVAL_S)
        try:
            self._emit(self.classifier.push_block(*item), defer_sinks=defer_sinks)
        finally:
            sys.setswitchinterval(self.switch_interval_s)

    def _emit(
        self, decisions: Iterable[Decision], *, live: bool = True, defer_sinks: bool = False
    ) -> None:
        """Send decisions out; ``live=False`` (the windows completed at stop) has no latency.
        ``defer_sinks`` (a window classified on the thread its data came on): the status
        frame and the recording's outbox at once, the sinks on the classifier thread, which
        a sink that blocks (a stalled stdout) may stall, as before, not a reader."""
        if not defer_sinks:
            self._deliver_held()  # the sinks see the decisions in their order
        for d in decisions:
            if live and d.last_sample_ns:
                d.latency_s = (time.time_ns() - self.clock.unscale(d.last_sample_ns)) / 1e9
                if d.closed_ns:
                    d.wait_s = max(0.0, (d.closed_ns - d.last_sample_ns) / 1e9 / self.clock.speed)
                    d.handover_s = (d.pushed_wall_ns - self.clock.unscale(d.closed_ns)) / 1e9
            self.decisions.append(d)
            if self.send_status:
                self._send_status(d)
            if self.writer is not None:
                self._put(self.outbox, "outbox", d)
            if defer_sinks:
                self._for_sinks.append(d)
                continue
            for sink in self.sinks:
                sink(d)
        if defer_sinks and self._for_sinks:
            self._enqueue(_SINKS)  # the sinks keep their order (a dropped one: the next)

    def _deliver_held(self) -> None:
        """The sinks' decisions held by :meth:`_emit` (classifier thread)."""
        while self._for_sinks:
            d = self._for_sinks.popleft()
            for sink in self.sinks:
                sink(d)

    def _send_status(self, d: Decision) -> None:
        from tracksense.drivers.can_bus import encode_terrain_status

        frame = encode_terrain_status(
            self._status_db,
            class_id=d.class_id,
            confidence=min(max(d.confidence, 0.0), 1.0),
            valid=d.valid,
            reason=d.reason,
            counter=self._counter,
            t_ns=d.t_ns,
        )
        self._counter += 1
        try:
            self.can_driver.send(frame)
        except DriverError as err:
            self.send_errors += 1
            self.events.append(f"status frame: {err}")

    # -- life cycle --------------------------------------------------------------------
    def start(self) -> LiveRunner:
        """Open both drivers (DriverError when one cannot be reached) and start the threads."""
        self.classifier.warm_up()
        self.engine.open()
        if self.freeze_gc:  # after open: a driver that cannot be reached leaves it as it was
            gc.collect()
            gc.freeze()
            self._frozen = True
        try:
            self._clf_thread = threading.Thread(target=self._classify_loop, name="live-classifier")
            self._clf_thread.daemon = True
            if self.switch_interval_s is not None:
                self._saved_switch_interval = sys.getswitchinterval()
                sys.setswitchinterval(self.switch_interval_s)
            self._clf_thread.start()
            self.engine.start()
        except BaseException:
            self._restore_process_state()  # the process goes on without this runner
            self.engine.stop()  # joins what started, closes the drivers
            raise
        return self

    def _restore_process_state(self) -> None:
        """Undo what start() set process-wide: the switch interval and the frozen gc."""
        if self._saved_switch_interval is not None:
            sys.setswitchinterval(self._saved_switch_interval)
            self._saved_switch_interval = None
        if self._frozen:
            gc.unfreeze()
            self._frozen = False

    @property
    def threads(self) -> list[threading.Thread]:
        clf = [self._clf_thread] if self._clf_thread is not None else []
        return [*self.engine.threads, *clf]

    @property
    def failed(self) -> bool:
        return self._error is not None or self.engine.error is not None

    def stop(self) -> dict[str, Any]:
        """Stop reading, classify and record what is queued, close the file; the summary."""
        if self._summary is not None:
            return self._summary
        # the drivers close after the last decision went out on the bus (the feed's
        # on_stop waits for the classifier)
        self.engine.stop()
        if self._clf_thread is not None:
            self._clf_thread.join()
        self._restore_process_state()
        self._error = self._error or self.engine.error
        sources = {src.name: src for src in self.engine.sources}
        self._summary = {
            **self.classifier.counts,
            "late_samples": self.classifier.late_samples,
            "warmed": self.warmer.runs if self.warmer is not None else 0,
            "drops": {**{k: v.drops for k, v in sources.items()}, **self.drops},
            "faults": {k: v.faults for k, v in sources.items()},
            "send_errors": self.send_errors,
            "motor_samples": self.logger.stats.motor_samples,
            "imu_samples": self.logger.stats.imu_samples,
            "events": list(self.events),
            "error": "" if self._error is None else str(self._error),
        }
        if self._error is not None:
            raise TracksenseError(f"live loop failed: {self._error}") from self._error
        return self._summary


def live_source(can_driver: Any, imu_driver: Any) -> str:
    """What a live run's warnings name as their source (a replay names its file): the CAN
    bus (``interface:channel``) and the IMU's serial port."""
    can = getattr(can_driver, "name", "") or type(can_driver).__name__
    imu = getattr(imu_driver, "port", "") or type(imu_driver).__name__
    return f"live (CAN {can}, IMU {imu})"


def _drain(q: queue.Queue[Any], limit: int = 4096) -> list[Any]:
    out = []
    for _ in range(limit):
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            break
    return out


def _ns(t0_ns: int | None, t: float) -> int:
    return 0 if t0_ns is None or not math.isfinite(t) else t0_ns + round(t * 1e9)


def _status_db(config: VehicleConfig) -> Any:
    """The vehicle's DBC when it defines TerrainStatus, else None (the default DBC)."""
    from tracksense.drivers.can_bus import TERRAIN_STATUS, load_dbc

    db = load_dbc(config.dbc_path())
    return db if any(m.name == TERRAIN_STATUS for m in db.messages) else None
