"""The live runner's hand-over: a block that may close a window, queued behind blocks the
classifier thread has not taken yet, is pushed after them on the thread it came on (no
wait for the classifier thread to wake), in order: rows and decisions as pushed directly.
Behind a backlog (more than TAKE_QUEUED_MAX blocks) it is queued: the reader goes back to
its device."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from campaign_tables import campaign_table

W, H = 4.0, 2.0
BLOCK_S = 0.5  # a few feed passes' worth of samples: up to ~8 blocks between window ends


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    """A small gbm on a short simulated campaign at the test's windowing."""
    from threadpoolctl import threadpool_limits

    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.features.table import FEATURE_COLUMNS

    table = campaign_table(
        tmp_path_factory.mktemp("campaign"),
        runs_per_terrain=2, duration_s=24, seed=5, window_s=W, hop_s=H,
    )  # fmt: skip
    cols = [c for c in FEATURE_COLUMNS if np.isfinite(table[c].to_numpy(float)).any()]
    with threadpool_limits(1):
        return GradientBoostingReference(features=cols, max_iter=10).fit(table, table["label"])


def _blocks(vehicle, tmp_path):
    """A simulated recording as the runner's blocks: (stream, host ns, data, device ns), in
    data-time order, each stream cut every BLOCK_S."""
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.live_core import STREAM_IMU, STREAM_MOTORS
    from tracksense.pipeline.simulate.run import simulate_recording

    path = simulate_recording(
        vehicle, [("gravel", 8.0), ("mud", 8.0)], 16.0, tmp_path / "r.mcap", seed=7
    )
    rec = read_recording(path)
    imu = ["ax", "ay", "az", "gx", "gy", "gz"]
    mot = ["current_left", "current_right", "speed_left", "speed_right"]
    out = []
    for a in np.arange(0.0, rec.duration_s + BLOCK_S, BLOCK_S):
        for stream, df, cols in ((STREAM_IMU, rec.imu, imu), (STREAM_MOTORS, rec.motors, mot)):
            part = df[(df.t >= a) & (df.t < a + BLOCK_S)]
            if len(part):
                t_ns = rec.start_ns + np.round(part.t.to_numpy() * 1e9).astype(np.int64)
                dev = part["device_t_ns"].to_numpy() if stream == STREAM_IMU else None
                out.append((stream, t_ns, part[cols].to_numpy(), dev))
    return out


def _key(ds):
    return [(d.t, d.label, d.reason, d.probabilities, d.raw_probabilities) for d in ds]


@pytest.mark.parametrize("backlog", [False, True])
def test_a_due_block_pushes_the_blocks_queued_before_it_in_order(
    model, vehicle, tmp_path, monkeypatch, backlog
):
    from tracksense.drivers.can_driver import CanDriver
    from tracksense.drivers.serial_imu import XsensImuDriver
    from tracksense.pipeline import live_runner
    from tracksense.pipeline.live_core import STREAM_IMU, STREAM_MOTORS, LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    if backlog:  # every block queued counts as a backlog
        monkeypatch.setattr(live_runner, "TAKE_QUEUED_MAX", 0)

    blocks = _blocks(vehicle, tmp_path)
    ref = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    expected = [d for b in blocks for d in ref.push_block(*b)] + ref.finish()

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    # not started: no classifier thread takes the inbox (as one that has not woken yet)
    runner = LiveRunner(
        clf, vehicle, CanDriver("virtual", "handover-test"), XsensImuDriver("/dev/ttyHAND"),
        send_status=False, warm_windows=False, freeze_gc=False,
    )  # fmt: skip
    first = [d for b in blocks[:8] for d in clf.push_block(*b)]  # the origin and the rates
    for stream in (STREAM_IMU, STREAM_MOTORS):  # as the classifier thread leaves them
        runner.blocks.due_ns[stream] = clf.due_ns(stream)
    due_pushes = took_queued = 0
    for b in blocks[8:]:
        stream, t_ns = b[0], b[1]
        due = int(t_ns[-1]) >= runner.blocks.due_ns[stream]
        before = len(runner.inbox)
        runner.blocks.sink(*b)
        if due and not (backlog and before):  # pushed here, with every block queued before
            assert not runner.inbox
            due_pushes += 1
            took_queued += before > 0
        else:  # queued for the classifier thread, after the others
            assert len(runner.inbox) == before + 1 and runner.inbox[-1][1] is t_ns
    assert runner.drops["blocks"] == 0
    live = list(runner.decisions)  # decided on this thread, the classifier thread asleep
    if backlog:
        assert took_queued == 0 and len(runner.inbox) == len(blocks) - 8 - due_pushes
    else:
        assert due_pushes >= 5 and took_queued >= 5 and sum(d.valid for d in live) >= 2
    rest = [d for item in list(runner.inbox) for d in clf.push_block(*item)] + clf.finish()
    assert _key(first + live + rest) == _key(expected)
    assert clf.late_samples == 0 and clf.counts["held_drops"] == 0
