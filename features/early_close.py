"""When the last sample of a stream before a window end already completes the window.

Windows are half-open, ``[start, end)``. Once a stream's last sample ``t`` is in, the window
is complete for that stream if its next sample cannot be stamped before ``end``: if that
sample comes at least ``g`` after ``t`` and ``t + g >= end``. ``g`` is a lower bound on the
stream's next interval, taken from what the stream has shown (:class:`SpacingBound`):

- its smallest sample interval so far (a sensor's clock does not run faster than it ever
  has; jitter narrower than anything seen is what a late sample needs);
- for a stream whose host times are its own clock's times slewed onto the host
  (:class:`~tracksense.drivers.logger.StreamLogger` aligns IMU samples by their device time
  and takes a latency drop in at up to ``1 / SLEW_DIVISOR`` of each device step), its
  smallest interval on that clock less that slew: a drop may come with the very next read,
  whatever the intervals so far showed.

On a sample grid that shares the window ends (hop a multiple of the period), the sample one
period before the end then closes the window instead of the one at the end, one period
earlier. A sample that still comes before a closed window's end (a spacing below the bound)
is not lost: the extractor counts it in ``late`` and keeps it for the later windows.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LEAD_TOLERANCE", "SpacingBound"]

# Relative slack of the bound, for the rounding of times in seconds: an interval equal to
# the smallest one, in float seconds, may come out a few ulps short of the end it reaches.
# Far below 1 ns at any sensor rate (the times are whole ns).
LEAD_TOLERANCE = 1e-9


class SpacingBound:
    """The smallest interval a stream's next sample can come at, from its samples so far.

    Parameters
    ----------
    slew : float
        Largest share of a clock interval by which the stream's host times may shorten it
        (0: host times are the sensor's own).
    """

    def __init__(self, slew: float = 0.0) -> None:
        self.slew = float(slew)
        self.min_dt = math.inf  # smallest interval of the host times [s]
        self.min_clock_dt = math.inf  # smallest interval of the sensor's clock [s]
        self._prev = math.nan  # last host time kept
        self._prev_clock = math.nan  # last clock time kept (NaN: none)

    def add(self, t: np.ndarray, dt: np.ndarray, clock: np.ndarray | None = None) -> None:
        """Samples kept, in order: host times ``t`` [s] with their intervals ``dt``
        (``diff(t)``), and the same samples on the sensor's clock [s] (NaN: none)."""
        low = float(dt.min()) if dt.size else math.inf
        if not math.isnan(self._prev):  # the interval from the last sample kept
            low = min(low, float(t[0]) - self._prev)
        self.min_dt = min(self.min_dt, low)
        self._prev = float(t[-1])
        if clock is None:
            self._prev_clock = math.nan
            return
        c = np.concatenate(([self._prev_clock], clock))
        d = np.diff(c)
        d = d[np.isfinite(d)]  # intervals between samples that both have a clock time
        if d.size:
            self.min_clock_dt = min(self.min_clock_dt, float(d.min()))
        self._prev_clock = float(clock[-1])

    def reach_s(self, last: float) -> float:
        """The earliest time [s] the next sample can carry after the last one at ``last``,
        as the float the stream will give it: on whole ns (the live loop's times are
        ``ns / 1e9``), so that a window whose float end is not above it cannot hold it
        (``last`` itself with no bound)."""
        g = self.min_dt
        if self.slew > 0 and math.isfinite(self.min_clock_dt):
            g = min(g, (1.0 - self.slew) * self.min_clock_dt)
        if not (g < math.inf and g > 0):
            return last
        g_ns = math.floor(g * 1e9 + 0.05)  # whole-ns intervals, float noise << 0.05 ns
        return (round(last * 1e9) + g_ns) / 1e9

    def lead_s(self) -> float:
        """How far before a window end [s] the last sample completes it: the bound on the
        next interval (with the rounding slack :data:`LEAD_TOLERANCE`); 0 before two
        samples, or with a zero bound (repeated times)."""
        g = self.min_dt
        if self.slew > 0 and math.isfinite(self.min_clock_dt):
            g = min(g, (1.0 - self.slew) * self.min_clock_dt)
        if not (g < math.inf and g > 0):
            return 0.0
        return g * (1.0 + LEAD_TOLERANCE)
