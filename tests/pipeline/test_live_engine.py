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


@pytest.fixture(scope="module")
def short_recording(vehicle, tmp_path_factory):
    from tracksense.pipeline.simulate.run import simulate_recording

    path = tmp_path_factory.mktemp("paced") / "run.mcap"
    return simulate_recording(vehicle, [("gravel", 6.0), ("mud", 6.0)], 12.0, path, seed=6)


def test_realtime_replay_goes_through_the_engine_and_equals_the_fast_replay(
    model, short_recording, monkeypatch
):
    """``replay --realtime`` (paced, here at 50x) is the engine over RecordingDriver sources;
    its decisions, rows and hooks equal the fast block replay's and offline extract +
    predict."""
    import pandas as pd

    from tracksense.features.labels import LABEL_COLUMNS
    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline import live_runner
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.replay import replay_recording

    calls: list[dict] = []
    through = live_runner.replay_through_engine
    monkeypatch.setattr(
        live_runner,
        "replay_through_engine",
        lambda *a, **k: calls.append(k) or through(*a, **k),
    )

    def run(**options):
        rows, hooked, blocks = [], [], {"imu": 0, "motors": 0}

        def on_block(stream, t_ns, data):
            blocks[stream] += len(t_ns)

        got = replay_recording(
            short_recording, model, window_s=W, hop_s=H, on_decision=hooked.append,
            on_row=rows.append, on_block=on_block, **options,
        )  # fmt: skip
        assert hooked == got
        return got, rows_to_frame(rows), blocks

    paced, paced_rows, paced_blocks = run(realtime=True, speed=50.0)
    assert len(calls) == 1 and calls[0]["realtime"] and calls[0]["speed"] == 50.0
    fast, fast_rows, fast_blocks = run()
    assert len(calls) == 1  # the fast replay keeps the block decoders
    assert paced_blocks == fast_blocks and min(fast_blocks.values()) > 0
    pd.testing.assert_frame_equal(paced_rows, fast_rows)
    assert [(d.t_start, d.t_end, d.valid, d.raw_label) for d in paced] == [
        (d.t_start, d.t_end, d.valid, d.raw_label) for d in fast
    ]
    for a, b in zip(paced, fast, strict=True):
        assert a.raw_probabilities == pytest.approx(b.raw_probabilities, rel=1e-12, abs=1e-15)

    offline = extract_recording(short_recording, window_s=W, hop_s=H)
    valid = offline["valid"].to_numpy(bool)
    assert valid.sum() >= 3 and [d.valid for d in paced] == list(valid)
    cols = [c for c in offline.columns if c not in ("recording", "label", *LABEL_COLUMNS)]
    pd.testing.assert_frame_equal(paced_rows[cols], offline[cols].reset_index(drop=True))
    got = np.array([[d.raw_probabilities[c] for c in model.classes_] for d in paced if d.valid])
    np.testing.assert_allclose(got, model.predict_proba(offline[valid]), rtol=1e-12, atol=1e-15)
    assert [d.raw_label for d in paced if d.valid] == list(model.predict(offline[valid]))


def test_cli_replay_realtime_at_speed_prints_the_fast_replays_lines(
    model_path, short_recording, capsys
):
    from tracksense.pipeline.cli import main

    args = [str(short_recording), "--model", str(model_path), "--window", str(W), "--hop", str(H)]
    assert main(["replay", *args, "--realtime", "--speed", "50"]) == 0
    paced = capsys.readouterr().out.splitlines()
    assert main(["replay", *args]) == 0
    fast = capsys.readouterr().out.splitlines()
    assert len(paced) >= 4 and paced == fast
    assert main(["replay", *args, "--speed", "50"]) == 2  # pacing needs --realtime: a usage error
    assert "--realtime" in capsys.readouterr().err
