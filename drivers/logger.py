"""Raw frames in, raw and decoded blocks out: the one path from hardware bytes to a recording.

:class:`StreamLogger` takes raw CAN frames and raw serial reads in arrival order, decodes
them with the CAN decoder (cantools, the vehicle's DBC) and the Xbus parser, and writes
both the raw data and the decoded samples as time-stamped blocks. The live recorder, the
simulator and ``replay`` all go through it, so there is exactly one decoding path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.can_bus import MotorDecoder
from tracksense.drivers.recording.writer import RecordingWriter, file_digest
from tracksense.drivers.samples import (
    CanFrame,
    CanFrameBlock,
    ImuBlock,
    ImuSample,
    MotorBlock,
    MotorSample,
    SerialBlock,
    SerialChunk,
)
from tracksense.drivers.xbus_stream import ImuStreamDecoder

__all__ = ["SLEW_DIVISOR", "LoggerStats", "StreamLogger", "open_recording"]

# A drop of the IMU's latency floor enters its host times by at most 1/4 of each device
# step: every interval stays >= 3/4 of the device spacing, above the half-interval margin
# the live extractor's early close relies on (a drop of 8 ms at 400 Hz takes 13 samples).
SLEW_DIVISOR = 4


@dataclass
class LoggerStats:
    can_frames: int = 0
    serial_bytes: int = 0
    motor_samples: int = 0
    imu_samples: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class _Buffer:
    """Items of one stream, released as a block once they span ``block_ns``."""

    def __init__(self, block_ns: int, emit: Callable[[list], None]) -> None:
        self.items: list = []
        self.block_ns = block_ns
        self.emit = emit

    def add(self, item: object, t_ns: int) -> None:
        if self.items and t_ns - self.items[0].t_ns >= self.block_ns:
            self.flush()
        self.items.append(item)

    def flush(self) -> None:
        if self.items:
            items, self.items = self.items, []
            self.emit(items)


def open_recording(
    path: str,
    config: VehicleConfig,
    *,
    label: str | None = None,
    metadata: dict[str, str] | None = None,
) -> RecordingWriter:
    """A :class:`RecordingWriter` with the vehicle, DBC name and DBC digest in its metadata."""
    dbc = config.dbc_path()
    return RecordingWriter(
        path,
        vehicle=config,
        label=label,
        dbc_name=dbc.name,
        dbc_digest=file_digest(dbc),
        metadata=metadata,
    )


class StreamLogger:
    """Decode raw CAN frames and serial reads, and write raw + decoded blocks.

    Parameters
    ----------
    writer : RecordingWriter or None
        Where blocks go; None decodes only (replay, live without a file).
    config : VehicleConfig
        DBC, signal roles, sprocket radius, IMU frame.
    block_s : float
        Span of one block, in seconds of data time.
    keep_raw : bool
        Store raw frames and bytes too (default; needed to decode again with another DBC).
    on_motor, on_imu : callable, optional
        Called with every decoded sample (the live pipeline listens here).
    """

    def __init__(
        self,
        writer: RecordingWriter | None,
        config: VehicleConfig,
        *,
        block_s: float = 0.5,
        keep_raw: bool = True,
        on_motor: Callable[[MotorSample], None] | None = None,
        on_imu: Callable[[ImuSample], None] | None = None,
    ) -> None:
        self.writer = writer
        self.motor_decoder = MotorDecoder(config)
        self.imu_decoder = ImuStreamDecoder(port_frame=config.imu.frame)
        self.keep_raw = keep_raw and writer is not None
        self.on_motor = on_motor
        self.on_imu = on_imu
        self.stats = LoggerStats()
        # per decoded stream, host stamps [ns] of its first and last sample: the data
        # span, which a summary reports rather than wall time x speed
        self.spans: dict[str, list[int]] = {}
        block_ns = int(block_s * 1e9)
        self._dropped_reported = 0
        self._imu_offset: int | None = None
        self._imu_last: tuple[int, int] | None = None  # (aligned t, device t) of the last sample
        self._can = _Buffer(block_ns, self._emit_can)
        self._serial = _Buffer(block_ns, self._emit_serial)
        self._motors = _Buffer(block_ns, self._emit_motors)
        self._imu = _Buffer(block_ns, self._emit_imu)

    def _emit_can(self, frames: list[CanFrame]) -> None:
        if self.writer is not None:
            self.writer.write_can_block(CanFrameBlock.from_frames(frames))

    def _emit_serial(self, chunks: list[SerialChunk]) -> None:
        if self.writer is not None:
            self.writer.write_serial_block(SerialBlock.from_chunks(chunks))

    def _emit_motors(self, samples: list[MotorSample]) -> None:
        if self.writer is not None:
            self.writer.write_motor_block(MotorBlock.from_samples(samples))

    def _emit_imu(self, samples: list[ImuSample]) -> None:
        dropped = self.imu_decoder.dropped - self._dropped_reported
        self._dropped_reported = self.imu_decoder.dropped
        if self.writer is not None:
            self.writer.write_imu_block(ImuBlock.from_samples(samples, dropped=dropped))

    def on_can_frame(self, frame: CanFrame) -> MotorSample | None:
        self.stats.can_frames += 1
        if self.keep_raw:
            self._can.add(frame, frame.t_ns)
        sample = self.motor_decoder.feed(frame)
        if sample is not None:
            self._span("motors", sample.t_ns, sample.t_ns)
            self.stats.motor_samples += 1
            self._motors.add(sample, sample.t_ns)
            if self.on_motor is not None:
                self.on_motor(sample)
        return sample

    def on_serial_chunk(self, chunk: SerialChunk) -> list[ImuSample]:
        self.stats.serial_bytes += len(chunk.data)
        if self.keep_raw:
            self._serial.add(chunk, chunk.t_ns)
        samples = self._align(self.imu_decoder.feed(chunk.t_ns, chunk.data))
        if samples:
            self._span("imu", samples[0].t_ns, samples[-1].t_ns)
        for s in samples:
            self._imu.add(s, s.t_ns)
            if self.on_imu is not None:
                self.on_imu(s)
        self.stats.imu_samples += len(samples)
        return samples

    def _span(self, stream: str, first_ns: int, last_ns: int) -> None:
        got = self.spans.get(stream)
        if got is None:
            self.spans[stream] = [first_ns, last_ns]
        elif last_ns > got[1]:
            got[1] = last_ns

    def data_s(self, counts: dict[str, int]) -> dict[str, float]:
        """Per decoded stream with >= 2 samples (``counts``: samples per stream), its span
        as ``inspect`` gives a recording's duration: first to last sample plus one mean
        period [s]."""
        out = {}
        for stream, (a, b) in self.spans.items():
            n = counts.get(stream, 0)
            if n >= 2 and b > a:
                out[stream] = (b - a) / 1e9 * n / (n - 1)
        return out

    # -- many frames at once (replay) --------------------------------------------------------
    def on_can_block(self, block: CanFrameBlock) -> MotorBlock:
        """Many raw CAN frames in arrival order: the motor samples they complete, as
        :meth:`on_can_frame` frame by frame gives them (the two mix freely). The per-sample
        ``on_motor`` callback is not called: the block is returned. With a writer, frame
        by frame (its raw and decoded blocks are cut in time)."""
        if self.writer is not None:
            samples = [self.on_can_frame(f) for f in block.frames()]
            return MotorBlock.from_samples([s for s in samples if s is not None])
        self.stats.can_frames += len(block)
        out = self.motor_decoder.feed_block(block)
        self.stats.motor_samples += len(out)
        return out

    def on_serial_block(self, block: SerialBlock) -> ImuBlock:
        """Many raw serial reads in arrival order: the IMU samples they complete, on the host
        clock, as :meth:`on_serial_chunk` read by read gives them (the two mix freely). The
        per-sample ``on_imu`` callback is not called: the block is returned. With a writer,
        read by read."""
        if self.writer is not None:
            samples = [s for c in block.chunks() for s in self.on_serial_chunk(c)]
            return ImuBlock.from_samples(samples)
        self.stats.serial_bytes += len(block.data)
        batch = self.imu_decoder.feed_block(block.length, block.data)
        t = self._align_block(
            block.t_ns[batch.read].astype(np.int64), batch.read, batch.device_t_ns
        )
        self.stats.imu_samples += len(batch)
        has_q = len(batch) > 0 and not np.isnan(batch.quaternion).any()
        return ImuBlock(
            t,
            batch.acc,
            batch.gyro,
            batch.packet_counter,
            batch.device_t_ns,
            batch.quaternion if has_q else np.zeros((0, 4)),
        )

    def _align_block(self, t: np.ndarray, read: np.ndarray, dev: np.ndarray) -> np.ndarray:
        """:meth:`_align` over the samples of many reads (``t`` each sample's read time)."""
        n = len(t)
        if n == 0:
            return t
        starts = np.flatnonzero(np.concatenate(([True], read[1:] != read[:-1])))
        last = self._imu_last
        d = np.diff(dev, prepend=last[1] if last else dev[0])
        if (dev < 0).any() or (d[0 if last else 1 :] < 1).any():
            return self._align_reads(t, starts, dev)  # untimed or repeated device times
        floor = np.minimum.reduceat(t - dev, starts)
        if self._imu_offset is not None:
            floor = np.concatenate(([self._imu_offset], floor))
        off_read = np.minimum.accumulate(floor)[-len(starts) :]
        off = np.repeat(off_read, np.diff(np.append(starts, n)))
        # e_i = max(off_i, e_(i-1) - step_i // SLEW_DIVISOR) (see _align), as the running
        # maximum of e_i + C_i, C the cumulated slew allowance
        C = np.cumsum(d // SLEW_DIVISOR)
        g = off + C
        if last is not None:
            g[0] = max(int(g[0]), last[0] - last[1])  # g_(-1) = the offset in force
        e = np.maximum.accumulate(g) - C
        out = dev + e
        self._imu_offset = int(off[-1])
        self._imu_last = (int(out[-1]), int(dev[-1]))
        return out

    def _align_reads(self, t: np.ndarray, starts: np.ndarray, dev: np.ndarray) -> np.ndarray:
        """:meth:`_align` read by read (the exact rule, for the rare blocks it needs)."""
        out = t.copy()
        for a, b in zip(starts.tolist(), [*starts[1:].tolist(), len(t)], strict=True):
            nan3 = (float("nan"),) * 3
            samples = [ImuSample(int(t[i]), nan3, nan3, -1, int(dev[i])) for i in range(a, b)]
            out[a:b] = [s.t_ns for s in self._align(samples)]
        return out

    def _align(self, samples: list[ImuSample]) -> list[ImuSample]:
        """Put IMU samples on the host clock by their device time.

        Serial reads deliver several samples at once, all with the read's host time. The
        device clock spaces them exactly; the smallest host-minus-device offset seen so far
        is the transport latency floor, so device time + that offset is the sample's host
        time (the usual one-way clock alignment). When the floor drops, the offset in force
        follows it by at most 1 / SLEW_DIVISOR of each device step: taken at once, the
        drop would shorten one interval by its size (a spacing the stream does not have,
        which a consumer such as the live extractor's early close takes for its own) or
        run time backwards.
        """
        timed = [s for s in samples if s.device_t_ns >= 0]
        if not timed:
            return samples
        floor = min(s.t_ns - s.device_t_ns for s in timed)
        if self._imu_offset is None or floor < self._imu_offset:
            self._imu_offset = floor
        out = []
        for s in samples:
            if s.device_t_ns < 0:
                out.append(s)
                continue
            offset, last = self._imu_offset, self._imu_last
            if last is not None:
                step = max(s.device_t_ns - last[1], 0)
                offset = max(offset, last[0] - last[1] - step // SLEW_DIVISOR)
            t = s.device_t_ns + offset
            if last is not None and t <= last[0]:  # a repeated or earlier device time
                t = last[0] + max(1, s.device_t_ns - last[1])
            self._imu_last = (t, s.device_t_ns)
            out.append(replace(s, t_ns=t))
        return out

    def flush(self) -> None:
        """Write out every partial block (before a chunk boundary, a split, or close)."""
        for buf in (self._can, self._serial, self._motors, self._imu):
            buf.flush()

    def close(self) -> None:
        last = self.motor_decoder.flush()  # a half-built last cycle is data too
        if last is not None:
            self.stats.motor_samples += 1
            self._motors.add(last, last.t_ns)
            if self.on_motor is not None:
                self.on_motor(last)
        self.flush()
        if self.writer is not None:
            self.writer.close()
