"""Decoded samples -> small numpy blocks for the live classifier.

The StreamLogger calls back once per decoded sample; the extractor wants arrays. A block goes
out when it is full, when it has waited :data:`BLOCK_AGE_S`, or at once when a sample reaches
the stream's next window end (waiting then would only delay the label).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from tracksense.drivers.samples import ImuSample, MotorSample
from tracksense.pipeline.live_core import NOT_DUE_NS, STREAM_IMU, STREAM_MOTORS

__all__ = ["BLOCK_AGE_S", "BLOCK_SAMPLES", "SampleBlocks"]

BLOCK_SAMPLES = 64  # most samples in one block handed to the extractor
BLOCK_AGE_S = 0.04  # a partial block's longest wait (a sample at a window end goes at once)


class SampleBlocks:
    """Decoded samples -> small numpy blocks, handed to ``sink(stream, t_ns, data)``.

    Use :meth:`on_imu` / :meth:`on_motor` as the StreamLogger callbacks; a block goes out
    when it holds ``max_samples``, at :meth:`flush`, or at once when a sample reaches
    ``due_ns[stream]`` (host ns): that sample may complete a window, and waiting for the
    block to fill or age would only delay its label.
    """

    def __init__(
        self,
        sink: Callable[[str, np.ndarray, np.ndarray, np.ndarray | None], None],
        max_samples: int = BLOCK_SAMPLES,
        max_age_s: float = BLOCK_AGE_S,
    ) -> None:
        self.sink = sink
        self.max_samples = max_samples
        self.max_age_s = max_age_s
        self._since = time.monotonic()
        self._t: dict[str, list[int]] = {STREAM_IMU: [], STREAM_MOTORS: []}
        self._v: dict[str, list[tuple[float, ...]]] = {STREAM_IMU: [], STREAM_MOTORS: []}
        self._device: list[int] = []  # the IMU samples' device times [ns] (-1: none)
        # set by the consumer (LiveClassifier.due_ns), read on the producer's thread
        self.due_ns = {STREAM_IMU: NOT_DUE_NS, STREAM_MOTORS: NOT_DUE_NS}

    def on_imu(self, s: ImuSample) -> None:
        self._device.append(s.device_t_ns)
        self._add(STREAM_IMU, s.t_ns, (*s.acc, *s.gyro))

    def on_motor(self, s: MotorSample) -> None:
        values = (s.current_left, s.current_right, s.track_speed_left, s.track_speed_right)
        self._add(STREAM_MOTORS, s.t_ns, values)

    def _add(self, stream: str, t_ns: int, values: tuple[float, ...]) -> None:
        self._t[stream].append(t_ns)
        self._v[stream].append(values)
        if len(self._t[stream]) >= self.max_samples or t_ns >= self.due_ns[stream]:
            self._emit(stream)

    def _emit(self, stream: str) -> None:
        t, v = self._t[stream], self._v[stream]
        if t:
            self._t[stream], self._v[stream] = [], []
            device = None
            if stream == STREAM_IMU:
                device, self._device = np.array(self._device, dtype=np.int64), []
            sink_t, sink_v = np.array(t, dtype=np.int64), np.array(v, dtype=np.float64)
            self.sink(stream, sink_t, sink_v, device)

    def flush(self, *, force: bool = True) -> None:
        """Hand over the partial blocks; ``force=False`` only once they are ``max_age_s`` old
        (wall time), so the consumer gets fewer, larger blocks at a bounded delay."""
        now = time.monotonic()
        if not force and now - self._since < self.max_age_s:
            return
        self._since = now
        for stream in (STREAM_IMU, STREAM_MOTORS):
            self._emit(stream)
