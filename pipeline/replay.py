"""``tracksense replay``: the live loop on a recording, as fast as it reads or paced.

Raw frames go through the StreamLogger again when the file has raw streams, else the
decoded streams. With ``--realtime`` the raw streams go through the live loop's acquisition
engine over recording-backed drivers, paced at ``--speed``
(:func:`~tracksense.pipeline.live_runner.replay_through_engine`: replay = live by
construction); without it they are decoded a block at a time while both run forward (numpy,
>= 500x real time), item by item in recorded order, as the engine feeds them, once a stream
steps back (tested equal). Its per-window features and decisions before the temporal filter
equal offline ``extract`` + ``predict`` on the same file. The splits of one recorder run,
given in any order, replay as one run in split order, as ``extract`` joins them
(:func:`~tracksense.pipeline.runs.plan_runs`: a split missing in the middle, a file given
twice, another run's file are refused in one line; an unfinished file is skipped, named).
"""

from __future__ import annotations

import heapq
import logging
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrame
from tracksense.errors import TracksenseError
from tracksense.pipeline.decision import Decision
from tracksense.pipeline.live_core import (
    STREAM_IMU,
    STREAM_MOTORS,
    LiveClassifier,
)
from tracksense.pipeline.sample_blocks import SampleBlocks

__all__ = ["replay_paths", "replay_recording"]

log = logging.getLogger(__name__)


class _Pacer:
    """Sleeps so that data time ``t_ns`` is delivered at its wall time (``--realtime``),
    ``speed`` data seconds per wall second."""

    def __init__(self, realtime: bool, speed: float = 1.0) -> None:
        self.realtime = realtime
        self.speed = speed
        self._origin: tuple[int, float] | None = None

    def __call__(self, t_ns: int) -> None:
        if not self.realtime:
            return
        if self._origin is None:
            self._origin = (t_ns, time.monotonic())
        delay = self._origin[1] + (t_ns - self._origin[0]) / 1e9 / self.speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def replay_paths(path: str | Path | Sequence[str | Path]) -> list[str | Path]:
    """The files to replay as one run, in order: one recording, or the splits of one
    recorder run given in any order (sorted by their split index, as ``extract`` does).
    An unfinished split (no footer: the recorder was killed) is left out with a warning
    naming it; any other file that cannot be read is refused.

    Raises
    ------
    TracksenseError
        A file given twice, a split missing in the middle, files of more than one run, a
        file that is missing or no recording.
    """
    from tracksense.drivers.recording.sniff import refuse_foreign

    paths = [path] if isinstance(path, str | Path) else list(path)
    for p in paths:
        refuse_foreign(p)  # a bag folder, a CAN log, ...: what it is and what reads it
    if len(paths) < 2:
        return paths
    from tracksense.pipeline.runs import plan_runs, recording_meta

    runs = plan_runs(paths)
    kept = []
    for run in runs:
        if len(runs) > 1 and len(run.paths) == 1 and recording_meta(run.paths[0]) is None:
            why, unfinished = _unreadable(run.paths[0])
            if not unfinished:
                raise TracksenseError(why)
            log.warning(f"{why}; skipped, not replayed")
            continue
        kept.append(run)
    if not kept:  # none readable: the first file's own error when it is opened
        return [runs[0].paths[0]]
    if len(kept) > 1:
        a, b = kept[0].paths[0], kept[1].paths[0]
        raise TracksenseError(
            f"{b}: not a split of the run of {a} (another run id, or none): replay plays "
            "one run; give one recording or the splits of one run"
        )
    return list(kept[0].paths)


def _unreadable(path: str | Path) -> tuple[str, bool]:
    """Why ``path`` has no readable summary (the reader's own line), and whether it is an
    unfinished recording (MCAP without its footer) rather than no recording at all."""
    from tracksense.drivers.recording.reader import open_stream

    try:
        open_stream(path, on_warning=_quiet)
    except TracksenseError as err:
        try:
            unfinished = not open_stream(path, allow_unfinished=True, on_warning=_quiet).walk.closed
        except TracksenseError:
            unfinished = False
        return str(err), unfinished
    return f"{path}: no readable summary", False


