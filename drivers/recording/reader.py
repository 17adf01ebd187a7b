"""Reading recordings: ``tracksense.read_recording`` and the raw streams.

Everything here reads through :class:`~tracksense.drivers.recording.stream.RecordingStream`,
one chunk at a time (never the whole file in memory): finished files through their chunk
index, files a killed recorder left behind with the stream reader (every complete chunk is
read, the file is reported unfinished). A damaged chunk is skipped with a warning and leaves
a gap; time going backwards is reported and the samples it would fold in are dropped.
Blocks are decoded to numpy columns; there is no per-sample Python work.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.stream import (
    IMU_FIELDS,
    MOTOR_FIELDS,
    RecordingStream,
    require_tracksense,
)
from tracksense.drivers.samples import CanFrameBlock, SerialBlock
from tracksense.errors import RecordingError

if TYPE_CHECKING:
    import pandas as pd

    from tracksense.config import VehicleConfig

__all__ = [
    "IMU_COLUMNS",
    "MOTOR_COLUMNS",
    "Recording",
    "embedded_vehicle",
    "open_stream",
    "read_raw_can",
    "read_raw_serial",
    "read_recording",
    "vehicle_toml_of",
]

IMU_COLUMNS = ("t", "ax", "ay", "az", "gx", "gy", "gz")
MOTOR_COLUMNS = ("t", "current_left", "current_right", "speed_left", "speed_right")


def open_stream(
    path: str | Path,
    *,
    allow_unfinished: bool = False,
    raw: bool = False,
    raw_blocks: bool = False,
    columns: dict[str, Any] | None = None,
    on_warning: Any = None,
) -> RecordingStream:
    """A :class:`RecordingStream` of ``path``, refused up front when it surely is unfinished.

    Raises
    ------
    RecordingError
        Not MCAP, empty, or (unless allowed) without the closing footer.
    """
    stream = RecordingStream(
        path, raw=raw, raw_blocks=raw_blocks, columns=columns, on_warning=on_warning
    )
    if not allow_unfinished and not stream.walk.closed:
        from tracksense.drivers.recording.chunks import records_problem

        # a finished file with bytes after its end (a copy appended to, a second writer)
        # is not an unfinished one: say which
        problem = records_problem(path)
        if "more bytes follow" in problem:
            raise RecordingError(
                f"{path}: {problem}; 'tracksense inspect --recover' writes a copy without them"
            )
        raise RecordingError(
            f"{path}: unfinished recording (the file ends without its footer: the recorder "
            "was killed?); 'tracksense inspect --recover' writes a finished copy"
        )
    return stream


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
    warnings: list[str] = field(default_factory=list)  # damaged chunks, time going back

    @property
    def duration_s(self) -> float:
        """Origin to the end of the data: the last IMU or motor sample plus one mean sample
        period of its stream (the duration ``inspect`` and ``label`` quote, see
        :mod:`~tracksense.drivers.recording.segments`)."""
        from tracksense.drivers.recording.segments import stream_end_s

        ends = [
            stream_end_s(float(df["t"].iloc[0]), float(df["t"].iloc[-1]), len(df))
            for df in (self.imu, self.motors)
            if len(df)
        ]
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
        return embedded_vehicle(self.path, self.vehicle_toml)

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
    stream = open_stream(path, allow_unfinished=allow_unfinished)
    parts: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]] = {
        t: [] for t in topics.DECODED_TOPICS
    }
    labels: list[tuple[int, str]] = []
    outputs: list[dict[str, Any]] = []
    for chunk in stream:
        for topic, block in chunk.blocks.items():
            parts[topic].append(block)
        labels += chunk.labels
        outputs += chunk.classifications
    if stream.foreign_encoding == topics.MESSAGE_ENCODING_CDR:
        return _ros2_recording(path, config)  # read_ros2_bag says why it can't be read
    require_tracksense(stream, allow_unfinished=allow_unfinished)
    t_imu, c_imu = _joined(parts[topics.TOPIC_IMU], IMU_FIELDS)
    t_mot, c_mot = _joined(parts[topics.TOPIC_MOTORS], MOTOR_FIELDS)
    starts = [int(t[0]) for t in (t_imu, t_mot) if len(t)]
    start_ns = min(starts) if starts else (labels[0][0] if labels else 0)

    imu_df = pd.DataFrame({"t": (t_imu - start_ns) / 1e9})
    for fld, col in IMU_FIELDS.items():
        imu_df[col] = c_imu[fld]
    if len(imu_df) and imu_df["qw"].isna().all():
        imu_df = imu_df.drop(columns=["qw", "qx", "qy", "qz"])
    motor_df = pd.DataFrame({"t": (t_mot - start_ns) / 1e9})
    for fld, col in MOTOR_FIELDS.items():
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
    info = stream.info
    return Recording(
        path=str(path),
        imu=imu_df,
        motors=motor_df,
        labels=label_df,
        classifications=out_df,
        metadata=dict(info.metadata.get(topics.METADATA_RECORDING, {})),
        start_ns=start_ns,
        finished=info.finished,
        counts=stream.counts,
        vehicle_toml=vehicle_toml_of(info.metadata),
        warnings=list(stream.warnings),
    )


def embedded_vehicle(path: str | Path, vehicle_toml: str) -> VehicleConfig | None:
    """The vehicle config a recording at ``path`` carries as TOML text (None when "")."""
    if not vehicle_toml:
        return None
    from tracksense.config import parse_vehicle_config

    # recorded with it: an implausible quantity is said, the recording still opens
    return parse_vehicle_config(vehicle_toml, f"{path} (embedded vehicle)", implausible="warn")


def vehicle_toml_of(metadata: dict[str, dict[str, str]]) -> str:
    """The vehicle TOML text a recording's metadata carries ("" when none)."""
    return metadata.get(topics.METADATA_VEHICLE, {}).get(topics.META_VEHICLE_TOML, "")


def _joined(
    blocks: list[tuple[np.ndarray, dict[str, np.ndarray]]], fields: dict[str, str]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    if not blocks:
        return np.zeros(0, np.int64), {f: np.zeros(0) for f in fields}
    t = np.concatenate([b[0] for b in blocks])
    return t, {f: np.concatenate([b[1][f] for b in blocks]) for f in fields}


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


def _raw_messages(path: str | Path, topic: str) -> list[Any]:
    stream = open_stream(path, allow_unfinished=True, raw=True)
    out: list[Any] = []
    for chunk in stream:
        out += chunk.raw.get(topic, [])
    return out


def can_block_of(parts: list[Any]) -> CanFrameBlock:
    """One :class:`CanFrameBlock` of decoded ``CanFrameBlock`` protobuf messages."""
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


def serial_block_of(parts: list[Any]) -> SerialBlock:
    """One :class:`SerialBlock` of decoded ``SerialBlock`` protobuf messages."""
    return SerialBlock(
        t_ns=np.array([t for m in parts for t in m.t_ns], dtype=np.int64),
        length=np.array([n for m in parts for n in m.length], dtype=np.uint32),
        data=b"".join(m.data for m in parts),
        port=parts[0].port if parts else "",
    )


def read_raw_can(path: str | Path) -> CanFrameBlock:
    """Every raw CAN frame of a recording, in file order (intact chunks)."""
    return can_block_of(_raw_messages(path, topics.TOPIC_CAN_RAW))


def read_raw_serial(path: str | Path) -> SerialBlock:
    """Every raw serial read of a recording, in file order (intact chunks)."""
    return serial_block_of(_raw_messages(path, topics.TOPIC_SERIAL_RAW))
