"""``tracksense live`` and ``replay``: terrain classification on the vehicle, as data arrives.

``live`` reads the CAN bus and the IMU (or, with ``--sim SCHEDULE``, a simulated vehicle
played onto a real python-can virtual bus and a real pty), runs
:class:`~tracksense.pipeline.live_runner.LiveRunner` and prints one JSON line per decision:
``t`` [s], ``t_ns``, ``label`` (``"unknown"`` when degraded), ``probabilities`` (filtered),
``valid``, ``reason`` (``ok``, ``stale_imu``, ``stale_motors``, ``invalid_window``), the
``window`` and the classifier's own ``raw_label`` / ``raw_probabilities``. It also sends the
TerrainStatus CAN frame and, with ``-o``, records raw, decoded and classifier output to MCAP.

``replay`` runs the same loop on a recording: raw frames through the StreamLogger again when
the file has raw streams, else the decoded streams. Its per-window features and decisions
before the temporal filter equal offline ``extract`` + ``predict`` on the same file.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrame
from tracksense.errors import TracksenseError
from tracksense.pipeline.argtypes import (
    MAX_DURATION_S,
    output_file,
    persistence,
    playback_speed,
    positive_duration,
    positive_float,
    positive_int,
    seed,
    window_length,
)
from tracksense.pipeline.live_core import (
    DEFAULT_STALE_PERIODS,
    STREAM_IMU,
    STREAM_MOTORS,
    Decision,
    LiveClassifier,
    SampleBlocks,
)

if TYPE_CHECKING:
    from tracksense.pipeline.live_runner import LiveRunner
    from tracksense.pipeline.simulate.hardware import HardwareStreams

__all__ = [
    "LiveSim",
    "add_live_parsers",
    "load_model_file",
    "parse_schedule",
    "replay_recording",
    "run_live",
    "run_replay",
]

SIM_DRAIN_S = 0.5  # after the simulated run ends, time for the last bytes to arrive


def parse_schedule(text: str) -> list[tuple[str, float]]:
    """``"asphalt:60,gravel:60"`` -> ``[("asphalt", 60.0), ("gravel", 60.0)]``."""
    out: list[tuple[str, float]] = []
    for part in text.split(","):
        name, sep, secs = part.strip().partition(":")
        try:
            seconds = float(secs)
        except ValueError:
            seconds = math.nan
        if not name or not sep or not 0 < seconds <= MAX_DURATION_S:
            raise TracksenseError(
                f"--sim {text!r}: expected TERRAIN:SECONDS[,TERRAIN:SECONDS...] "
                f"(0 < SECONDS <= {MAX_DURATION_S:g})"
            )
        out.append((name, seconds))
    return out


def load_model_file(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """The compiled runtime model (no scikit-learn in the process), else the estimator;
    and the LiveClassifier options the file carries: ``trained_windowing`` (the window
    length / hop it was trained with) and ``gate`` (its out-of-distribution gate)."""
    from tracksense.classifiers.persistence import ModelFile

    model_file = ModelFile.open(path)  # read and validated once
    # answers checked: an edited manifest stops here, not mid-run
    return model_file.live_model(), model_file.live_options()


# -- replay ----------------------------------------------------------------------------
class _Pacer:
    """Sleeps so that data time ``t_ns`` is delivered at its wall time (``--realtime``)."""

    def __init__(self, realtime: bool) -> None:
        self.realtime = realtime
        self._origin: tuple[int, float] | None = None

    def __call__(self, t_ns: int) -> None:
        if not self.realtime:
            return
        if self._origin is None:
            self._origin = (t_ns, time.monotonic())
        delay = self._origin[1] + (t_ns - self._origin[0]) / 1e9 - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def replay_recording(
    path: str | Path,
    model: Any,
    *,
    config: VehicleConfig | None = None,
    window_s: float | None = None,
    hop_s: float | None = None,
    temporal: str = "auto",
    p_stay: float | None = None,
    realtime: bool = False,
    source: str = "auto",
    on_decision: Callable[[Decision], None] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    trained_windowing: dict[str, float] | None = None,
    gate: Any = None,
    on_block: Callable[[str, np.ndarray, np.ndarray], None] | None = None,
) -> list[Decision]:
    """Run the live pipeline on a recording, read chunk by chunk (bounded memory).

    ``source="raw"`` decodes the raw CAN frames and serial reads again through
    :class:`StreamLogger` (the default when the file has both raw streams); ``"decoded"``
    pushes the recorded decoded streams. ``on_row`` receives every window's feature row,
    ``on_block`` every decoded block pushed (``LiveClassifier.block_sink``).
    ``trained_windowing`` and ``gate`` are the model file's window length / hop and
    out-of-distribution gate (see :class:`~tracksense.pipeline.live_core.LiveClassifier`).
    A damaged chunk is skipped with a warning (its windows are invalid), as in ``extract``.
    """
    from tracksense.drivers.recording.reader import open_stream
    from tracksense.drivers.recording.stream import require_tracksense

    probe = open_stream(path, on_warning=lambda _line: None)  # the real pass warns
    has_raw = _has_raw_streams(path, probe)
    if source == "raw" and not has_raw:
        raise TracksenseError(f"{path}: no raw CAN + serial streams to replay")
    use_raw = source == "raw" or (source == "auto" and has_raw)
    # from raw frames the decoded streams are only checked, not converted
    decoded = _decoded_columns().values()
    wanted = {topic: () for topic, _ in decoded} if use_raw else dict(decoded)
    stream = open_stream(path, raw_blocks=use_raw, columns=wanted)
    out: list[Decision] = []

    def emit(decisions: list[Decision]) -> None:
        for d in decisions:
            out.append(d)
            if on_decision is not None:
                on_decision(d)

    def make(t0_ns: int | None) -> LiveClassifier:
        from tracksense.config import load_vehicle_config
        from tracksense.drivers.recording.reader import embedded_vehicle, vehicle_toml_of

        toml = vehicle_toml_of(stream.info.metadata)
        vehicle = config or embedded_vehicle(path, toml) or load_vehicle_config()
        clf = LiveClassifier(
            model,
            vehicle,
            window_s=window_s,
            hop_s=hop_s,
            temporal=temporal,
            p_stay=p_stay,
            t0_ns=t0_ns,
            trained_windowing=trained_windowing,
            gate=gate,
        )
        if on_row is not None:
            clf.row_sink = on_row
        clf.block_sink = on_block  # every decoded block pushed (a live view)
        return clf

    pace = _Pacer(realtime)
    replay = _replay_raw if use_raw else _replay_decoded
    clf = replay(stream, make, emit, pace)
    require_tracksense(stream, allow_unfinished=False)
    emit(clf.finish())
    return out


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
    stream: Any,
    make: Callable[[int | None], LiveClassifier],
    emit: Callable[[list[Decision]], None],
    pace: _Pacer,
) -> LiveClassifier:
    """Raw frames of each chunk through the StreamLogger again.

    Without ``--realtime`` the frames and reads of several chunks at a time go through the
    logger's block decoders (numpy; the samples the frame-by-frame path gives) and the
    decoded blocks to the classifier. With it, or from the first raw stream that runs
    backwards in time, the items are merged in time order and fed one by one
    (:class:`_TimeMerge`).
    """
    from tracksense.drivers.logger import StreamLogger
    from tracksense.drivers.recording import topics

    clf = make(None)
    blocks = SampleBlocks(lambda s, t, d: emit(clf.push_block(s, t, d)))
    logger = StreamLogger(None, clf.config, on_motor=blocks.on_motor, on_imu=blocks.on_imu)
    merge = _TimeMerge(2)
    bulk = _RawBatch(logger, clf, emit) if not pace.realtime else None

    def feed(items: list[Any]) -> None:
        for item in items:
            if pace.realtime:
                pace(item.t_ns)
            if isinstance(item, CanFrame):
                logger.on_can_frame(item)
            else:
                logger.on_serial_chunk(item)

    for chunk in stream:
        can = _joined_can(chunk.raw_blocks.get(topics.TOPIC_CAN_RAW, []))
        serial = _joined_serial(chunk.raw_blocks.get(topics.TOPIC_SERIAL_RAW, []))
        if bulk is not None and bulk.add(can, serial):
            continue
        if bulk is not None:  # a raw stream ran backwards: in time order from here on
            bulk.decode()
            bulk = None
        if can is not None:
            merge.add(0, can.t_ns, can.frames())
        if serial is not None:
            merge.add(1, serial.t_ns, serial.chunks())
        feed(merge.release(chunk.start_ns))
    if bulk is not None:
        bulk.decode()
    feed(merge.release(None))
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
            self.emit(self.clf.push_block(STREAM_IMU, imu.t_ns, data))
        self.parts = ([], [])
        self.items = 0


class _TimeMerge:
    """Items of several time-ordered streams, arriving chunk by chunk, handed on in time
    order (ties: the lower stream first, then arrival, as ``heapq.merge``). An item is
    released once no later chunk can bring an earlier one: every stream has passed it, or
    the next chunks start after it (a block never begins before its chunk's first message).
    """

    def __init__(self, n: int) -> None:
        self._t = np.zeros(0, np.int64)
        self._stream = np.zeros(0, np.int64)
        self._items: list[Any] = []
        self._last: list[int | None] = [None] * n

    def add(self, stream: int, t_ns: np.ndarray, items: list[Any]) -> None:
        if not items:
            return
        self._t = np.concatenate([self._t, np.asarray(t_ns, np.int64)])
        self._stream = np.concatenate([self._stream, np.full(len(items), stream, np.int64)])
        self._items += items
        last = self._last[stream]
        self._last[stream] = int(t_ns[-1]) if last is None else max(last, int(t_ns[-1]))

    def release(self, chunk_start_ns: int | None) -> list[Any]:
        """Items safe to hand on, in order; ``None``: the end, everything."""
        if chunk_start_ns is None:
            bound: float = math.inf
        else:
            passed = [t for t in self._last if t is not None]
            bound = min(passed) if len(passed) == len(self._last) else -math.inf
            bound = max(bound, chunk_start_ns)
        order = np.lexsort((np.arange(len(self._items)), self._stream, self._t))
        t_sorted = self._t[order]
        cut = len(order) if bound == math.inf else int(np.searchsorted(t_sorted, bound))
        out = [self._items[i] for i in order[:cut].tolist()]
        keep = order[cut:]
        self._items = [self._items[i] for i in keep.tolist()]
        self._t, self._stream = t_sorted[cut:], self._stream[keep]
        return out


def _decoded_columns() -> dict[str, tuple[str, tuple[str, ...]]]:
    """Live stream -> (recording topic, protobuf columns in the order pushed)."""
    from tracksense.drivers.recording import topics

    return {
        STREAM_IMU: (topics.TOPIC_IMU, ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")),
        STREAM_MOTORS: (
            topics.TOPIC_MOTORS,
            ("current_left", "current_right", "track_speed_left", "track_speed_right"),
        ),
    }


def _replay_decoded(
    stream: Any,
    make: Callable[[int | None], LiveClassifier],
    emit: Callable[[list[Decision]], None],
    pace: _Pacer,
) -> LiveClassifier:
    """The recorded decoded streams, chunk by chunk; with ``--realtime`` cut in small blocks
    in time order as they would arrive (hop / 50): only the pieces that hold samples exist,
    whatever the time span."""
    from tracksense.drivers.recording.stream import with_origin

    cols = _decoded_columns()
    clf: LiveClassifier | None = None
    batch: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for origin, chunk in with_origin(stream):
        if origin is None:  # no decoded sample yet: nothing to push
            continue
        if clf is None:
            clf = make(origin)
        step = clf.extractor.hop_s / 50
        pieces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for name, (topic, fields) in cols.items():
            if topic in chunk.blocks:
                t_ns, c = chunk.blocks[topic]
                t = (t_ns - origin) / 1e9
                a = np.column_stack([c[f] for f in fields])
                pieces[name] = (t, a, np.floor(t / step).astype(np.int64))
        if not pace.realtime:  # nobody waits: large blocks (the rows do not depend on cuts)
            for name, (t, a, _) in pieces.items():
                batch.setdefault(name, []).append((t, a))
            if sum(len(p[0]) for parts in batch.values() for p in parts) >= REPLAY_BLOCK_SAMPLES:
                _push_batch(clf, batch, emit)
            continue
        ids = np.unique(np.concatenate([p[2] for p in pieces.values()] or [np.zeros(0, int)]))
        for k in ids.tolist():
            pace(origin + int((k + 1) * step * 1e9))
            for name in (STREAM_IMU, STREAM_MOTORS):
                if name in pieces:
                    t, a, piece = pieces[name]
                    i0, i1 = np.searchsorted(piece, [k, k + 1])
                    if i1 > i0:
                        emit(clf.push_seconds(name, t[i0:i1], a[i0:i1]))
    if clf is not None:
        _push_batch(clf, batch, emit)
    return clf if clf is not None else make(None)


# Samples pushed at a time by a replay without --realtime: the extractor computes the windows
# they complete in one vectorised call (~55 s of a 400 Hz IMU + 2 x 100 Hz motors).
REPLAY_BLOCK_SAMPLES = 1 << 15


def _push_batch(
    clf: LiveClassifier,
    batch: dict[str, list[tuple[np.ndarray, np.ndarray]]],
    emit: Callable[[list[Decision]], None],
) -> None:
    for name in (STREAM_IMU, STREAM_MOTORS):
        parts = batch.pop(name, [])
        if parts:
            t = np.concatenate([p[0] for p in parts])
            emit(clf.push_seconds(name, t, np.concatenate([p[1] for p in parts])))


# -- simulated vehicle -----------------------------------------------------------------
def _simulated_streams(
    config: VehicleConfig, schedule: list[tuple[str, float]], seed: int
) -> HardwareStreams:
    """The bus traffic of a simulated run, computed in a child Python process.

    A plain subprocess, not multiprocessing: spawn would re-import the caller's ``__main__``
    and fork would copy the locks of threads the caller may already run.
    """
    import pickle
    import subprocess

    args = pickle.dumps((config, schedule, seed))
    code = "from tracksense.pipeline.live import _simulated_streams_child as f; f()"
    done = subprocess.run([sys.executable, "-c", code], input=args, capture_output=True)
    if done.returncode != 0:
        last = (done.stderr.decode(errors="replace").strip().splitlines() or ["no output"])[-1]
        raise TracksenseError(f"simulated vehicle failed: {last}")
    streams: HardwareStreams = pickle.loads(done.stdout)  # our own child's output
    return streams


def _simulated_streams_child() -> None:
    """Child side of :func:`_simulated_streams`: pickled arguments in, streams out."""
    import pickle

    from tracksense.pipeline.simulate.dynamics import simulate_run
    from tracksense.pipeline.simulate.hardware import hardware_streams

    config, schedule, seed = pickle.loads(sys.stdin.buffer.read())
    run = simulate_run(config, schedule, sum(s for _, s in schedule), seed=seed)
    sys.stdout.buffer.write(pickle.dumps(hardware_streams(config, run, seed=seed)))


class LiveSim:
    """A simulated run through a terrain schedule, behind a python-can virtual bus on its
    own channel and a real pseudo-terminal.

    The vehicle's physics is computed in a child process, as a real vehicle's is outside
    the computer: its work arrays and the simulator's imports (scipy's filters) are not the
    live loop's memory. Only the bus traffic comes back, and the player that sends it (the
    frames, the player thread) stays in this process: a python-can virtual bus cannot cross
    processes.

    Parameters
    ----------
    config : VehicleConfig
    schedule : sequence of (terrain, seconds)
    speed : float
        Playback speed (1 = real time).
    seed : int
        Seed of the simulated run.

    Attributes
    ----------
    channel : str
        The virtual CAN channel (join it with ``can.Bus(interface="virtual", channel=...)``).
    port : str
        The pty slave path the IMU driver opens.
    vehicle : VirtualVehicle
        The player (``imu_enabled`` / ``can_enabled`` switch a stream off and on).
    """

    def __init__(
        self,
        config: VehicleConfig,
        schedule: Sequence[tuple[str, float]],
        *,
        speed: float = 1.0,
        seed: int = 1,
    ) -> None:
        from tracksense.pipeline.simulate.hardware import SimRig

        self.config = config
        self.schedule = [(str(n), float(s)) for n, s in schedule]
        self.rig = SimRig(
            _simulated_streams(config, self.schedule, seed),
            speed=speed,
            hardware_timestamps=True,
            name="live",
        )
        self.streams, self.channel, self.port = self.rig.streams, self.rig.channel, self.rig.port
        self.vehicle = self.rig.vehicle

    def drivers(self) -> tuple[Any, Any]:
        """(CanDriver, XsensImuDriver) on this bus and pty."""
        from tracksense.drivers.can_driver import CanDriver
        from tracksense.drivers.serial_imu import XsensImuDriver
        from tracksense.pipeline.simulate.hardware import SIM_INTERFACE

        return CanDriver(SIM_INTERFACE, self.channel), XsensImuDriver(
            self.port, frame=self.config.imu.frame
        )

    def start(self) -> None:
        self.rig.start()

    @property
    def done(self) -> bool:
        return self.rig.done

    def wait(
        self,
        runner: LiveRunner,
        *,
        timeout_s: float | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        """Until the run has played (plus the drain time), the runner failed, or timeout."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.done and not runner.failed and not (stop is not None and stop.is_set()):
            if deadline is not None and time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(SIM_DRAIN_S)

    def close(self) -> None:
        self.rig.close()


