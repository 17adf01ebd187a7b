"""The live loop's threads: drivers -> StreamLogger (+ recording) -> LiveClassifier.

One reader thread per driver puts raw items (host receive time in ``t_ns``) into its own
bounded queue; one logger thread drains them in time order into
:class:`~tracksense.drivers.logger.StreamLogger` (the one decode + record path), whose
callbacks fill small numpy blocks (:class:`~tracksense.pipeline.live_core.SampleBlocks`) for a
bounded block queue; one classifier thread runs
:class:`~tracksense.pipeline.live_core.LiveClassifier` on them and sends every decision out:
to the sinks (JSON lines), as the TerrainStatus CAN frame, and (through a bounded outbox the
logger thread drains) into the recording's classification channel. A full queue drops and
counts; the recording never waits for the classifier.
"""

from __future__ import annotations

import contextlib
import heapq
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
from tracksense.drivers.logger import StreamLogger
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import DriverError, TracksenseError
from tracksense.pipeline.live_core import (
    NOT_DUE_NS,
    STREAM_IMU,
    STREAM_MOTORS,
    Decision,
    LiveClassifier,
    SampleBlocks,
)

__all__ = ["RAW_QUEUE_SIZE", "LiveRunner"]

RAW_QUEUE_SIZE = 65_536  # items per raw stream: ~30 s of CAN at 10x nominal rates
BLOCK_QUEUE_SIZE = 4096  # sample blocks waiting for the classifier
OUTBOX_SIZE = 4096  # decisions waiting to be recorded
READ_TIMEOUT_S = 0.1  # a reader notices stop() within this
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
_END = object()


