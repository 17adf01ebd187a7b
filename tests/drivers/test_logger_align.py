"""The IMU's host-clock alignment (StreamLogger): a drop of the transport latency floor
never shortens a sample interval below 3/4 of its device step (it used to shorten one by
the drop: a spacing the stream does not have, which let the live extractor close a window
early and a sample come late)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.logger import SLEW_DIVISOR, StreamLogger
from tracksense.drivers.mtdata2 import encode_mtdata2_frames
from tracksense.drivers.samples import SerialBlock, SerialChunk

STEP_NS = 2_500_000  # 400 Hz: SampleTimeFine (100 us ticks) advances by 25


def _reads(latency_ms: list[tuple[int, float]], n: int = 2000, seed: int = 0) -> list:
    """One read per 1-3 frames; host time = device time + the latency in force (from each
    listed frame index on) + up to 0.2 ms of jitter."""
    rng = np.random.default_rng(seed)
    stf = np.arange(n) * 25
    frames = encode_mtdata2_frames(
        np.arange(n), stf, rng.normal(0, 3, (n, 3)), rng.normal(0, 1, (n, 3))
    )
    latency = np.zeros(n)
    for start, ms in latency_ms:
        latency[start:] = ms * 1e6
    cuts = np.unique(np.r_[0, np.cumsum(rng.integers(1, 4, n)), n])
    cuts = cuts[cuts <= n]
    t0 = 1_700_000_000 * 10**9
    out = []
    for a, b in itertools.pairwise(cuts):
        last = b - 1  # a read returns once its last frame is in
        t = t0 + last * STEP_NS + int(latency[last]) + int(rng.integers(0, 200_000))
        out.append(SerialChunk(t, b"".join(frames[a:b])))
    return out


@pytest.mark.parametrize(
    "drops",
    [
        [(0, 9.0), (700, 8.4)],  # a drop below one period: it shortened one interval
        [(0, 9.0), (700, 1.0)],  # a drop of three periods: it was never taken in
        [(0, 5.0), (400, 4.0), (401, 2.9), (1200, 0.5)],
    ],
)
def test_a_latency_floor_drop_keeps_every_interval_near_the_device_step(drops):
    reads = _reads(drops)
    logger = StreamLogger(None, load_vehicle_config())
    samples = [s for r in reads for s in logger.on_serial_chunk(r)]
    t = np.array([s.t_ns for s in samples])
    dev = np.array([s.device_t_ns for s in samples])
    assert len(t) == 2000
    step = np.diff(dev)
    assert (step == STEP_NS).all()
    # no interval shorter than 3/4 of its device step, none longer than it
    assert np.diff(t).min() >= step.min() - step.min() // SLEW_DIVISOR
    assert np.diff(t).max() <= step.max()
    # the offset in force reaches the latency floor (the smallest read delay) and never
    # goes below it: no sample is stamped earlier than the transport allows
    offsets = t - dev
    assert offsets[-1] == logger._imu_offset == offsets.min()


def test_the_block_path_slews_the_floor_as_read_by_read():
    reads = _reads([(0, 9.0), (500, 8.2), (900, 2.0)], seed=1)
    ref, bulk = (StreamLogger(None, load_vehicle_config()) for _ in range(2))
    want = [s.t_ns for r in reads for s in ref.on_serial_chunk(r)]
    cuts = np.unique(np.r_[0, np.random.default_rng(2).choice(len(reads), 9), len(reads)])
    got = [
        bulk.on_serial_block(SerialBlock.from_chunks(reads[a:b]))
        for a, b in itertools.pairwise(cuts)
    ]
    np.testing.assert_array_equal(np.concatenate([g.t_ns for g in got]), want)
    assert (ref._imu_offset, ref._imu_last) == (bulk._imu_offset, bulk._imu_last)