def _quiet(_line: str) -> None:
    """A probe's warnings: the real pass says them."""


def replay_recording(
    path: str | Path | Sequence[str | Path],
    model: Any,
    *,
    config: VehicleConfig | None = None,
    window_s: float | None = None,
    hop_s: float | None = None,
    temporal: str = "auto",
    p_stay: float | None = None,
    realtime: bool = False,
    speed: float = 1.0,
    source: str = "auto",
    on_decision: Callable[[Decision], None] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    trained_windowing: dict[str, float] | None = None,
    trained_settings: Any = None,
    gate: Any = None,
    on_block: Callable[[str, np.ndarray, np.ndarray], None] | None = None,
) -> list[Decision]:
    """Run the live pipeline on a recording, read chunk by chunk (bounded memory).

    ``path`` is one recording or the splits of one recorder run, in any order
    (:func:`replay_paths`): they replay as one continuous run.

    ``source="raw"`` decodes the raw CAN frames and serial reads again through
    :class:`StreamLogger` (the default when the file has both raw streams); ``"decoded"``
    pushes the recorded decoded streams. ``on_row`` receives every window's feature row,
    ``on_block`` every decoded block pushed (``LiveClassifier.block_sink``).
    ``trained_windowing``, ``trained_settings`` and ``gate`` are the model file's window
    length / hop, training-table settings and out-of-distribution gate
    (see :class:`~tracksense.pipeline.live_core.LiveClassifier`).
    ``realtime`` paces the data at ``speed`` data seconds per wall second; raw streams then
    go through the acquisition engine, as live (the hooks are called on its feed thread).
    A damaged chunk is skipped with a warning (its windows are invalid), as in ``extract``.
    """
    from tracksense.drivers.recording.ros2 import is_ros2_bag

    paths = replay_paths(path)
    path = paths[0]
    bag = len(paths) == 1 and is_ros2_bag(path)  # read in place by its topic map, as extract
    if bag and source == "raw":
        raise TracksenseError(f"{path}: a ROS 2 bag has no raw CAN + serial streams to replay")
    probe, use_raw = (None, False) if bag else _choose_source(paths, source)
    if config is not None and probe is not None:
        _check_config(path, config, probe.info.metadata, raw=use_raw)
    out: list[Decision] = []

    def emit(decisions: list[Decision]) -> None:
        for d in decisions:
            out.append(d)
            if on_decision is not None:
                on_decision(d)

    def emit_one(d: Decision) -> None:
        emit([d])

    def make(t0_ns: int | None, embedded_of: Callable[[], Any] | None = None) -> LiveClassifier:
        from tracksense.config import load_vehicle_config
        from tracksense.drivers.recording.reader import embedded_vehicle, vehicle_toml_of

        if embedded_of is not None:  # a bag's own vehicle
            embedded = embedded_of()
        else:
            embedded = embedded_vehicle(path, vehicle_toml_of(probe.info.metadata))
        vehicle = config or embedded or load_vehicle_config()
        _check_model(model, vehicle, window_s, hop_s, trained_windowing, trained_settings)
        clf = LiveClassifier(
            model,
            vehicle,
            window_s=window_s,
            hop_s=hop_s,
            temporal=temporal,
            p_stay=p_stay,
            t0_ns=t0_ns,
            trained_windowing=trained_windowing,
            trained_settings=trained_settings,
            gate=gate,
        )
        clf.extractor.source = str(path)  # its rate warnings name the file
        if on_row is not None:
            clf.row_sink = on_row
        clf.block_sink = on_block  # every decoded block pushed (a live view)
        return clf

    if bag:
        clf = _replay_bag(path, config, make, emit, _Pacer(realtime, speed))
    elif use_raw and realtime:  # as live: the engine over recording-backed drivers
        from tracksense.pipeline.live_runner import replay_through_engine

        clf = make(None)
        files = [str(p) for p in paths]
        replay_through_engine(files, clf, realtime=True, speed=speed, on_decision=emit_one)
    else:
        clf = _replay_files(paths, use_raw, make, emit, _Pacer(realtime, speed))
    _refuse_no_window(paths, out, clf)
    return out