# -- command line ----------------------------------------------------------------------


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="model file (.tsm, from 'tracksense train')")
    p.add_argument("--config", help="vehicle TOML (default: seed-002 / the recording's own)")
    p.add_argument("--window", type=window_length, help="window length [s] (default: config)")
    p.add_argument("--hop", type=window_length, help="window hop [s] (default: config)")
    p.add_argument(
        "--temporal",
        choices=("auto", "hmm", "physics"),
        default="auto",
        help="temporal filter (auto: physics recursion for the physics model)",
    )
    p.add_argument(
        "--p-stay",
        type=persistence,
        default=None,
        help="HMM: probability that the terrain stays the same over one hop "
        "(default: exp(-hop / classification.terrain_dwell_s) of the vehicle config)",
    )


def _foxglove_option(p: argparse.ArgumentParser) -> None:
    from tracksense.pipeline.foxglove_view import foxglove_address

    p.add_argument(
        "--foxglove",
        type=foxglove_address,
        metavar="[HOST:]PORT",
        help="serve decisions, features and decoded streams to Foxglove over its WebSocket "
        "protocol (host 127.0.0.1 unless named; open docs/foxglove-live-layout.json)",
    )


def add_live_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "live",
        help="classify the terrain live on the vehicle (or --sim without hardware)",
        description="Read CAN + IMU, classify every window, print JSON lines, send the "
        "TerrainStatus CAN frame and (with -o) record everything into MCAP.",
    )
    _common(p)
    p.add_argument(
        "-o", "--output", type=output_file, help="record raw, decoded and classifier output"
    )
    p.add_argument("--duration", type=positive_duration, help="seconds to run (default: Ctrl-C)")
    p.add_argument("--sim", metavar="SCHEDULE", help="no hardware: e.g. asphalt:60,gravel:60")
    p.add_argument("--speed", type=playback_speed, default=1.0, help="--sim playback speed")
    p.add_argument("--seed", type=seed, default=1, help="--sim random seed")
    p.add_argument(
        "--stale-periods",
        type=positive_float,
        default=DEFAULT_STALE_PERIODS,
        help="a stream is stale after this many sample periods without data",
    )
    p.add_argument("--can-interface", help="python-can interface (default: config)")
    p.add_argument("--can-channel", help="CAN channel (default: config)")
    p.add_argument("--imu-port", help="IMU serial port (default: config)")
    p.add_argument("--imu-baud", type=positive_int, help="IMU baud rate (default: config)")
    p.add_argument("--no-status-frame", action="store_true", help="do not send TerrainStatus")
    _foxglove_option(p)
    p.set_defaults(func=run_live)

    p = sub.add_parser(
        "replay",
        help="run the live pipeline on a recording (same JSON lines as 'live')",
        description="Replay a recording through the live pipeline: raw frames through the "
        "decoders again when the file has them, else the decoded streams.",
    )
    p.add_argument("file", help="recording (.mcap)")
    _common(p)
    p.add_argument("--realtime", action="store_true", help="pace the data at its own rate")
    p.add_argument(
        "--source",
        choices=("auto", "raw", "decoded"),
        default="auto",
        help="raw: decode the raw CAN/serial streams again; decoded: the recorded decoded "
        "streams; auto: raw when the file has them (default)",
    )
    _foxglove_option(p)
    p.set_defaults(func=run_replay)


