"""The MCAP writer of tracksense recordings.

Every stream is written as time-stamped blocks (see :mod:`.schemas`). A message's log time
is the time of its first sample, so a chunk never holds more than ``chunk_duration_s`` of
data: the writer closes the chunk (and flushes the file) whenever the data time moves past
that, which bounds what a crash can lose to the last second.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import uuid
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

import numpy as np

from tracksense._version import __version__
from tracksense.config import VehicleConfig
from tracksense.drivers.recording import topics
from tracksense.drivers.recording.schemas import message_class
from tracksense.drivers.samples import CanFrameBlock, ImuBlock, MotorBlock, SerialBlock
from tracksense.errors import RecordingError

__all__ = ["META_RUN_ID", "META_SPLIT_INDEX", "RecordingWriter", "file_digest", "new_run_id"]

# Keys of the recording metadata that tie the splits of one run together: every split of a
# recorder run carries the same run id and its index (0, 1, ...), so a reader can join them.
# Every recording carries a run id (the writer draws one when none is given), so a run's
# identity never rests on its file name.
META_RUN_ID = "run_id"
META_SPLIT_INDEX = "split_index"

# Namespace of the run ids derived from a key (uuid5): a seeded simulation's id is the same
# on every machine, so a seed still gives identical bytes.
_RUN_ID_NAMESPACE = uuid.UUID("6f1c2a4e-9d3b-5e7f-8a10-7c2b4d6e8f90")


def new_run_id(key: str | None = None) -> str:
    """A run id as the recorder writes it: 32 hex digits (a UUID). Random (uuid4) without
    ``key``; with it, derived from it (uuid5), the same key giving the same id (a seeded,
    reproducible run)."""
    if key is None:
        return uuid.uuid4().hex
    return uuid.uuid5(_RUN_ID_NAMESPACE, key).hex


_COMPRESSION = ("zstd", "lz4", "none")
# MCAP log times are u64 ns, the recording's sample and label times int64 ns: both hold these
_MAX_TIME_NS = (1 << 63) - 1


def file_digest(path: str | Path) -> str:
    """Short sha256 of a file (DBC digests in metadata)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