def _replay_bag(
    path: str | Path,
    config: VehicleConfig | None,
    make: Callable[..., LiveClassifier],
    emit: Callable[[list[Decision]], None],
    pacer: _Pacer,
) -> LiveClassifier:
    """A ROS 2 bag, read in place by its topic map (as extract reads it) as one decoded
    chunk; its classifier gets the bag's own vehicle."""
    from tracksense.drivers.recording.reader import read_recording

    rec = read_recording(path, config=config)
    clf = _replay_decoded(iter([_bag_chunk(rec)]), lambda t0: make(t0, rec.vehicle), emit, pacer)
    emit(clf.finish())
    return clf


def _replay_files(
    paths: Sequence[str | Path],
    use_raw: bool,
    make: Callable[..., LiveClassifier],
    emit: Callable[[list[Decision]], None],
    pacer: _Pacer,
) -> LiveClassifier:
    """Tracksense recordings (the splits of one run) chunk by chunk, from the raw frames
    (``use_raw``) or the decoded streams."""
    from tracksense.drivers.recording.reader import open_stream
    from tracksense.pipeline.runs import run_chunks

    # from raw frames the decoded streams are only checked, not converted
    decoded = _decoded_columns().values()
    wanted = {topic: () for topic, _ in decoded} if use_raw else dict(decoded)

    def open_one(p: str | Path) -> Any:
        return open_stream(p, raw_blocks=use_raw, columns=wanted)

    # each file checked once read (unfinished, not tracksense), as extract checks it
    chunks = run_chunks(paths, open_one, origins=not use_raw)
    if use_raw:
        clf = _replay_raw((chunk for _, chunk in chunks), make, emit)
    else:
        clf = _replay_decoded(chunks, make, emit, pacer)
    emit(clf.finish())
    return clf


def _bag_chunk(rec: Any) -> tuple[int, Any]:
    """A ROS 2 bag read whole (:func:`~tracksense.drivers.recording.reader.read_recording`)
    as one (origin, chunk) of decoded blocks, the form :func:`_replay_decoded` takes."""
    from types import SimpleNamespace

    from tracksense.drivers.recording.reader import IMU_COLUMNS, MOTOR_COLUMNS

    cols = _decoded_columns()
    imu, mot = rec.imu, rec.motors
    blocks = {}
    if len(imu):
        t_ns = rec.start_ns + np.round(imu["t"].to_numpy() * 1e9).astype(np.int64)
        c = {
            f: imu[col].to_numpy(float)
            for f, col in zip(cols[STREAM_IMU][1][:6], IMU_COLUMNS[1:], strict=True)
        }
        c[DEVICE_FIELD] = None  # a bag's IMU has no device clock: its stamps only
        blocks[cols[STREAM_IMU][0]] = (t_ns, c)
    if len(mot):
        t_ns = rec.start_ns + np.round(mot["t"].to_numpy() * 1e9).astype(np.int64)
        names = cols[STREAM_MOTORS][1]
        c = {f: mot[col].to_numpy(float) for f, col in zip(names, MOTOR_COLUMNS[1:], strict=True)}
        blocks[cols[STREAM_MOTORS][0]] = (t_ns, c)
    return rec.start_ns, SimpleNamespace(blocks=blocks)


