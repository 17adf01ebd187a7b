"""Replay through the live loop's decode + classify: a recording's raw streams through the
acquisition engine into :class:`ClassifyListener` (the feed thread's StreamLogger ->
SampleBlocks -> LiveClassifier), as the live runner's drivers go, without its threads'
wall-clock checks."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from tracksense.drivers.base import Driver
from tracksense.drivers.engine import AcquisitionEngine, Source
from tracksense.drivers.logger import StreamLogger
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.pipeline.decision import Decision
from tracksense.pipeline.live_core import LiveClassifier
from tracksense.pipeline.sample_blocks import SampleBlocks

__all__ = ["ClassifyListener", "RunDriver", "replay_through_engine"]


class ClassifyListener:
    """The live loop's decode + classify as a plain engine listener, on the feed thread: raw
    items -> StreamLogger -> SampleBlocks -> LiveClassifier -> ``on_decision``. What replay
    runs over a recording-backed source (no wall-clock stale checks: a recording has no
    silence to watch)."""

    def __init__(self, classifier: LiveClassifier, on_decision: Callable[[Decision], None]) -> None:
        self.classifier = classifier
        self.on_decision = on_decision
        self.blocks = SampleBlocks(self._push, max_age_s=0.0)
        self.logger = StreamLogger(
            None, classifier.config, on_motor=self.blocks.on_motor, on_imu=self.blocks.on_imu
        )

    def _push(
        self, stream: str, t_ns: np.ndarray, data: np.ndarray, device_ns: np.ndarray | None
    ) -> None:
        for d in self.classifier.push_block(stream, t_ns, data, device_ns):
            self.on_decision(d)

    def on_items(self, items: Iterable[CanFrame | SerialChunk]) -> None:
        for item in items:
            if isinstance(item, CanFrame):
                self.logger.on_can_frame(item)
            else:
                self.logger.on_serial_chunk(item)

    def on_pass(self) -> None:
        self.blocks.flush()

    def on_stop(self) -> None:
        self.logger.close()
        self.blocks.flush()
        for d in self.classifier.finish():
            self.on_decision(d)


class RunDriver(Driver[CanFrame | SerialChunk]):
    """One raw stream of the splits of a run, one recording-backed driver after the other
    (on one replay clock), as one driver: the engine sees one continuous run.

    Attributes
    ----------
    done : bool
        Every split's items have been handed over.
    parts : list of RecordingDriver
        One per split, in order (their ``recording`` read once consumed).
    """

    def __init__(self, paths: Sequence[str], stream: str, **options: Any) -> None:
        from tracksense.drivers.recording_source import RecordingDriver

        super().__init__()
        self.parts = [RecordingDriver(p, stream, **options) for p in paths]
        self.stream = self.parts[0].stream
        self._at = 0

    @property
    def done(self) -> bool:
        return self._at == len(self.parts) - 1 and self.parts[-1].done

    @property
    def recording(self) -> Any:
        return self.parts[self._at].recording

    def _open_internal(self) -> None:
        self.parts[self._at].open()

    def _close_internal(self) -> None:
        self.parts[self._at].close()

    def _recv_internal(self, timeout: float | None) -> list[CanFrame | SerialChunk]:
        part = self.parts[self._at]
        items = part.recv_all(timeout)
        if not items and part.done and self._at < len(self.parts) - 1:
            part.close()  # this split is over: the next one goes on from here
            self._at += 1
            self.parts[self._at].open()
        return items


def replay_through_engine(
    path: str | Sequence[str],
    classifier: LiveClassifier,
    *,
    realtime: bool = False,
    speed: float = 1.0,
    on_decision: Callable[[Decision], None] | None = None,
) -> list[Decision]:
    """A recording's raw streams through the acquisition engine, as the live loop's drivers
    go (:class:`~tracksense.drivers.recording_source.RecordingDriver` sources, paced on one
    clock at ``speed`` when ``realtime``), decoded and classified by
    :class:`ClassifyListener` (``on_decision`` gets each decision on the feed thread); the
    decisions. The recording is refused at the end as ``extract`` would (unfinished, not
    tracksense), a damaged chunk warned about once and skipped. ``path`` may be the splits
    of one run in order (:func:`~tracksense.pipeline.replay.replay_paths`): one
    :class:`RunDriver` a stream, one continuous run."""
    from tracksense.drivers.recording.stream import require_tracksense
    from tracksense.drivers.recording_source import RecordingDriver, ReplayClock

    out: list[Decision] = []

    def emit(d: Decision) -> None:
        out.append(d)
        if on_decision is not None:
            on_decision(d)

    if realtime:  # paced as live is: the first window must not fall behind its pace on
        classifier.warm_up()  # lazy imports and first-call caches (live warms up too)
    clock = ReplayClock(speed)
    paths = [path] if isinstance(path, str) else list(path)
    can: RecordingDriver | RunDriver
    imu: RecordingDriver | RunDriver
    if len(paths) == 1:
        can = RecordingDriver(paths[0], "can", realtime=realtime, clock=clock)
        imu = RecordingDriver(paths[0], "imu", realtime=realtime, clock=clock, on_warning=_quiet)
    else:
        can = RunDriver(paths, "can", realtime=realtime, clock=clock)
        imu = RunDriver(paths, "imu", realtime=realtime, clock=clock, on_warning=_quiet)
    engine = AcquisitionEngine(
        [Source(d.stream, d) for d in (can, imu)],
        ClassifyListener(classifier, emit),
        name="replay",
        feed_name="feed",
        idle_s=0.005,
    )
    engine.open()
    engine.start()
    try:
        while not (can.done and imu.done) and engine.error is None:
            time.sleep(0.01)
    finally:
        engine.stop()
    if engine.error is not None:
        raise engine.error
    for part in can.parts if isinstance(can, RunDriver) else [can]:
        require_tracksense(part.recording, allow_unfinished=False)
    return out


def _quiet(_line: str) -> None:
    """The second driver's warnings: the first already said them."""