def _start_view(address: tuple[str, int], model: Any, config: VehicleConfig) -> Any:
    """A started FoxgloveView for this model and vehicle; its address line on stderr."""
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.foxglove_view import FoxgloveView, serve_line

    view = FoxgloveView(
        *address,
        classes=[str(c) for c in model.classes_],
        feature_names=FEATURE_COLUMNS,
        welch_segment_s=config.features.welch_segment_s,
    ).start()
    print(serve_line(view), file=sys.stderr)
    return view


def _stop_view(view: Any) -> None:
    if view is not None:
        summary = view.stop()
        print(f"foxglove: {sum(summary['published'].values())} messages published, "
              f"{summary['drops']} dropped", file=sys.stderr)  # fmt: skip


def _print(d: Decision) -> None:
    with contextlib.suppress(BrokenPipeError):
        print(d.to_json(), flush=True)


def run_replay(args: argparse.Namespace) -> int:
    from tracksense.config import load_vehicle_config

    if args.foxglove and not args.realtime:
        raise TracksenseError("--foxglove needs --realtime: no browser keeps up with a replay "
                              "at full speed")  # fmt: skip
    config = load_vehicle_config(args.config) if args.config else None
    model, extras = load_model_file(args.model)
    view = None
    hooks: dict[str, Any] = {"on_decision": _print}
    if args.foxglove:
        from tracksense.drivers.recording.reader import (
            embedded_vehicle,
            open_stream,
            vehicle_toml_of,
        )

        info = open_stream(args.file, on_warning=lambda _line: None).info
        embedded = embedded_vehicle(args.file, vehicle_toml_of(info.metadata))
        view = _start_view(args.foxglove, model, config or embedded or load_vehicle_config())
        hooks = {
            "on_decision": lambda d: (_print(d), view.on_decision(d)),
            "on_row": view.on_row,
            "on_block": view.on_block,
        }
    try:
        decisions = replay_recording(
            args.file,
            model,
            config=config,
            window_s=args.window,
            hop_s=args.hop,
            temporal=args.temporal,
            p_stay=args.p_stay,
            realtime=args.realtime,
            source=args.source,
            **hooks,
            **extras,
        )
    finally:
        _stop_view(view)
    valid = sum(d.valid for d in decisions)
    print(f"replay: {len(decisions)} decisions ({valid} valid) from {args.file}", file=sys.stderr)
    return 0


