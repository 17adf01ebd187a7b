"""Reading recordings: ``tracksense.read_recording`` and the record scan under it.

The scan walks the MCAP records once in file order with the mcap library's stream reader,
so it works on finished files, on files a killed recorder left behind (every complete chunk
is read, the file is reported unfinished), and it never needs the summary section.
Blocks are decoded to numpy columns; there is no per-sample Python work.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.schemas import message_class
from tracksense.drivers.samples import CanFrameBlock, SerialBlock
from tracksense.errors import RecordingError

if TYPE_CHECKING:
    import pandas as pd

    from tracksense.config import VehicleConfig

__all__ = ["IMU_COLUMNS", "MOTOR_COLUMNS", "Recording", "ScanResult", "read_recording", "scan"]

IMU_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz")
MOTOR_COLUMNS = ("t", "current_left", "current_right", "speed_left", "speed_right")

# protobuf field -> DataFrame column
_IMU_FIELDS = {
    "acc_x": "ax",
    "acc_y": "ay",
    "acc_z": "az",
    "gyro_x": "gx",
    "gyro_y": "gy",
    "gyro_z": "gz",
    "packet_counter": "packet_counter",
    "device_t_ns": "device_t_ns",
    "quat_w": "qw",
    "quat_x": "qx",
    "quat_y": "qy",
    "quat_z": "qz",
}
_MOTOR_FIELDS = {
    "current_left": "current_left",
    "current_right": "current_right",
    "track_speed_left": "speed_left",
    "track_speed_right": "speed_right",
    "sprocket_speed_left": "sprocket_speed_left",
    "sprocket_speed_right": "sprocket_speed_right",
    "voltage": "voltage",
    "fault": "fault",
}


@dataclass
class ScanResult:
    """What one pass over the records of a file found."""

    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    first_ns: dict[str, int] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    finished: bool = False
    error: str = ""
    header_profile: str = ""
    header_library: str = ""
    chunks: int = 0
    decode_errors: dict[str, int] = field(default_factory=dict)


def _open_bytes(path: str | Path) -> bytes:
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError as err:
        raise RecordingError(f"{p}: no such file") from err
    except IsADirectoryError as err:
        raise RecordingError(f"{p}: is a directory, not a recording") from err
    except OSError as err:
        raise RecordingError(f"{p}: cannot read: {err.strerror}") from err
    if len(data) == 0:
        raise RecordingError(f"{p}: empty file, not an MCAP recording")
    if not data.startswith(b"\x89MCAP"):
        raise RecordingError(f"{p}: not an MCAP file (bad magic bytes)")
    return data


def scan(
    path: str | Path,
    on_message: Callable[[str, Any, Any], None] | None = None,
    topics_wanted: Iterable[str] | None = None,
) -> ScanResult:
    """Walk every record of ``path`` once; call ``on_message(topic, channel, message)``.

    Stops cleanly at the first damaged or missing byte and says so in ``result.error``: what
    came before is kept. Raises :class:`RecordingError` only when the file is not MCAP at all.
    """
    from mcap import records
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader, breakup_chunk

    data = _open_bytes(path)
    wanted = None if topics_wanted is None else set(topics_wanted)
    result = ScanResult()
    reader = StreamReader(io.BytesIO(data), skip_magic=False, emit_chunks=True)

    def flat() -> Iterable[Any]:
        for record in reader.records:
            if isinstance(record, records.Chunk):
                # a chunk whose CRC fails is damage, not data: stop before it
                inner = breakup_chunk(record, validate_crc=True)
                result.chunks += 1
                yield from inner
            else:
                yield record

    try:
        for record in flat():
            if isinstance(record, records.Message):
                channel = result.channels.get(record.channel_id)
                if channel is None:
                    result.error = f"message on unknown channel {record.channel_id}"
                    continue
                topic = channel.topic
                result.counts[topic] = result.counts.get(topic, 0) + 1
                result.first_ns.setdefault(topic, record.log_time)
                result.last_ns[topic] = max(result.last_ns.get(topic, 0), record.log_time)
                if on_message is not None and (wanted is None or topic in wanted):
                    on_message(topic, channel, record)
            elif isinstance(record, records.Channel):
                result.channels[record.id] = record
            elif isinstance(record, records.Schema):
                result.schemas[record.id] = record
            elif isinstance(record, records.Metadata):
                result.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, records.Header):
                result.header_profile, result.header_library = record.profile, record.library
            elif isinstance(record, records.DataEnd | records.Footer):
                result.finished = True
                break
    except (McapError, EOFError, ValueError, KeyError, IndexError) as err:
        detail = str(err) or type(err).__name__
        result.error = f"file ends mid-record ({detail})"
    except Exception as err:  # the mcap library raises bare errors on some corruptions
        result.error = f"damaged data ({type(err).__name__}: {err})"
    return result


class _Columns:
    """Accumulates the packed columns of one block schema, then concatenates once.

    Packed fixed-width protobuf fields are raw little-endian arrays on the wire, so each
    block's columns are sliced out of the message bytes and joined into numpy arrays; only
    the (few) field headers of a block are walked in Python.
    """

    def __init__(self, schema: str, fields: Iterable[str]) -> None:
        from tracksense.drivers.recording.schemas import wire_layout

        layout = wire_layout(schema)
        self.by_number = {num: (name, np.dtype(dt)) for num, (name, dt) in layout.items()}
        self.time_field = next(num for num, (name, _) in layout.items() if name == "t_ns")
        self.fields = [f for f in fields if f in {n for n, _ in layout.values()}]
        self.parts: dict[str, list[bytes | memoryview]] = {f: [] for f in self.fields}
        self.t_parts: list[bytes | memoryview] = []
        self.cls = message_class(schema)

    def add(self, data: bytes) -> None:
        got = _packed_slices(data)
        t = got.get(self.time_field)
        if t is None:
            return
        n = len(t) // 8
        self.t_parts.append(t)
        for num, (name, dtype) in self.by_number.items():
            if name not in self.parts:
                continue
            part = got.get(num)
            if part is None or len(part) != n * dtype.itemsize:
                # an optional column absent from this block: keep the rows aligned
                part = _missing(n, dtype)
            self.parts[name].append(part)

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        t = np.frombuffer(b"".join(self.t_parts), dtype="<i8").astype(np.int64)
        cols: dict[str, np.ndarray] = {}
        for name, dtype in self.by_number.values():
            if name in self.parts:
                raw = np.frombuffer(b"".join(self.parts[name]), dtype=dtype)
                cols[name] = raw.astype(np.float64)
        if len(t) > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t = t[order]
            cols = {k: v[order] for k, v in cols.items()}
        return t, cols


@cache
def _missing(n: int, dtype: np.dtype) -> bytes:
    return np.full(n, np.nan if dtype.kind == "f" else -1, dtype=dtype).tobytes()


def _packed_slices(data: bytes) -> dict[int, memoryview]:
    """Field number -> payload of every length-delimited field of a protobuf message."""
    view = memoryview(data)
    out: dict[int, memoryview] = {}
    i, end = 0, len(data)
    while i < end:
        key = 0
        shift = 0
        while True:  # varint key
            b = data[i]
            i += 1
            key |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                break
        wire = key & 7
        if wire == 2:
            length = 0
            shift = 0
            while True:
                b = data[i]
                i += 1
                length |= (b & 0x7F) << shift
                shift += 7
                if b < 0x80:
                    break
            out[key >> 3] = view[i : i + length]
            i += length
        elif wire == 0:
            while data[i] >= 0x80:
                i += 1
            i += 1
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
    if i != end:
        raise ValueError("message ends inside a field")
    return out


@dataclass
class Recording:
    """A recording in memory. Times in the DataFrames are seconds from ``start_ns``.

    ``imu`` has columns t, ax, ay, az, gx, gy, gz (m/s^2, rad/s) and, when recorded,
    packet_counter, device_t_ns, qw..qz. ``motors`` has t, current_left, current_right,
    speed_left, speed_right (track speeds, m/s) and sprocket_speed_left/right (rad/s),
    voltage, fault. ``labels`` has t, label.
    """

    path: str
    imu: pd.DataFrame
    motors: pd.DataFrame
    labels: pd.DataFrame
    classifications: pd.DataFrame
    metadata: dict[str, str]
    start_ns: int
    finished: bool = True
    counts: dict[str, int] = field(default_factory=dict)
    vehicle_toml: str = ""

    @property
    def duration_s(self) -> float:
        ends = [float(df["t"].iloc[-1]) for df in (self.imu, self.motors) if len(df)]
        return max(ends, default=0.0)

    @property
    def label(self) -> str | None:
        if len(self.labels):
            values = self.labels["label"].unique()
            if len(values) == 1:
                return str(values[0])
        return self.metadata.get(topics.META_LABEL)

    def vehicle(self) -> VehicleConfig | None:
        """The vehicle config stored in the recording, if any."""
        if not self.vehicle_toml:
            return None
        from tracksense.config import parse_vehicle_config

        return parse_vehicle_config(self.vehicle_toml, f"{self.path} (embedded vehicle)")

    def raw_can(self) -> CanFrameBlock:
        """All raw CAN frames (for decoding again with a corrected DBC)."""
        return read_raw_can(self.path)

    def raw_serial(self) -> SerialBlock:
        return read_raw_serial(self.path)


def read_recording(
    path: str | Path,
    *,
    allow_unfinished: bool = False,
    config: VehicleConfig | None = None,
) -> Recording:
    """Read a recording into DataFrames.

    Parameters
    ----------
    path : str or Path
        A tracksense recording, or a ROS 2 bag in MCAP format (topics from ``config.ros2``).
    allow_unfinished : bool
        Read what a killed recorder left (every complete chunk) instead of refusing it.
    config : VehicleConfig, optional
        Needed for ROS 2 bags (topic map).

    Raises
    ------
    RecordingError
        Not MCAP, empty, damaged, unfinished (unless allowed), or not a tracksense/ROS 2 file.
    """
    import pandas as pd

    from tracksense.drivers.recording.ros2 import is_ros2_bag

    if is_ros2_bag(path):  # a finished bag: read it once, by its own topic map
        return _ros2_recording(path, config)
    imu = _Columns(topics.SCHEMA_IMU_BLOCK, _IMU_FIELDS)
    motors = _Columns(topics.SCHEMA_MOTOR_BLOCK, _MOTOR_FIELDS)
    labels: list[tuple[int, str]] = []
    outputs: list[dict[str, Any]] = []
    label_cls = message_class(topics.SCHEMA_LABEL)
    out_cls = message_class(topics.SCHEMA_CLASSIFICATION)
    ros2 = False
    bad: list[str] = []

    def on_message(topic: str, channel: Any, record: Any) -> None:
        nonlocal ros2
        if channel.message_encoding != topics.MESSAGE_ENCODING_PROTOBUF:
            ros2 = ros2 or channel.message_encoding == topics.MESSAGE_ENCODING_CDR
            return
        try:
            if topic == topics.TOPIC_IMU:
                imu.add(record.data)
            elif topic == topics.TOPIC_MOTORS:
                motors.add(record.data)
            elif topic == topics.TOPIC_LABEL:
                m = label_cls.FromString(record.data)
                labels.append((m.t_ns, m.label))
            elif topic == topics.TOPIC_CLASSIFICATION:
                m = out_cls.FromString(record.data)
                outputs.append(
                    {"t_ns": m.t_ns, "label": m.label, "valid": m.valid, "reason": m.reason}
                    | {f"p_{c}": p for c, p in zip(m.classes, m.probabilities, strict=False)}
                )
        except Exception as err:  # protobuf DecodeError and friends
            bad.append(f"{topic}: {err}")

    result = scan(path, on_message)
    if result.error and not (allow_unfinished and not ros2):
        hint = "; 'tracksense inspect --recover' writes a finished copy" if result.chunks else ""
        raise RecordingError(f"{path}: {result.error}{hint}")
    if not result.finished and not allow_unfinished:
        raise RecordingError(
            f"{path}: unfinished recording (no summary; the recorder was killed?); "
            "'tracksense inspect --recover' writes a finished copy"
        )
    if bad:
        raise RecordingError(f"{path}: {len(bad)} undecodable messages, first: {bad[0]}")
    if ros2:  # CDR channels but no summary: read_ros2_bag says why it can't be read
        return _ros2_recording(path, config)
    if topics.METADATA_RECORDING not in result.metadata and not result.counts:
        raise RecordingError(f"{path}: MCAP file without tracksense streams or metadata")

    t_imu, c_imu = imu.arrays()
    t_mot, c_mot = motors.arrays()
    starts = [int(t[0]) for t in (t_imu, t_mot) if len(t)]
    start_ns = min(starts) if starts else (labels[0][0] if labels else 0)

    imu_df = pd.DataFrame({"t": (t_imu - start_ns) / 1e9})
    for fld, col in _IMU_FIELDS.items():
        imu_df[col] = c_imu[fld]
    if len(imu_df) and imu_df["qw"].isna().all():
        imu_df = imu_df.drop(columns=["qw", "qx", "qy", "qz"])
    motor_df = pd.DataFrame({"t": (t_mot - start_ns) / 1e9})
    for fld, col in _MOTOR_FIELDS.items():
        motor_df[col] = c_mot[fld]
    label_df = pd.DataFrame(
        {
            "t": [(t - start_ns) / 1e9 for t, _ in labels],
            "label": [lab for _, lab in labels],
        }
    )
    out_df = pd.DataFrame(outputs)
    if len(out_df):
        out_df.insert(0, "t", (out_df.pop("t_ns") - start_ns) / 1e9)
    else:
        out_df = pd.DataFrame({"t": []})
    meta = dict(result.metadata.get(topics.METADATA_RECORDING, {}))
    vehicle_toml = result.metadata.get(topics.METADATA_VEHICLE, {}).get(
        topics.META_VEHICLE_TOML, ""
    )
    return Recording(
        path=str(path),
        imu=imu_df,
        motors=motor_df,
        labels=label_df,
        classifications=out_df,
        metadata=meta,
        start_ns=start_ns,
        finished=result.finished,
        counts=result.counts,
        vehicle_toml=vehicle_toml,
    )


def _ros2_recording(path: str | Path, config: VehicleConfig | None) -> Recording:
    import pandas as pd

    from tracksense.drivers.recording.ros2 import read_ros2_bag

    parts = read_ros2_bag(path, config=config)
    return Recording(
        path=str(path),
        imu=parts["imu"],
        motors=parts["motors"],
        labels=parts["labels"],
        classifications=pd.DataFrame({"t": []}),
        metadata=parts["metadata"],
        start_ns=parts["start_ns"],
        finished=True,  # read_ros2_bag refuses a bag without a summary
        counts=parts["counts"],
    )


def read_raw_can(path: str | Path) -> CanFrameBlock:
    """Every raw CAN frame of a recording, in time order."""
    cls = message_class(topics.SCHEMA_CAN_BLOCK)
    parts: list[Any] = []
    scan(path, lambda _t, _c, rec: parts.append(cls.FromString(rec.data)), [topics.TOPIC_CAN_RAW])
    if not parts:
        return CanFrameBlock(
            np.zeros(0, np.int64),
            np.zeros(0, np.uint32),
            np.zeros(0, np.bool_),
            np.zeros(0, np.uint8),
            np.zeros((0, 8), np.uint8),
        )
    data = np.frombuffer(b"".join(m.data for m in parts), dtype=np.uint8).reshape(-1, 8)
    return CanFrameBlock(
        t_ns=np.array([t for m in parts for t in m.t_ns], dtype=np.int64),
        arbitration_id=np.array([a for m in parts for a in m.arbitration_id], dtype=np.uint32),
        is_extended=np.array([e for m in parts for e in m.is_extended], dtype=np.bool_),
        dlc=np.array([d for m in parts for d in m.dlc], dtype=np.uint8),
        data=data,
        channel=parts[0].channel,
    )


def read_raw_serial(path: str | Path) -> SerialBlock:
    """Every raw serial read of a recording, in time order."""
    cls = message_class(topics.SCHEMA_SERIAL_BLOCK)
    parts: list[Any] = []
    scan(
        path, lambda _t, _c, rec: parts.append(cls.FromString(rec.data)), [topics.TOPIC_SERIAL_RAW]
    )
    return SerialBlock(
        t_ns=np.array([t for m in parts for t in m.t_ns], dtype=np.int64),
        length=np.array([n for m in parts for n in m.length], dtype=np.uint32),
        data=b"".join(m.data for m in parts),
        port=parts[0].port if parts else "",
    )
