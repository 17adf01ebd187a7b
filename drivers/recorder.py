"""The live recorder: drivers -> bounded queues -> one writer thread -> MCAP files.

The sources (:class:`~tracksense.drivers.can_driver.CanDriver`,
:class:`~tracksense.drivers.serial_imu.XsensImuDriver`) go through the one acquisition
engine (:class:`~tracksense.drivers.engine.AcquisitionEngine`: a reader thread and a bounded
queue each, a full queue a counted drop that never blocks the reader); this recorder is its
listener: the feed (writer) thread hands the raw items, in time order, to
:class:`~tracksense.drivers.logger.StreamLogger` (the one decode + write path), so raw and
decoded blocks, host and device times, all go to the file.

Crash safety: the writer closes a chunk whenever the data time passes one second, and this
recorder also flushes at least once per second of wall time, so a SIGKILL loses at most about
the last second. :meth:`Recorder.stop` (and SIGINT/SIGTERM in :meth:`Recorder.run`) writes
the summary section.

Splits (as rosbag2 does): with ``split_size_bytes`` or ``split_duration_s`` the output
``run.mcap`` becomes ``run_0000.mcap``, ``run_0001.mcap``, ... in the same folder, each one a
complete recording with the same metadata (the run's ``run_id``, plus ``split_index``) and
the label. A split ends
when its data time reaches ``split_duration_s``, or at the first flush (<= 1 s) after its file
reaches ``split_size_bytes``. Without a split option the file is ``out_path`` itself.

Faults: a :class:`DriverError` or :class:`OSError` in a reader (bus off, adapter unplugged,
serial port gone) is reported as an event, the other streams keep recording, and the reader
reopens its driver with exponential backoff (``backoff_initial_s`` doubling up to
``backoff_max_s``). A stream with no data for ``silence_periods`` of its nominal period is
reported (``"imu silent for 0.3 s"``) and shown in the status line until it comes back.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from tracksense.config import VehicleConfig
from tracksense.drivers.base import Driver
from tracksense.drivers.can_driver import CanDriver
from tracksense.drivers.engine import (
    DEFAULT_QUEUE_SIZE,
    AcquisitionEngine,
    DataClock,
    Source,
)
from tracksense.drivers.logger import StreamLogger, open_recording
from tracksense.drivers.recording import topics
from tracksense.drivers.recording.writer import (
    META_RUN_ID,
    META_SPLIT_INDEX,
    RecordingWriter,
    new_run_id,
)
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.drivers.serial_imu import XsensImuDriver
from tracksense.drivers.stop_signals import StopSignals
from tracksense.errors import RecordingError

__all__ = [
    "DEFAULT_QUEUE_SIZE",
    "META_RUN_ID",
    "META_SPLIT_INDEX",
    "STREAM_CAN",
    "STREAM_IMU",
    "Recorder",
    "format_status",
    "split_path",
]

STREAM_CAN = "can"
STREAM_IMU = "imu"
SOURCE_RECORDER = "recorder"
META_CAN = "can_bus"
META_IMU_PORT = "imu_port"

IDLE_SLEEP_S = 0.005  # writer pause when both queues are empty
FLUSH_INTERVAL_S = 1.0  # wall-time bound on what a SIGKILL can lose
BLOCK_S = 0.5  # span of one stored block, s of data time
MONITOR_TICK_S = 0.05

log = logging.getLogger(__name__)


def split_path(out_path: str | Path, index: int | None) -> Path:
    """Path of split ``index`` of ``out_path`` (``run.mcap`` -> ``run_0003.mcap``);
    ``index=None`` (no splitting) gives ``out_path`` itself."""
    p = Path(out_path)
    if index is None:
        return p
    return p.with_name(f"{p.stem}_{index:04d}{p.suffix or '.mcap'}")


class Recorder:
    """Record the vehicle's CAN bus and IMU into MCAP files.

    Parameters
    ----------
    config : VehicleConfig
        Vehicle config (DBC, signal roles, nominal rates, IMU frame); stored in the metadata.
    out_path : str or Path
        Output ``.mcap``; with splitting, the base of the split names (see :func:`split_path`).
    label : str, optional
        Terrain label written into every split.
    duration_s : float, optional
        :meth:`run` stops after this many seconds of wall time.
    split_size_bytes : int, optional
        Start a new split once the current file reaches this size.
    split_duration_s : float, optional
        Start a new split after this span of data time, s.
    can_driver : CanDriver, optional
        Default ``CanDriver.from_config(config)``.
    imu_driver : XsensImuDriver, optional
        Default ``XsensImuDriver.from_config(config)``. Its ``raw_sink`` is taken over (an
        existing sink is still called). A driver without ``raw_sink`` must yield SerialChunks.
    queue_size : int
        Capacity of each stream's queue, items.
    status_interval_s : float
        Period of ``on_status`` calls, s.
    on_status : callable, optional
        Called with the status dict (see :meth:`status`) from the monitor thread.
    on_event : callable, optional
        Called with one line per fault, reconnect or silence; default: ``logging`` warning.
    metadata : dict, optional
        Extra metadata for every split.
    silence_periods : float
        A stream is silent after this many nominal periods without data.
    backoff_initial_s, backoff_max_s : float
        Reconnect backoff: first wait and cap, s.
    speed : float
        Hardware played this many times faster than real time (the simulator): its items
        are stamped on the data's clock (:class:`DataClock`), as the live loop stamps them.
    """

    def __init__(
        self,
        config: VehicleConfig,
        out_path: str | Path,
        *,
        label: str | None = None,
        duration_s: float | None = None,
        split_size_bytes: int | None = None,
        split_duration_s: float | None = None,
        can_driver: Driver[Any] | None = None,
        imu_driver: Driver[Any] | None = None,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        status_interval_s: float = 1.0,
        on_status: Callable[[dict[str, Any]], None] | None = None,
        on_event: Callable[[str], None] | None = None,
        metadata: dict[str, str] | None = None,
        silence_periods: float = 100.0,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 5.0,
        speed: float = 1.0,
    ) -> None:
        self.config = config
        self.out_path = Path(out_path)
        self.label = label
        self.duration_s = duration_s
        self.split_size_bytes = split_size_bytes
        self.split_duration_s = split_duration_s
        self.status_interval_s = status_interval_s
        self.on_status = on_status
        self.on_event = on_event
        self.metadata = dict(metadata or {})
        # one id for every split of this run: readers join the splits by it
        self.run_id = self.metadata.get(META_RUN_ID) or new_run_id()
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.speed = float(speed)
        self.splitting = split_size_bytes is not None or split_duration_s is not None
        can_drv = can_driver if can_driver is not None else CanDriver.from_config(config)
        imu_drv = imu_driver if imu_driver is not None else XsensImuDriver.from_config(config)
        motor_period = 1.0 / config.sensors.motor_rate_hz
        imu_period = 1.0 / config.sensors.imu_rate_hz
        clock = DataClock(speed) if speed != 1.0 else None
        self._can = Source(
            STREAM_CAN, can_drv, silence_s=silence_periods * motor_period, queue_size=queue_size,
            transform=clock.frame if clock else None,
        )  # fmt: skip
        self._imu = Source(
            STREAM_IMU, imu_drv, silence_s=silence_periods * imu_period, queue_size=queue_size,
            transform=clock.chunk if clock else None,
        )  # fmt: skip
        self._imu.take_over_sink()
        self.engine = AcquisitionEngine(
            [self._can, self._imu], self, name="rec", feed_name="writer", idle_s=IDLE_SLEEP_S,
            backoff_initial_s=backoff_initial_s, backoff_max_s=backoff_max_s,
            on_event=self._event,
        )  # fmt: skip
        self.logger: StreamLogger | None = None
        self.files: list[Path] = []
        self.events: list[str] = []
        self._split = 0
        self._split_start_ns: int | None = None
        self._split_ns = None if split_duration_s is None else int(split_duration_s * 1e9)
        self._closed_bytes = 0
        self._stop = self.engine.stopping  # request_stop, a writer failure: the same stop
        self._next_flush = 0.0
        self._monitor_thread: threading.Thread | None = None
        self._started = 0.0
        self._stopped = 0.0
        self._last_status: tuple[float, dict[str, int]] | None = None
        self._summary: dict[str, Any] | None = None
        self._lock = threading.Lock()

    # -- files -------------------------------------------------------------------------
    @property
    def streams(self) -> tuple[Source, Source]:
        return self._can, self._imu

    @property
    def current_path(self) -> Path:
        return split_path(self.out_path, self._split if self.splitting else None)

    def _open_writer(self) -> RecordingWriter:
        meta = {
            topics.META_SOURCE: SOURCE_RECORDER,
            META_CAN: getattr(self._can.driver, "name", type(self._can.driver).__name__),
            META_IMU_PORT: str(getattr(self._imu.driver, "port", "")),
            META_RUN_ID: self.run_id,
        }
        meta.update(self.metadata)
        if self.splitting:
            meta[META_SPLIT_INDEX] = str(self._split)
        path = self.current_path
        writer = open_recording(str(path), self.config, label=self.label, metadata=meta)
        self.files.append(path)
        return writer

    def _file_size(self) -> int:
        try:
            return os.path.getsize(self.current_path)
        except OSError:
            return 0

    def _rotate(self) -> None:
        """Close the current split with its summary and open the next one."""
        logger = self.logger
        assert logger is not None and logger.writer is not None
        logger.flush()
        logger.writer.close()
        self._closed_bytes += self._file_size()
        self._split += 1
        self._split_start_ns = None
        logger.writer = self._open_writer()

    # -- threads -----------------------------------------------------------------------
    def _event(self, text: str) -> None:
        with self._lock:
            self.events.append(text)
        if self.on_event is not None:
            self.on_event(text)
        else:
            log.warning(text)

    def _on_item(self, item: CanFrame | SerialChunk) -> None:
        logger = self.logger
        assert logger is not None
        if self._split_ns is not None:
            if self._split_start_ns is None:
                self._split_start_ns = item.t_ns
            elif item.t_ns - self._split_start_ns >= self._split_ns:
                self._rotate()
                self._split_start_ns = item.t_ns
        if isinstance(item, CanFrame):
            logger.on_can_frame(item)
        else:
            logger.on_serial_chunk(item)

    # -- the engine's listener (the writer thread) --------------------------------------
    def on_items(self, items: Iterable[CanFrame | SerialChunk]) -> None:
        for item in items:
            self._on_item(item)

    def on_pass(self) -> None:
        now = time.monotonic()
        if now >= self._next_flush:
            # wall-time crash-safety point: partial blocks out, chunk closed, on disk
            logger = self.logger
            assert logger is not None and logger.writer is not None
            logger.flush()
            logger.writer.flush()
            self._next_flush = now + FLUSH_INTERVAL_S
            if self.split_size_bytes is not None and self._file_size() >= self.split_size_bytes:
                self._rotate()

    def on_stop(self) -> None:
        """Nothing here: :meth:`stop` closes the file and reports a failure."""

    def _monitor_loop(self) -> None:
        next_status = time.monotonic() + self.status_interval_s
        while not self._stop.wait(MONITOR_TICK_S):
            now = time.monotonic()
            if now >= next_status:
                next_status = now + self.status_interval_s
                if self.on_status is not None:
                    self.on_status(self.status())

    # -- status ------------------------------------------------------------------------
    def _counters(self) -> dict[str, int]:
        logger = self.logger
        assert logger is not None
        s = logger.stats
        dec = logger.imu_decoder
        motor = logger.motor_decoder
        return {
            "can_frames": s.can_frames,
            "motor_samples": s.motor_samples,
            "imu_samples": s.imu_samples,
            "serial_bytes": s.serial_bytes,
            # list() of the values is taken in one step under the GIL (writer mutates it)
            "unknown_can_ids": sum(list(motor.unknown_ids.values())),
            "can_decode_errors": motor.decode_errors,
            "parse_errors": dec.parse_errors + dec.parser.checksum_errors + dec.parser.oversize,
            "imu_dropped": dec.dropped,
        }

    def status(self) -> dict[str, Any]:
        """Rates since the last call (Hz), counters and per-stream state.

        Times and rates are on the data's clock: at ``speed`` 4 a wall second holds 4 s of
        data, and the rates are the sensors', not the player's.

        Keys: ``elapsed_s`` (data seconds), ``wall_s``, ``file``, ``split``, ``bytes`` (all
        splits so far), the counters (``can_frames``, ``motor_samples``, ``imu_samples``,
        ``serial_bytes``, ``unknown_can_ids``, ``can_decode_errors``, ``parse_errors``,
        ``imu_dropped``: IMU packet-counter gaps), ``rates`` (``can_frames``,
        ``motor_samples``, ``imu_samples``, ``serial_bytes`` per data second) and
        ``streams`` (per source: ``items``, ``drops`` (full queue), ``queued``, ``faults``,
        ``reconnects``, ``connected``, ``silent_s`` (wall), ``error``).
        """
        now = time.monotonic()
        counters = self._counters()
        prev_t, prev = self._last_status or (self._started, dict.fromkeys(counters, 0))
        dt = max(now - prev_t, 1e-9) * self.speed  # data seconds
        self._last_status = (now, counters)
        rates = {
            k: (counters[k] - prev[k]) / dt
            for k in ("can_frames", "motor_samples", "imu_samples", "serial_bytes")
        }
        end = self._stopped or now
        streams = {
            st.name: {
                "items": st.items,
                "drops": st.drops,
                "queued": st.queue.qsize(),
                "faults": st.faults,
                "reconnects": max(st.reconnects - 1, 0),  # the first open is no reconnect
                "connected": st.connected,
                "silent_s": (end - (st.last_item or self._started)) if st.silent else 0.0,
                "error": st.last_error,
            }
            for st in self.streams
        }
        return {
            "elapsed_s": (end - self._started) * self.speed,
            "wall_s": end - self._started,
            "file": str(self.current_path),
            "split": self._split,
            "bytes": self._closed_bytes + self._file_size(),
            **counters,
            "drops": sum(st.drops for st in self.streams),
            "rates": rates,
            "streams": streams,
        }

    # -- life cycle --------------------------------------------------------------------
    def start(self) -> Recorder:
        """Open both drivers (DriverError when one cannot be reached), the first file, and
        start the threads."""
        self.engine.open()
        try:
            self.logger = StreamLogger(self._open_writer(), self.config, block_s=BLOCK_S)
        except RecordingError:
            for st in self.streams:
                st.driver.close()
            raise
        self._started = time.monotonic()
        self._next_flush = self._started + FLUSH_INTERVAL_S
        self.engine.start()
        self._monitor_thread = threading.Thread(target=self._monitor_loop, name="rec-monitor")
        self._monitor_thread.daemon = True
        self._monitor_thread.start()
        return self

    @property
    def threads(self) -> list[threading.Thread]:
        """Reader, writer and monitor threads (for CPU accounting)."""
        extra = [self._monitor_thread] if self._monitor_thread is not None else []
        return [*self.engine.threads, *extra]

    def request_stop(self) -> None:
        """Ask :meth:`run` to stop, from another thread (a signal handler must not: it takes
        the stop event's lock; :meth:`run` catches SIGINT/SIGTERM itself)."""
        self._stop.set()

    def stop(self) -> dict[str, Any]:
        """Stop reading, write out everything queued, finalise the file; return the summary."""
        if self._summary is not None:
            return self._summary
        self.engine.stop()
        if self._monitor_thread is not None:
            self._monitor_thread.join()
        self._stopped = time.monotonic()
        self._last_status = None  # summary rates: averages over the whole run
        if self.logger is not None:
            try:
                self.logger.close()
            except BaseException as err:
                self.engine.error = self.engine.error or err
        error = self.engine.error
        summary = self.status()
        counts = {"motors": summary["motor_samples"], "imu": summary["imu_samples"]}
        spans = {} if self.logger is None else self.logger.data_s(counts)
        # the data's duration, as inspect gives the file's; rates per second of each
        # stream's own data (raw frames and bytes over their stream's), not wall x speed
        summary["data_s"] = max(spans.values()) if spans else None
        of = {"can_frames": "motors", "motor_samples": "motors"}
        for key in summary["rates"]:
            span = spans.get(of.get(key, "imu"))
            if span:
                summary["rates"][key] = summary[key] / span
        summary["files"] = [str(p) for p in self.files]
        summary["events"] = list(self.events)
        summary["bytes"] = sum(os.path.getsize(p) for p in self.files if p.exists())
        summary["error"] = "" if error is None else str(error)
        self._summary = summary
        if error is not None:
            if isinstance(error, RecordingError):
                raise error
            raise RecordingError(f"recorder failed: {error}") from error
        return summary

    def run(
        self,
        *,
        stop_when: Callable[[], bool] | None = None,
        on_started: Callable[[], None] | None = None,
        handle_signals: bool = True,
    ) -> dict[str, Any]:
        """Start, record until ``duration_s``, ``stop_when()``, SIGINT/SIGTERM or a writer
        failure, then :meth:`stop`. ``on_started`` runs once the threads are up (e.g. to
        start a simulator). Signal handlers are installed only in the main thread."""
        with StopSignals(enabled=handle_signals) as signals:
            if self.logger is None:
                self.start()
            try:
                if on_started is not None:
                    on_started()
            except BaseException:
                self.stop()
                raise
            deadline = None if self.duration_s is None else self._started + self.duration_s
            while not self._stop.wait(MONITOR_TICK_S):
                if signals.received is not None:
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    break
                if stop_when is not None and stop_when():
                    break
            signals.restore()  # a second Ctrl-C interrupts a stop that hangs
            return self.stop()

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _mb(n: float) -> str:
    return f"{n / 1e6:.1f} MB"


def format_status(status: dict[str, Any]) -> str:
    """One status line: rates per stream, drops, parse errors, unknown CAN ids, bytes."""
    r = status["rates"]
    parts = [
        f"{status['elapsed_s']:6.1f} s",
        f"can {r['can_frames']:.0f} fr/s",
        f"motors {r['motor_samples']:.0f} Hz",
        f"imu {r['imu_samples']:.0f} Hz",
        f"drops {status['drops']}",
        f"parse errors {status['parse_errors']}",
        f"unknown ids {status['unknown_can_ids']}",
        _mb(status["bytes"]),
    ]
    for name, st in status["streams"].items():
        if not st["connected"]:
            parts.append(f"{name} DOWN")
        elif st["silent_s"]:
            parts.append(f"{name} silent {st['silent_s']:.1f} s")
    return "  ".join(parts)