def run_live(args: argparse.Namespace) -> int:
    import signal

    from tracksense.config import load_vehicle_config
    from tracksense.drivers.can_driver import CanDriver
    from tracksense.drivers.logger import open_recording
    from tracksense.drivers.serial_imu import XsensImuDriver
    from tracksense.pipeline.live_runner import LiveRunner

    if args.sim and (args.imu_port or args.can_interface or args.can_channel):
        raise TracksenseError("--sim brings its own bus and port; drop --imu-port/--can-*")
    schedule = parse_schedule(args.sim) if args.sim else None
    config = load_vehicle_config(args.config)
    if schedule:  # the simulated vehicle computes the whole schedule up front
        from tracksense.pipeline.simulate.run import check_simulation_budget

        seconds = sum(s for _, s in schedule)
        check_simulation_budget(config, seconds, runs=1, workers=1, out=args.output or ".")
    model, extras = load_model_file(args.model)
    speed = args.speed if schedule else 1.0
    clf = LiveClassifier(
        model,
        config,
        window_s=args.window,
        hop_s=args.hop,
        temporal=args.temporal,
        p_stay=args.p_stay,
        stale_periods=args.stale_periods,
        speed=speed,
        **extras,
    )
    writer = None
    if args.output:
        meta = {"source": "live --sim" if schedule else "live", "model": Path(args.model).name}
        if args.sim:
            meta["terrain_schedule"] = args.sim
        writer = open_recording(args.output, config, metadata=meta)
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    sim = LiveSim(config, schedule, speed=speed, seed=args.seed) if schedule else None
    view = None
    sinks: list[Callable[[Decision], None]] = [_print]
    try:
        if args.foxglove:
            try:
                view = _start_view(args.foxglove, model, config)
            except BaseException:
                if writer is not None:
                    writer.close()  # a finished (empty) file, not a broken one
                raise
            sinks.append(view.attach(clf))
        if sim is not None:
            can_driver, imu_driver = sim.drivers()
        else:
            can_driver = CanDriver.from_config(config, args.can_interface, args.can_channel)
            imu_driver = XsensImuDriver.from_config(config, args.imu_port, args.imu_baud)
        runner = LiveRunner(
            clf,
            config,
            can_driver,
            imu_driver,
            writer=writer,
            sinks=sinks,
            speed=speed,
            send_status=not args.no_status_frame,
            model_name=Path(args.model).name,
        )
        try:
            runner.start()
        except BaseException:
            if writer is not None:
                writer.close()  # a finished (empty) file, not a broken one
            raise
        if sim is not None:
            sim.start()
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.wait(0.05):
            if runner.failed or (deadline is not None and time.monotonic() >= deadline):
                break
            if sim is not None and sim.done:
                time.sleep(SIM_DRAIN_S)
                break
        summary = runner.stop()
    finally:
        if sim is not None:
            sim.close()
        _stop_view(view)
        for s, handler in old.items():
            signal.signal(s, handler)
    print(
        f"live: {summary['windows']} windows, {summary['classified']} classified, "
        f"{summary['invalid']} invalid, {summary['out_of_distribution']} out of distribution, "
        f"{summary['stale']} stale reports; drops {summary['drops']}",
        file=sys.stderr,
    )
    return 0
