"""Raw frames in, raw and decoded blocks out: the one path from hardware bytes to a recording.

:class:`StreamLogger` takes raw CAN frames and raw serial reads in arrival order, decodes
them with the CAN decoder (cantools, the vehicle's DBC) and the Xbus parser, and writes
both the raw data and the decoded samples as time-stamped blocks. The live recorder, the
simulator and ``replay`` all go through it, so there is exactly one decoding path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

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

__all__ = ["LoggerStats", "StreamLogger", "open_recording"]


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
        for s in samples:
            self._imu.add(s, s.t_ns)
            if self.on_imu is not None:
                self.on_imu(s)
        self.stats.imu_samples += len(samples)
        return samples

    def _align(self, samples: list[ImuSample]) -> list[ImuSample]:
        """Put IMU samples on the host clock by their device time.

        Serial reads deliver several samples at once, all with the read's host time. The
        device clock spaces them exactly; the smallest host-minus-device offset seen so far
        is the transport latency floor, so device time + that offset is the sample's host
        time (the usual one-way clock alignment). When the floor drops, time would run
        backwards; the device spacing from the last sample is kept instead.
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
            t = s.device_t_ns + self._imu_offset
            if self._imu_last is not None and t <= self._imu_last[0]:
                t = self._imu_last[0] + max(1, s.device_t_ns - self._imu_last[1])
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
