"""One recording (or the splits of one run) -> its feature table, streamed.

The recording is read chunk by chunk (:func:`~tracksense.drivers.recording.reader.open_stream`)
and its decoded blocks pushed to one :class:`~tracksense.features.windows.StreamingExtractor`
a few windows at a time, so memory is bounded by a few chunks and the windows in flight,
whatever the size or time span of the file; the labels are put on the windows at the end. A
ROS 2 bag is read whole by its topic map and goes through the batch run of the extractor.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.config import VehicleConfig, load_vehicle_config
from tracksense.features.labels import assign_labels
from tracksense.features.rates import device_clock_s
from tracksense.pipeline.runs import run_chunks

if TYPE_CHECKING:
    import pandas as pd

    from tracksense.pipeline.feature_columns import FeatureColumns

__all__ = ["PUSH_SAMPLES", "extract_columns", "extract_recording", "warn_other_vehicle"]

log = logging.getLogger(__name__)

# Samples handed to the extractor at a time (~55 s of a 400 Hz IMU + 2 x 100 Hz motors,
# ~10 windows of 10 s at a 5 s hop): its work is vectorised over the windows of a push, so
# fewer windows a call cost more Python per window (1 << 13: ~3 windows, +30 % CPU); more
# grow its temporaries (~2 MiB per window in flight) for little gain.
PUSH_SAMPLES = 1 << 15


def extract_recording(
    path: str | Path,
    *,
    config: VehicleConfig | None = None,
    window_s: float | None = None,
    hop_s: float | None = None,
    recording: str | None = None,
) -> pd.DataFrame:
    """Feature table of one recording; the vehicle config embedded in it is the default.

    The recording is read chunk by chunk and its windows assembled as the data arrives
    (:class:`~tracksense.features.windows.StreamingExtractor`), so memory is bounded by a
    few chunks and the windows in flight, whatever the size or time span of the file.
    """
    return extract_columns(
        path, config=config, window_s=window_s, hop_s=hop_s, recording=recording
    ).frame()


def extract_columns(
    path: str | Path | Sequence[str | Path],
    *,
    config: VehicleConfig | None = None,
    window_s: float | None = None,
    hop_s: float | None = None,
    recording: str | None = None,
) -> FeatureColumns:
    """:func:`extract_recording` as numpy columns (no pandas: what ``extract`` writes).

    ``recording`` names the run in the table's ``recording`` column (default: the stem).
    ``path`` may be the splits of one run, in order: they are read as one continuous run
    (windows across the splits), with the first split's settings and origin.
    """
    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.reader import embedded_vehicle, open_stream, vehicle_toml_of
    from tracksense.drivers.recording.ros2 import has_ros2_channels
    from tracksense.drivers.recording.sniff import refuse_foreign
    from tracksense.features.labels import window_labels
    from tracksense.features.table import CONTRACT_COLUMNS, TableSettings
    from tracksense.pipeline.feature_columns import FeatureColumns, RowStore

    paths = [path] if isinstance(path, str | Path) else list(path)
    path = paths[0]
    for p in paths:
        refuse_foreign(p)  # a .db3 bag, a CAN log, ...: what it is and what reads it
    columns = {topics.TOPIC_IMU: _IMU_PUSH, topics.TOPIC_MOTORS: _MOTOR_PUSH}
    stream = open_stream(path, columns=columns)  # an unfinished file is refused here
    # the summary, read once and compactly, tells a ROS 2 bag from a tracksense recording
    info = stream.walk.read_summary()
    if len(paths) == 1 and has_ros2_channels(info.schemas, info.channels):
        table = _extract_in_memory(
            path, config=config, window_s=window_s, hop_s=hop_s, recording=recording
        )
        return FeatureColumns.of_frame(table)
    ex: Any = None
    rows: RowStore | None = None
    labels: list[tuple[int, str]] = []
    feed = _Feed()
    start_ns: int | None = None
    first = [stream]  # the first split, already open

    def open_one(p: str | Path) -> Any:
        return first.pop() if first else open_stream(p, columns=columns)

    for origin, chunk in run_chunks(paths, open_one):
        if ex is None:
            if config is not None:
                warn_other_vehicle(path, config, info.metadata)
            vehicle = config or embedded_vehicle(path, vehicle_toml_of(info.metadata))
            ex = _extractor(path, vehicle, window_s, hop_s, info.metadata, recording)
            rows = RowStore((*CONTRACT_COLUMNS, *ex.context_names))
        start_ns = origin
        labels += chunk.labels
        if origin is not None and feed.add(chunk, origin) >= PUSH_SAMPLES:
            rows.add(feed.push(ex))
    if ex is None:
        ex = _extractor(path, config, window_s, hop_s, info.metadata, recording)
        rows = RowStore((*CONTRACT_COLUMNS, *ex.context_names))
    assert rows is not None
    rows.add(feed.push(ex))
    rows.add(ex.flush())
    settings = TableSettings.of_extraction(ex.config, ex.window_s, ex.hop_s)
    out = FeatureColumns(rows.columns(), settings, context=ex.context_names)
    meta_label = info.metadata.get(topics.METADATA_RECORDING, {}).get(topics.META_LABEL)
    if len(out):  # every table has the label columns, labels or not (tables concatenate)
        origin_ns = start_ns if start_ns is not None else labels[0][0]
        times = np.array([(t - origin_ns) / 1e9 for t, _ in labels], dtype=float)
        names = {x for _, x in labels}
        fallback = next(iter(names)) if len(names) == 1 else meta_label
        cols = out.columns
        got = window_labels(
            cols["t_start"], cols["t_end"], times, np.array([x for _, x in labels], object),
            fallback,
        )  # fmt: skip
        cols["label"], cols["label_fraction"], cols["label_mixed"] = (
            got.label, got.fraction, got.mixed
        )  # fmt: skip
        out.labelled = True
    return out


def warn_other_vehicle(
    path: str | Path,
    config: VehicleConfig,
    metadata: dict[str, dict[str, str]],
    verb: str = "extracted",
) -> None:
    """One warning line when ``--config`` is another vehicle than the recording's own.

    A warning, not a refusal: ``--config`` is an explicit choice (the table records the
    config it was extracted with, and ``live``/``replay`` name a model of another vehicle),
    but one vehicle's data under another's physics is rarely meant, so the line names
    both. Another version of the same vehicle's file (same name, another digest) is the
    way to extract again with a corrected config (a fixed signal role, a measured
    sprocket radius): no line.
    """
    from tracksense.drivers.recording import topics

    meta = metadata.get(topics.METADATA_RECORDING, {})
    name, digest = meta.get(topics.META_VEHICLE), meta.get(topics.META_VEHICLE_DIGEST)
    if not name or name == config.name or digest == config.digest:
        return
    log.warning(
        f"{path}: recorded with vehicle {name!r} (config {digest or '?'}) but {verb} with "
        f"--config vehicle {config.name!r} ({config.digest}): the features use {config.name}'s "
        "config"
    )


def _extractor(
    path: str | Path,
    vehicle: VehicleConfig | None,
    window_s: float | None,
    hop_s: float | None,
    metadata: dict[str, dict[str, str]],
    recording: str | None = None,
) -> Any:
    from tracksense.drivers.recording import topics
    from tracksense.features.windows import StreamingExtractor

    label = metadata.get(topics.METADATA_RECORDING, {}).get(topics.META_LABEL, "")
    return StreamingExtractor(
        vehicle or load_vehicle_config(),
        window_s,
        hop_s,
        recording=recording or Path(path).stem,
        label=label,
        source=str(path),  # named in the measured-rate warning lines
        look_ahead=False,  # pushes of many windows: the next window's work comes with them
    )


class _Feed:
    """Decoded blocks waiting to be pushed to the extractor: the chunks' pieces as they
    came (views of their messages' bytes), joined and put in seconds from the origin once
    a push, so each sample is copied once on its way to the extractor."""

    def __init__(self) -> None:
        self.imu: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self.motors: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self.n = 0
        self.origin = 0  # [ns]; the same for every chunk (with_origin)

    def add(self, chunk: Any, origin: int) -> int:
        from tracksense.drivers.recording import topics

        self.origin = origin
        for topic, parts in chunk.pieces.items():
            (self.imu if topic == topics.TOPIC_IMU else self.motors).extend(parts)
            self.n += sum(len(p[0]) for p in parts)
        return self.n

    def push(self, ex: Any) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        for parts, names, stream in (
            (self.imu, _IMU_PUSH, "imu"),
            (self.motors, _MOTOR_PUSH, "motors"),
        ):
            if parts:
                n = sum(len(p[0]) for p in parts)
                # the extractor's (columns, samples) block after the samples it holds, each
                # column joined into its row: the samples' one copy
                block = ex.column_block(stream, n)
                t_ns = np.concatenate([p[0] for p in parts])
                np.subtract(t_ns, self.origin, out=t_ns)  # whole ns, then seconds
                np.divide(t_ns, 1e9, out=block[0])
                clock = None
                for i, name in enumerate(names, 1):
                    pieces = [p[1][name] for p in parts]
                    if name == "device_t_ns":  # the IMU's device clock (for the rate)
                        clock = device_clock_s(np.concatenate(pieces))
                    else:
                        np.concatenate(pieces, out=block[i])
                rows += ex.push_columns(stream, block, clock)
                parts.clear()
        self.n = 0
        return rows


# protobuf columns in the order the extractor's push_imu / push_motors take them
_IMU_PUSH = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z", "device_t_ns")
_MOTOR_PUSH = ("current_left", "current_right", "track_speed_left", "track_speed_right")


def _extract_in_memory(
    path: str | Path,
    *,
    config: VehicleConfig | None,
    window_s: float | None,
    hop_s: float | None,
    recording: str | None = None,
) -> pd.DataFrame:
    """A ROS 2 bag: read whole by its topic map, then the batch run of the extractor."""
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.features.windows import extract_windows

    rec = read_recording(path, config=config)
    vehicle = config or rec.vehicle() or load_vehicle_config()
    table = extract_windows(
        rec.imu,
        rec.motors,
        vehicle,
        window_s=window_s,
        hop_s=hop_s,
        recording=recording or Path(path).stem,
        label=rec.label or "",
        source=str(path),
    )
    _with_settings(table, vehicle, window_s, hop_s)
    if len(table):
        table = assign_labels(table, rec.labels, rec.label)
    return table


def _with_settings(
    table: pd.DataFrame, config: VehicleConfig, window_s: float | None, hop_s: float | None
) -> pd.DataFrame:
    """The table, carrying the settings it was extracted with (written into its Parquet)."""
    from tracksense.features.table import TableSettings, attach_settings

    return attach_settings(table, TableSettings.of_extraction(config, window_s, hop_s))