class RecordingWriter:
    """Write a tracksense recording.

    Parameters
    ----------
    path : str, Path or binary stream
        Output MCAP file.
    vehicle : VehicleConfig, optional
        Stored in the metadata (name, digest and the full TOML text).
    label : str, optional
        Terrain label of a labelled run; also written as a label message at the first sample.
    dbc_name, dbc_digest : str, optional
        The DBC the raw CAN frames were decoded with.
    metadata : dict, optional
        Extra string key/values for the ``tracksense`` metadata record. Without a
        ``run_id`` (:data:`META_RUN_ID`) in it, a new one (:func:`new_run_id`) is written.
    compression : {"zstd", "lz4", "none"}
    chunk_duration_s : float
        Longest span of data time in one chunk, in seconds.
    """

    def __init__(
        self,
        path: str | Path | IO[bytes],
        *,
        vehicle: VehicleConfig | None = None,
        label: str | None = None,
        dbc_name: str | None = None,
        dbc_digest: str | None = None,
        metadata: dict[str, str] | None = None,
        compression: str = "zstd",
        chunk_duration_s: float = 1.0,
        chunk_size: int = 8 * 1024 * 1024,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        if compression not in _COMPRESSION:
            raise RecordingError(f"unknown compression {compression!r} (use {_COMPRESSION})")
        self.path = path if isinstance(path, str | Path) else getattr(path, "name", "<stream>")
        if isinstance(path, str | Path):
            try:
                self._stream: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
            except OSError as err:
                raise RecordingError(f"{path}: cannot create recording: {err.strerror}") from err
            self._owns_stream = True
        else:
            self._stream, self._owns_stream = path, False
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=CompressionType[compression.upper()],
        )
        self._writer.start(profile=topics.PROFILE, library=f"tracksense {__version__}")
        self._chunk_ns = int(chunk_duration_s * 1e9)
        self._chunk_start: int | None = None
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._label = label
        self._label_written = label is None
        self._closed = False
        self.counts: dict[str, int] = {}

        meta = {
            topics.META_VERSION: __version__,
            topics.META_FORMAT: topics.FORMAT_VERSION,
            topics.META_CREATED: _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        if vehicle is not None:
            meta[topics.META_VEHICLE] = vehicle.name
            meta[topics.META_VEHICLE_DIGEST] = vehicle.digest
        if label is not None:
            meta[topics.META_LABEL] = label
        if dbc_name is not None:
            meta[topics.META_DBC_NAME] = dbc_name
        if dbc_digest is not None:
            meta[topics.META_DBC_DIGEST] = dbc_digest
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        if not meta.get(META_RUN_ID):  # every recording names its run
            meta[META_RUN_ID] = new_run_id()
        self._writer.add_metadata(topics.METADATA_RECORDING, meta)
        if vehicle is not None and vehicle.toml_text:
            self._writer.add_metadata(
                topics.METADATA_VEHICLE, {topics.META_VEHICLE_TOML: vehicle.toml_text}
            )

    # -- plumbing ----------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            from mcap_protobuf.schema import build_file_descriptor_set

            cls = message_class(topics.TOPIC_SCHEMAS[topic])
            schema_id = self._writer.register_schema(
                name=cls.DESCRIPTOR.full_name,
                encoding=topics.SCHEMA_ENCODING_PROTOBUF,
                data=build_file_descriptor_set(cls).SerializeToString(),
            )
            channel_id = self._writer.register_channel(
                topic=topic,
                message_encoding=topics.MESSAGE_ENCODING_PROTOBUF,
                schema_id=schema_id,
            )
            self._channels[topic] = channel_id
            self._sequence[topic] = 0
        return channel_id

    def _write(self, topic: str, message: Any, log_time: int) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: write after close")
        self._check_time(topic, log_time)
        channel_id = self._channel(topic)
        if self._chunk_start is None:
            self._chunk_start = log_time
        elif abs(log_time - self._chunk_start) >= self._chunk_ns:
            self._writer.flush()
            self._chunk_start = log_time
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            publish_time=log_time,
            data=message.SerializeToString(),
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _check_time(self, topic: str, t_ns: int) -> None:
        """A time the file cannot hold is one error naming it (else mcap's struct.pack or
        protobuf raises, mid-record)."""
        if not 0 <= t_ns <= _MAX_TIME_NS:
            raise RecordingError(
                f"{self.path}: {topic}: time {t_ns} ns ({t_ns / 1e9:.3f} s) is outside what a "
                f"recording holds (0 to {_MAX_TIME_NS} ns)"
            )

    def _maybe_label(self, t_ns: int) -> None:
        if not self._label_written and self._label is not None:
            self._label_written = True
            self.write_label(t_ns, self._label, source="recording")

    # -- streams -----------------------------------------------------------------------
    def write_can_block(self, block: CanFrameBlock) -> None:
        if len(block) == 0:
            return
        msg = message_class(topics.SCHEMA_CAN_BLOCK)(
            channel=block.channel,
            t_ns=block.t_ns.tolist(),
            arbitration_id=block.arbitration_id.tolist(),
            is_extended=block.is_extended.tolist(),
            dlc=block.dlc.tolist(),
            data=np.ascontiguousarray(block.data, dtype=np.uint8).tobytes(),
        )
        self._write(topics.TOPIC_CAN_RAW, msg, int(block.t_ns[0]))

    def write_serial_block(self, block: SerialBlock) -> None:
        if len(block) == 0:
            return
        msg = message_class(topics.SCHEMA_SERIAL_BLOCK)(
            port=block.port, t_ns=block.t_ns.tolist(), length=block.length.tolist(), data=block.data
        )
        self._write(topics.TOPIC_SERIAL_RAW, msg, int(block.t_ns[0]))

    def write_motor_block(self, block: MotorBlock) -> None:
        if len(block) == 0:
            return
        t0 = int(block.t_ns[0])
        self._maybe_label(t0)
        fault = block.fault if len(block.fault) == len(block) else np.zeros(len(block), np.int64)
        msg = message_class(topics.SCHEMA_MOTOR_BLOCK)(
            t_ns=block.t_ns.tolist(),
            current_left=block.current_left.tolist(),
            current_right=block.current_right.tolist(),
            sprocket_speed_left=block.sprocket_speed_left.tolist(),
            sprocket_speed_right=block.sprocket_speed_right.tolist(),
            track_speed_left=block.track_speed_left.tolist(),
            track_speed_right=block.track_speed_right.tolist(),
            voltage=block.voltage.tolist(),
            fault=fault.astype(np.uint32).tolist(),
        )
        self._write(topics.TOPIC_MOTORS, msg, t0)

    def write_imu_block(self, block: ImuBlock) -> None:
        if len(block) == 0:
            return
        t0 = int(block.t_ns[0])
        self._maybe_label(t0)
        n = len(block)
        fields: dict[str, Any] = {
            "t_ns": block.t_ns.tolist(),
            "acc_x": block.acc[:, 0].tolist(),
            "acc_y": block.acc[:, 1].tolist(),
            "acc_z": block.acc[:, 2].tolist(),
            "gyro_x": block.gyro[:, 0].tolist(),
            "gyro_y": block.gyro[:, 1].tolist(),
            "gyro_z": block.gyro[:, 2].tolist(),
            "dropped": int(block.dropped),
        }
        if len(block.device_t_ns) == n:
            fields["device_t_ns"] = block.device_t_ns.tolist()
        if len(block.packet_counter) == n:
            fields["packet_counter"] = block.packet_counter.tolist()
        if len(block.quaternion) == n:
            for i, axis in enumerate("wxyz"):
                fields[f"quat_{axis}"] = block.quaternion[:, i].tolist()
        self._write(topics.TOPIC_IMU, message_class(topics.SCHEMA_IMU_BLOCK)(**fields), t0)

    def write_label(self, t_ns: int, label: str, source: str = "operator") -> None:
        """The terrain under the vehicle from ``t_ns`` on (until the next label)."""
        self._check_time(topics.TOPIC_LABEL, int(t_ns))
        msg = message_class(topics.SCHEMA_LABEL)(t_ns=t_ns, label=label, source=source)
        self._write(topics.TOPIC_LABEL, msg, int(t_ns))

    def write_classification(
        self,
        t_ns: int,
        *,
        label: str,
        classes: list[str],
        probabilities: list[float],
        valid: bool = True,
        reason: str = "",
        model: str = "",
        t_start_ns: int = 0,
        t_end_ns: int = 0,
    ) -> None:
        self._check_time(topics.TOPIC_CLASSIFICATION, int(t_ns))
        msg = message_class(topics.SCHEMA_CLASSIFICATION)(
            t_ns=t_ns,
            t_start_ns=t_start_ns,
            t_end_ns=t_end_ns,
            label=label,
            classes=list(classes),
            probabilities=[float(p) for p in probabilities],
            valid=valid,
            reason=reason,
            model=model,
        )
        self._write(topics.TOPIC_CLASSIFICATION, msg, int(t_ns))

    # -- life cycle --------------------------------------------------------------------
    def flush(self) -> None:
        """Close the current chunk and push it to disk (crash safety point)."""
        if not self._closed:
            self._writer.flush()
            self._chunk_start = None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            if self._owns_stream:
                self._stream.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
            return
        # the error in flight is the one to report: finishing may fail the same way
        with contextlib.suppress(Exception):
            self.close()