def _choose_source(paths: Sequence[str | Path], source: str) -> tuple[Any, bool]:
    """The first file's stream (a probe: the real pass warns) and whether to replay the raw
    streams: ``"raw"`` (refused when a file lacks them), ``"decoded"``, or ``"auto"`` (raw
    when every file has both raw streams)."""
    from tracksense.drivers.recording.reader import open_stream

    probe = open_stream(paths[0], on_warning=_quiet)
    lacking = [
        p
        for i, p in enumerate(paths)
        if not _has_raw_streams(p, probe if i == 0 else open_stream(p, on_warning=_quiet))
    ]
    if source == "raw" and lacking:
        raise TracksenseError(f"{lacking[0]}: no raw CAN + serial streams to replay")
    return probe, source == "raw" or (source == "auto" and not lacking)


def _check_config(
    path: str | Path, config: VehicleConfig, metadata: dict[str, dict[str, str]], *, raw: bool
) -> None:
    """``--config`` of another vehicle than the recording's: one warning line, as
    ``extract`` gives; one that cannot decode the raw frames refused, naming the way out
    (before any window: its DBC error alone reads as a broken vehicle file)."""
    from tracksense.drivers.can_bus import MotorDecoder
    from tracksense.errors import ConfigError
    from tracksense.pipeline.extract_recording import warn_other_vehicle

    warn_other_vehicle(path, config, metadata, verb="replayed")
    if not raw:
        return
    try:
        MotorDecoder(config)
    except ConfigError as err:
        raise TracksenseError(
            f"{path}: --config vehicle {config.name!r} cannot decode this recording's raw CAN "
            f"frames ({err}); give the recording's own vehicle file, or --source decoded"
        ) from err


def _refuse_no_window(
    paths: Sequence[str | Path], out: list[Decision], clf: LiveClassifier
) -> None:
    """0 decisions is never a silent success: the reason ``extract`` gives for the run."""
    if out:
        return
    from tracksense.pipeline.extract import why_no_windows

    reason, _ = why_no_windows(list(paths), clf.extractor.window_s)
    raise TracksenseError(f"{' + '.join(str(p) for p in paths)}: 0 windows: {reason}")


def _check_model(
    model: Any,
    vehicle: VehicleConfig,
    window_s: float | None,
    hop_s: float | None,
    trained_windowing: dict[str, float] | None,
    trained_settings: Any,
) -> None:
    """The model checks with another vehicle's model named first (LiveClassifier runs them
    again, in its own order, once they pass)."""
    from tracksense.pipeline.model_checks import check_model, model_features

    f = vehicle.features
    check_model(
        model_features(model), vehicle, trained_windowing, trained_settings,
        window_s=f.window_s if window_s is None else window_s,
        hop_s=f.hop_s if hop_s is None else hop_s,
    )  # fmt: skip


def _has_raw_streams(path: str | Path, stream: Any) -> bool:
    """Both raw streams hold messages: from the summary statistics, else one pass."""
    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.stream import topics_with_messages

    found = topics_with_messages(stream.walk.read_summary())
    if found is None:
        found = set()
        for chunk in stream:
            found |= set(chunk.log_times)
    return set(topics.RAW_TOPICS) <= found


def _replay_raw(
    stream: Iterable[Any],
    make: Callable[[int | None], LiveClassifier],
    emit: Callable[[list[Decision]], None],
) -> LiveClassifier:
    """Raw frames of each chunk through the StreamLogger again, as fast as they decode.

    The frames and reads of several chunks at a time go through the logger's block decoders
    (numpy; the samples the frame-by-frame path gives). From the first raw stream that runs
    backwards in time, each chunk's items go one by one in recorded order, each stream in
    its own order (as the acquisition engine feeds a live run).
    """
    from tracksense.drivers.logger import StreamLogger
    from tracksense.drivers.recording import topics

    clf = make(None)
    blocks = SampleBlocks(lambda s, t, d, dev: emit(clf.push_block(s, t, d, dev)))
    logger = StreamLogger(None, clf.config, on_motor=blocks.on_motor, on_imu=blocks.on_imu)
    bulk: _RawBatch | None = _RawBatch(logger, clf, emit)
    for chunk in stream:
        can = _joined_can(chunk.raw_blocks.get(topics.TOPIC_CAN_RAW, []))
        serial = _joined_serial(chunk.raw_blocks.get(topics.TOPIC_SERIAL_RAW, []))
        if bulk is not None and bulk.add(can, serial):
            continue
        if bulk is not None:  # a raw stream ran backwards: item by item from here on
            bulk.decode()
            bulk = None
        frames = can.frames() if can is not None else []
        reads = serial.chunks() if serial is not None else []
        for item in heapq.merge(frames, reads, key=lambda i: i.t_ns):
            if isinstance(item, CanFrame):
                logger.on_can_frame(item)
            else:
                logger.on_serial_chunk(item)
    if bulk is not None:
        bulk.decode()
    logger.close()
    blocks.flush()
    return clf