class _Clock:
    """Host time -> data time. Faster-than-real-time simulation (``speed``) stretches host
    time about the start, so all streams (CAN times, serial read times) stay on one base."""

    def __init__(self, speed: float = 1.0) -> None:
        self.speed = float(speed)
        self.t0 = time.time_ns()

    def scale(self, t_ns: int) -> int:
        if self.speed == 1.0:
            return t_ns
        return self.t0 + int((t_ns - self.t0) * self.speed)

    def unscale(self, t_ns: int) -> int:
        if self.speed == 1.0:
            return t_ns
        return self.t0 + int((t_ns - self.t0) / self.speed)

    def now(self) -> int:
        return self.scale(time.time_ns())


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
        Called with every :class:`Decision` on the classifier thread (e.g. print JSON).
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
    ) -> None:
        self.classifier = classifier
        self.switch_interval_s = switch_interval_s
        self._saved_switch_interval: float | None = None
        self.config = config
        self.can_driver = can_driver
        self.imu_driver = imu_driver
        self.writer = writer
        self.sinks = list(sinks)
        self.clock = _Clock(speed)
        self.send_status = send_status
        self.model_name = model_name
        self.can_q: queue.Queue[CanFrame] = queue.Queue(queue_size)
        self.imu_q: queue.Queue[SerialChunk] = queue.Queue(queue_size)
        self.block_q: queue.Queue[Any] = queue.Queue(BLOCK_QUEUE_SIZE)
        self.outbox: queue.Queue[Decision] = queue.Queue(OUTBOX_SIZE)
        self.drops = {"can": 0, "imu": 0, "blocks": 0, "outbox": 0}
        # data time data last came in from each stream (its reader's view, for the stale
        # check: samples on their way through a batch are not silence)
        self.arrived_ns = {STREAM_IMU: 0, STREAM_MOTORS: 0}
        self.faults = {"can": 0, "imu": 0}
        self.send_errors = 0
        self.events: list[str] = []
        self.decisions: deque[Decision] = deque(maxlen=100_000)
        self.blocks = SampleBlocks(self._put_block)
        self._wake = threading.Event()  # raw item near a window end: logger, go now
        self.logger = StreamLogger(
            writer, config, on_motor=self.blocks.on_motor, on_imu=self.blocks.on_imu
        )
        self._status_db = _status_db(config)
        self._counter = 0
        self._stop = threading.Event()
        self._readers_done = threading.Event()
        self._threads: list[threading.Thread] = []
        self._log_thread: threading.Thread | None = None
        self._clf_thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._summary: dict[str, Any] | None = None
        previous = getattr(imu_driver, "raw_sink", None)

        def sink(chunk: SerialChunk) -> None:
            if previous is not None:
                previous(chunk)
            t_ns = self.clock.scale(chunk.t_ns)
            self.arrived_ns[STREAM_IMU] = t_ns
            self._put(self.imu_q, "imu", SerialChunk(t_ns, chunk.data, chunk.port))
            self._wake_if_due(STREAM_IMU, t_ns)

        imu_driver.raw_sink = sink
        # the logger thread's StreamLogger decodes the bytes; the driver need not do it too
        if hasattr(imu_driver, "decode"):
            imu_driver.decode = False

    # -- queues ------------------------------------------------------------------------
    def _put(self, q: queue.Queue[Any], name: str, item: Any) -> None:
        try:
            q.put_nowait(item)  # never block a reader: a full queue is a counted drop
        except queue.Full:
            self.drops[name] += 1

    def _wake_if_due(self, stream: str, t_ns: int) -> None:
        if t_ns >= self.blocks.due_ns[stream] - PROMPT_MARGIN_NS:
            self._wake.set()

    def _pause_s(self, stream: str, batch_s: float) -> float:
        """Wall seconds a reader may sleep before its next read: up to ``batch_s``, never
        past the prompt margin before the stream's next window end."""
        due = self.blocks.due_ns[stream]
        if batch_s <= 0 or due == NOT_DUE_NS:
            return batch_s
        left_ns = due - PROMPT_MARGIN_NS - self.clock.now()
        return min(batch_s, max(0.0, left_ns / 1e9 / self.clock.speed))

    def _put_block(self, stream: str, t_ns: np.ndarray, data: np.ndarray) -> None:
        self._put(self.block_q, "blocks", (stream, t_ns, data))

    # -- threads -----------------------------------------------------------------------
    def _read_loop(self, name: str, driver: Any) -> None:
        stream = STREAM_MOTORS if name == "can" else STREAM_IMU
        # host-stamped frames take their time at the read: no batching for them
        batch_s = 0.0 if getattr(driver, "timestamps", "") == "host" else BATCH_S
        backoff = 0.1
        while not self._stop.is_set():
            if not driver.is_open:
                try:
                    driver.open()
                except (DriverError, OSError) as err:
                    self.events.append(f"{name}: reconnect failed: {err}")
                    self._stop.wait(backoff)
                    backoff = min(2 * backoff, 2.0)
                    continue
                backoff = 0.1
            try:
                items = driver.recv_all(timeout=READ_TIMEOUT_S)
            except (DriverError, OSError) as err:
                self.faults[name] += 1
                self.events.append(f"{name}: fault: {err}")
                with contextlib.suppress(DriverError, OSError):
                    driver.close()
                self._stop.wait(backoff)
                continue
            if name == "can":  # the IMU's reads went to its raw sink during recv_all
                scale = self.clock.scale
                for f in items:
                    t_ns = scale(f.t_ns)
                    frame = CanFrame(t_ns, f.arbitration_id, f.data, f.is_extended, f.channel)
                    self._put(self.can_q, "can", frame)
                if items:
                    self.arrived_ns[STREAM_MOTORS] = self.clock.now()
                    self._wake_if_due(STREAM_MOTORS, t_ns)
            pause = self._pause_s(stream, batch_s)
            if pause > 0:
                self._stop.wait(pause)
        # the drivers stay open until stop(): the last decisions still go out on the bus

    def _log_loop(self) -> None:
        logger = self.logger
        next_flush = time.monotonic() + FLUSH_INTERVAL_S
        try:
            while True:
                done = self._readers_done.is_set()
                can_items = _drain(self.can_q)
                imu_items = _drain(self.imu_q)
                for item in heapq.merge(can_items, imu_items, key=lambda x: x.t_ns):
                    if isinstance(item, CanFrame):
                        logger.on_can_frame(item)
                    else:
                        logger.on_serial_chunk(item)
                # small blocks, handed over within BLOCK_AGE_S: fewer pushes, bounded delay
                self.blocks.flush(force=False)
                self._write_outbox()
                if self.writer is not None and time.monotonic() >= next_flush:
                    logger.flush()
                    self.writer.flush()
                    next_flush = time.monotonic() + FLUSH_INTERVAL_S
                if not can_items and not imu_items:
                    if done:
                        break
                    self._wake.wait(BATCH_S)
                    self._wake.clear()
            self.blocks.flush()
        except BaseException as err:  # disk full, bad data: stop, keep what was written
            self._error = err
            self._stop.set()
        finally:
            # the end marker is never dropped (unless the classifier thread is gone)
            while self._clf_thread is not None and self._clf_thread.is_alive():
                try:
                    self.block_q.put(_END, timeout=0.1)
                    break
                except queue.Full:
                    continue
            while self._clf_thread is not None and self._clf_thread.is_alive():
                self._write_outbox()
                time.sleep(0.01)
            self._write_outbox()
            try:
                logger.close()
            except BaseException as err:
                self._error = self._error or err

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
                try:
                    item = self.block_q.get(timeout=TICK_S)
                except queue.Empty:
                    item = None
                if item is _END:
                    self._emit(clf.finish(), live=False)
                    break
                if item is not None:
                    self._emit(self._push_block(item))
                    for stream in (STREAM_IMU, STREAM_MOTORS):  # where the next window ends
                        self.blocks.due_ns[stream] = clf.due_ns(stream)
                now = time.monotonic()
                # only when caught up: a backlog is not a silent sensor
                if now >= next_check and self.block_q.empty():
                    self._emit(clf.check_stale(self.clock.now(), self.arrived_ns))
                    next_check = now + TICK_S
        except BaseException as err:  # a model failure stops the run, recording kept
            self._error = err
            self._stop.set()

    def _push_block(self, item: tuple[str, np.ndarray, np.ndarray]) -> list[Decision]:
        """One block into the classifier; the windows it completes are computed without
        handing the GIL over on the switch timer (see HOLD_SWITCH_INTERVAL_S)."""
        if self.switch_interval_s is None:
            return self.classifier.push_block(*item)
        sys.setswitchinterval(HOLD_SWITCH_INTERVAL_S)
        try:
            return self.classifier.push_block(*item)
        finally:
            sys.setswitchinterval(self.switch_interval_s)

    def _emit(self, decisions: Iterable[Decision], *, live: bool = True) -> None:
        """Send decisions out; ``live=False`` (the windows completed at stop) has no latency."""
        for d in decisions:
            if live and d.last_sample_ns:
                d.latency_s = (time.time_ns() - self.clock.unscale(d.last_sample_ns)) / 1e9
            self.decisions.append(d)
            if self.send_status:
                self._send_status(d)
            if self.writer is not None:
                self._put(self.outbox, "outbox", d)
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
        opened = []
        for driver in (self.can_driver, self.imu_driver):
            try:
                driver.open()
            except (DriverError, OSError) as err:
                for d in opened:
                    d.close()
                if isinstance(err, DriverError):
                    raise
                raise DriverError(f"cannot open {driver}: {err}") from err
            opened.append(driver)
        for name, driver in (("can", self.can_driver), ("imu", self.imu_driver)):
            t = threading.Thread(target=self._read_loop, args=(name, driver), name=f"live-{name}")
            self._threads.append(t)
        self._log_thread = threading.Thread(target=self._log_loop, name="live-logger")
        self._clf_thread = threading.Thread(target=self._classify_loop, name="live-classifier")
        if self.switch_interval_s is not None:
            self._saved_switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(self.switch_interval_s)
        for t in (*self._threads, self._clf_thread, self._log_thread):
            t.daemon = True
            t.start()
        return self

    @property
    def threads(self) -> list[threading.Thread]:
        return [t for t in (*self._threads, self._log_thread, self._clf_thread) if t is not None]

    @property
    def failed(self) -> bool:
        return self._error is not None

    def stop(self) -> dict[str, Any]:
        """Stop reading, classify and record what is queued, close the file; the summary."""
        if self._summary is not None:
            return self._summary
        self._stop.set()
        for t in self._threads:
            t.join()
        self._readers_done.set()
        for t in (self._log_thread, self._clf_thread):
            if t is not None:
                t.join()
        for driver in (self.can_driver, self.imu_driver):
            with contextlib.suppress(DriverError, OSError):
                driver.close()
        if self._saved_switch_interval is not None:
            sys.setswitchinterval(self._saved_switch_interval)
            self._saved_switch_interval = None
        self._summary = {
            **self.classifier.counts,
            "drops": dict(self.drops),
            "faults": dict(self.faults),
            "send_errors": self.send_errors,
            "motor_samples": self.logger.stats.motor_samples,
            "imu_samples": self.logger.stats.imu_samples,
            "events": list(self.events),
            "error": "" if self._error is None else str(self._error),
        }
        if self._error is not None:
            raise TracksenseError(f"live loop failed: {self._error}") from self._error
        return self._summary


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
