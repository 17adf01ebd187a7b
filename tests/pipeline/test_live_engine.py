"""The one acquisition engine: a recording's raw streams through it (RecordingDriver
sources) feed every item in order, count drops, and give the live loop's decisions."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import test_live  # the module's campaign and model fixtures

W, H, SPEED = test_live.W, test_live.H, test_live.SPEED
training_table, model_path, model = test_live.training_table, test_live.model_path, test_live.model


@pytest.fixture(scope="module")
def recording(vehicle, tmp_path_factory):
    from tracksense.pipeline.simulate.run import simulate_recording

    path = tmp_path_factory.mktemp("engine") / "run.mcap"
    return simulate_recording(vehicle, [("gravel", 12.0), ("mud", 12.0)], 24.0, path, seed=4)


class _Collect:
    def __init__(self) -> None:
        self.items: list = []
        self.passes = 0
        self.stopped = False

    def on_items(self, items) -> None:
        self.items.extend(items)

    def on_pass(self) -> None:
        self.passes += 1

    def on_stop(self) -> None:
        self.stopped = True


def _run(sources, listener):
    import time

    from tracksense.drivers.engine import AcquisitionEngine

    engine = AcquisitionEngine(sources, listener, name="t", feed_name="feed", idle_s=0.005)
    engine.open()
    engine.start()
    while not all(s.driver.done for s in sources):
        time.sleep(0.01)
    engine.stop()
    return engine


def test_engine_feeds_every_item_of_each_source_in_order(recording):
    from tracksense.drivers.engine import Source
    from tracksense.drivers.recording.reader import read_raw_can, read_raw_serial
    from tracksense.drivers.recording_source import RecordingDriver
    from tracksense.drivers.samples import CanFrame

    sources = [Source(s, RecordingDriver(recording, s)) for s in ("can", "imu")]
    out = _Collect()
    engine = _run(sources, out)
    assert out.stopped and engine.error is None and not any(t.is_alive() for t in engine.threads)
    frames = [i for i in out.items if isinstance(i, CanFrame)]
    chunks = [i for i in out.items if not isinstance(i, CanFrame)]
    # every item, each source in its own order (read back with the recording's own reader)
    assert [f.t_ns for f in frames] == read_raw_can(recording).t_ns.tolist()
    assert [c.t_ns for c in chunks] == read_raw_serial(recording).t_ns.tolist()
    assert sum(s.items for s in sources) == len(out.items) and all(s.drops == 0 for s in sources)


def test_engine_counts_what_a_full_queue_drops(recording):
    from tracksense.drivers.engine import Source
    from tracksense.drivers.recording_source import RecordingDriver

    class Stalled(_Collect):  # a listener that falls behind: the queues fill
        def on_items(self, items) -> None:
            import time

            time.sleep(0.05)
            super().on_items(items)

    sources = [Source(s, RecordingDriver(recording, s), queue_size=64) for s in ("can", "imu")]
    out = Stalled()
    _run(sources, out)
    drops = sum(s.drops for s in sources)
    assert drops > 0 and sum(s.items for s in sources) == len(out.items)


def test_replay_through_the_engine_equals_live(vehicle, model, tmp_path):
    """The live loop records its raw streams; the same engine over that recording, with the
    live loop's decode + classify as its listener, gives the live windows and decisions."""
    from tracksense.drivers.logger import open_recording
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_runner import replay_through_engine

    out = tmp_path / "live.mcap"
    clf, sim, runner = test_live._live(
        vehicle,
        model,
        [("asphalt", 12.0), ("sand", 12.0)],
        writer=open_recording(str(out), vehicle),
    )
    try:
        runner.start()
        sim.start()
        sim.wait(runner, timeout_s=60)
        runner.stop()
    finally:
        sim.close()
    live = [d for d in runner.decisions if np.isfinite(d.t_end)]
    assert len(live) >= 8

    replay_clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    replayed = replay_through_engine(str(out), replay_clf)
    assert replay_clf.t0_ns == clf.t0_ns
    assert [(d.t_start, d.t_end, d.valid) for d in replayed] == [
        (d.t_start, d.t_end, d.valid) for d in live
    ]
    for a, b in zip(replayed, live, strict=True):
        assert a.raw_label == b.raw_label
        assert a.raw_probabilities == pytest.approx(b.raw_probabilities, rel=1e-12, abs=1e-15)