def _joined_can(blocks: list[Any]) -> Any:
    """One CanFrameBlock of several (None for none)."""
    if len(blocks) < 2:
        return blocks[0] if blocks else None
    from tracksense.drivers.samples import CanFrameBlock

    cols = ("t_ns", "arbitration_id", "is_extended", "dlc", "data")
    joined = (np.concatenate([getattr(b, c) for b in blocks]) for c in cols)
    return CanFrameBlock(*joined, channel=blocks[0].channel)


def _joined_serial(blocks: list[Any]) -> Any:
    """One SerialBlock of several (None for none)."""
    if len(blocks) < 2:
        return blocks[0] if blocks else None
    from tracksense.drivers.samples import SerialBlock

    t = np.concatenate([b.t_ns for b in blocks])
    length = np.concatenate([b.length for b in blocks])
    return SerialBlock(t, length, b"".join(b.data for b in blocks), port=blocks[0].port)


# Raw frames and reads decoded at a time by a replay without --realtime (~80 s of 2 x 100 Hz
# motor frames and 200 serial reads a second): numpy's per-call cost, and the extractor's
# per-window-batch cost, spread over ~16 windows; ~25 MiB in flight.
RAW_BATCH_ITEMS = 1 << 15


class _RawBatch:
    """Raw CAN and serial messages of several chunks, decoded at once by the logger's block
    decoders while both raw streams run forward in time."""

    def __init__(self, logger: Any, clf: LiveClassifier, emit: Callable[[list[Decision]], None]):
        self.logger, self.clf, self.emit = logger, clf, emit
        self.parts: tuple[list[Any], list[Any]] = ([], [])
        self.items = 0
        self.last = [np.iinfo(np.int64).min] * 2  # the latest raw time of each stream

    def add(self, can: Any, serial: Any) -> bool:
        """Take a chunk's raw CAN and serial blocks (or None); False (and nothing taken)
        when a stream's times would go backwards."""
        for block, last in zip((can, serial), self.last, strict=True):
            t = block.t_ns if block is not None else ()
            if len(t) and not (t[0] >= last and (np.diff(t) >= 0).all()):
                return False
        for i, block in enumerate((can, serial)):
            if block is not None and len(block):
                self.last[i] = int(block.t_ns[-1])
                self.parts[i].append(block)
                self.items += len(block)
        if self.items >= RAW_BATCH_ITEMS:
            self.decode()
        return True

    def decode(self) -> None:
        can, serial = _joined_can(self.parts[0]), _joined_serial(self.parts[1])
        if can is not None:
            m = self.logger.on_can_block(can)
            data = np.column_stack(
                [m.current_left, m.current_right, m.track_speed_left, m.track_speed_right]
            )
            self.emit(self.clf.push_block(STREAM_MOTORS, m.t_ns, data))
        if serial is not None:
            imu = self.logger.on_serial_block(serial)
            data = np.hstack([imu.acc, imu.gyro])
            self.emit(self.clf.push_block(STREAM_IMU, imu.t_ns, data, imu.device_t_ns))
        self.parts = ([], [])
        self.items = 0


