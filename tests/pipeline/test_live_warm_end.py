"""Review 3 finding 8: once a simulated schedule's data clock has stopped (``end_ns``), a
window due beyond it can only close at ``finish()``: the classifier thread's warm-up wait
for it is ``inf`` (it waits on its inbox with the normal tick), not a small constant that
never shrinks (a near-busy loop)."""

from __future__ import annotations

import math
from types import SimpleNamespace

from tracksense.drivers.engine import DataClock
from tracksense.pipeline.live_runner import LiveRunner


def _runner(due_ns: int, end_ns: int | None, speed: float = 100.0) -> SimpleNamespace:
    clock = DataClock(speed)
    clock.end_ns = end_ns
    return SimpleNamespace(
        warmer=object(),
        blocks=SimpleNamespace(due_ns={"imu": due_ns, "motors": due_ns}),
        _warmed_ns=-1,
        clock=clock,
        _warm_before_s=lambda: 0.012,
    )


def test_a_window_due_after_the_data_clock_stops_is_not_waited_for():
    end_ns = 10**18  # before the host clock's data time: the clock has stopped there
    # due a little more than the warm lead (0.012 s wall at 100x = 1.2 s data) past the end
    stub = _runner(end_ns + 1_300_000_000, end_ns)
    assert LiveRunner._warm_in_s(stub) == math.inf


def test_a_window_due_before_the_end_keeps_its_warm_time():
    stub = _runner(2**62, None)  # no end known (the vehicle): a finite wait
    wait = LiveRunner._warm_in_s(stub)
    assert math.isfinite(wait) and wait > 0
    end = _runner(2**62, 2**62)  # due exactly at the end: still closed by the data
    assert math.isfinite(LiveRunner._warm_in_s(end))