def _decoded_columns() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Live stream -> (recording topic, protobuf columns in the order pushed; the IMU's
    device clock last, pushed beside the data)."""
    from tracksense.drivers.recording import topics

    return {
        STREAM_IMU: (
            topics.TOPIC_IMU,
            ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z", DEVICE_FIELD),
        ),
        STREAM_MOTORS: (
            topics.TOPIC_MOTORS,
            ("current_left", "current_right", "track_speed_left", "track_speed_right"),
        ),
    }


def _replay_decoded(
    chunks: Iterator[tuple[int | None, Any]],
    make: Callable[[int | None], LiveClassifier],
    emit: Callable[[list[Decision]], None],
    pace: _Pacer,
) -> LiveClassifier:
    """The recorded decoded streams, chunk by chunk (``chunks``: (origin, chunk) pairs of
    the run, :func:`~tracksense.pipeline.runs.run_chunks`); with ``--realtime`` cut in
    small blocks in time order as they would arrive (hop / 50): only the pieces that hold
    samples exist, whatever the time span."""
    cols = _decoded_columns()
    clf: LiveClassifier | None = None
    batch: dict[str, list[tuple[np.ndarray, np.ndarray, Any]]] = {}
    for origin, chunk in chunks:
        if origin is None:  # no decoded sample yet: nothing to push
            continue
        if clf is None:
            clf = make(origin)
        step = clf.extractor.hop_s / 50
        pieces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, Any]] = {}
        for name, (topic, fields) in cols.items():
            if topic in chunk.blocks:
                t_ns, c = chunk.blocks[topic]
                t = (t_ns - origin) / 1e9
                a = np.column_stack([c[f] for f in fields if f != DEVICE_FIELD])
                dev = c[DEVICE_FIELD] if DEVICE_FIELD in fields else None
                pieces[name] = (t, a, np.floor(t / step).astype(np.int64), dev)
        if not pace.realtime:  # nobody waits: large blocks (the rows do not depend on cuts)
            for name, (t, a, _, dev) in pieces.items():
                batch.setdefault(name, []).append((t, a, dev))
            if sum(len(p[0]) for parts in batch.values() for p in parts) >= REPLAY_BLOCK_SAMPLES:
                _push_batch(clf, batch, emit)
            continue
        ids = np.unique(np.concatenate([p[2] for p in pieces.values()] or [np.zeros(0, int)]))
        for k in ids.tolist():
            pace(origin + int((k + 1) * step * 1e9))
            for name in (STREAM_IMU, STREAM_MOTORS):
                if name in pieces:
                    t, a, piece, dev = pieces[name]
                    i0, i1 = np.searchsorted(piece, [k, k + 1])
                    if i1 > i0:
                        part = None if dev is None else dev[i0:i1]
                        emit(clf.push_seconds(name, t[i0:i1], a[i0:i1], part))
    if clf is not None:
        _push_batch(clf, batch, emit)
    return clf if clf is not None else make(None)


DEVICE_FIELD = "device_t_ns"  # the IMU blocks' device clock [ns]
# Samples pushed at a time by a replay without --realtime: the extractor computes the windows
# they complete in one vectorised call (~55 s of a 400 Hz IMU + 2 x 100 Hz motors).
REPLAY_BLOCK_SAMPLES = 1 << 15


def _push_batch(
    clf: LiveClassifier,
    batch: dict[str, list[tuple[np.ndarray, np.ndarray, Any]]],
    emit: Callable[[list[Decision]], None],
) -> None:
    for name in (STREAM_IMU, STREAM_MOTORS):
        parts = batch.pop(name, [])
        if parts:
            t = np.concatenate([p[0] for p in parts])
            dev = None if parts[0][2] is None else np.concatenate([p[2] for p in parts])
            emit(clf.push_seconds(name, t, np.concatenate([p[1] for p in parts]), dev))
