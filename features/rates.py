"""Sample rates are a property of the recording: measured from its own timestamps.

The vehicle file's ``sensors.imu_rate_hz`` / ``sensors.motor_rate_hz`` are *nominal*: what
the hardware is set to. A data set may have been recorded at other rates (the same robot
logged at 50 Hz instead of 100 Hz), so the extractor judges and processes each stream at
the rate its timestamps show:

- the rate of a stream is the median over its first :data:`RATE_INTERVALS` intervals of
  baselines of :data:`RATE_BASELINE` intervals (:func:`measure_rate`: a median, so gaps do
  not move it; over baselines, so the jitter of host times does not either), on the
  sensor's own clock where the recording has one (the IMU's device time: host times of
  serial samples are aligned to the device clock with a slew, see
  :meth:`~tracksense.drivers.logger.StreamLogger`, so a start-up latency drop shortens
  their intervals by up to a quarter for as long as it takes; the device clock does not);
- a window ending before that many intervals have arrived uses the intervals before its
  end, so a window's rate never depends on how the data was cut into blocks (batch, live
  and chunked reads give the same rows) and, once the first intervals are in, costs nothing;
- a measured rate more than :data:`RATE_TOLERANCE` away from the nominal gets one warning
  line per stream (:meth:`StreamRate.warning`), and the stream is processed at its own rate.
"""

from __future__ import annotations

import math

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.errors import FeatureError

__all__ = [
    "RATE_BASELINE",
    "RATE_INTERVALS",
    "RATE_TOLERANCE",
    "StreamRate",
    "check_band_below_nyquist",
    "device_clock_s",
    "measure_rate",
    "median",
]

# Intervals the rate is measured over: the median of 256 intervals is within a fraction of a
# per cent of the clock rate for any jitter a sensor clock has, and still a few microseconds.
RATE_INTERVALS = 256
# Intervals each baseline of the rate's median spans: the jitter of host times divided by it,
# while a gap still spoils only that many of the RATE_INTERVALS baselines.
RATE_BASELINE = 8
# Relative difference from the nominal rate that is worth a warning (a wrong vehicle file,
# or another logging rate), well above clock tolerance and timestamp jitter.
RATE_TOLERANCE = 0.10


def median(x: np.ndarray) -> float:
    """``np.median`` of a finite, non-empty 1-D array (the same value: the middle order
    statistic, or the mean of the two), without its generic per-call machinery (a few
    per live window)."""
    # a sort, not a partition: a clock's intervals take a few distinct values, on which
    # introselect degrades (measured 16-42 us for 4000 IMU intervals, sorted in 3.5-6 us;
    # 14 against 7 us for distinct values)
    h = x.size // 2
    p = np.sort(x)
    if x.size % 2:
        return float(p[h])
    return float((p[h - 1] + p[h]) / 2)


def device_clock_s(device_t_ns: np.ndarray | None) -> np.ndarray | None:
    """A sensor's device times [ns] (negative or NaN: the sample has none) as seconds with
    NaN where there is none; None for None or when no sample has one (the rate is then
    measured on the host times)."""
    if device_t_ns is None:
        return None
    d = np.asarray(device_t_ns, dtype=float)
    ok = d >= 0  # NaN compares False
    if not ok.any():
        return None
    return np.where(ok, d, np.nan) / 1e9


def measure_rate(t: np.ndarray) -> float:
    """Sample rate of a stream from its timestamps: ``m / median(t[i + m] - t[i])`` [Hz],
    ``m`` = :data:`RATE_BASELINE` (fewer samples: the span they cover).

    A median, so that a gap or dropped samples do not move it; over baselines of ``m``
    intervals, not single ones, because host receive times are jittered and bunched: one
    interval's median of sorted jittered times comes out short (an IMU at 400 Hz with
    +-1.25 periods of jitter measured 458-475 Hz), and of a burst of samples read at once
    is ~0. Across ``m`` intervals the jitter of the two ends is divided by ``m``.

    Parameters
    ----------
    t : ndarray
        Sample times [s], increasing (non-finite values are ignored).

    Returns
    -------
    float
        Rate [Hz]; NaN with fewer than two finite samples or a zero median baseline.
    """
    t = np.asarray(t, dtype=float)
    t = t[np.isfinite(t)]
    if t.size < 2:
        return math.nan
    m = min(RATE_BASELINE, t.size - 1)
    dt = median(t[m:] - t[:-m])
    return m / dt if dt > 0 else math.nan


class StreamRate:
    """Measured rate of one stream, learnt from its first :data:`RATE_INTERVALS` intervals.

    Parameters
    ----------
    stream : str
        Stream name for messages (``"imu"``, ``"motors"``).
    nominal_hz : float
        Nominal rate from the vehicle file [Hz].
    key : str
        The vehicle-file key of the nominal rate, for messages.
    """

    def __init__(self, stream: str, nominal_hz: float, key: str) -> None:
        self.stream = stream
        self.nominal_hz = float(nominal_hz)
        self.key = key
        self._t = np.empty(0)
        self._clock = np.empty(0)  # the times the intervals are taken on
        self._frozen = math.nan
        self._t_last = math.inf  # last time of the measurement, once fixed
        self.warned = False

    @property
    def frozen(self) -> bool:
        """True once :data:`RATE_INTERVALS` intervals are in (the rate no longer changes)."""
        return not math.isnan(self._frozen)

    @property
    def hz(self) -> float:
        """The rate measured so far [Hz] (NaN before two samples)."""
        return self._frozen if self.frozen else self._measure(self._t.size)

    def add(self, t: np.ndarray, clock: np.ndarray | None = None) -> bool:
        """Take the times of new samples (increasing, after every earlier one) and,
        optionally, the same samples on the sensor's clock [s] (NaN where a sample has
        none): the intervals are measured there.

        Returns True when this call completed the measurement.
        """
        if self.frozen or t.size == 0:
            return False
        room = RATE_INTERVALS + 1 - self._t.size
        self._t = np.concatenate((self._t, t[:room]))
        # NaN where no clock: which samples have one does not depend on the block cuts
        c = np.full(min(room, t.size), np.nan) if clock is None else clock[:room]
        self._clock = np.concatenate((self._clock, c))
        if self._t.size <= RATE_INTERVALS:
            return False
        self._frozen = self._measure(self._t.size)
        self._t_last = float(self._t[-1])
        return True

    def at(self, ends: np.ndarray) -> np.ndarray:
        """Rate [Hz] for windows ending at ``ends`` [s]: from the intervals before each end.

        NaN where fewer than two samples precede the end.
        """
        ends = np.asarray(ends, dtype=float)
        if self.frozen and ends.size and ends.min() > self._t_last:
            return np.full(ends.shape, self._frozen)  # the live hot path: no search
        k = np.searchsorted(self._t, ends, side="left")
        out = np.full(ends.shape, np.nan)
        if self.frozen:
            late = k > RATE_INTERVALS
            out[late] = self._frozen
        else:
            late = np.zeros(ends.shape, dtype=bool)
        for kk in np.unique(k[~late]):
            if kk >= 2:
                out[(k == kk) & ~late] = self._measure(int(kk))
        return out

    def _measure(self, n: int) -> float:
        """The rate over the first ``n`` samples: on the sensor's clock, else (no clock, or
        one that does not advance: repeated device times) on the host times."""
        hz = measure_rate(self._clock[:n])
        return hz if math.isfinite(hz) else measure_rate(self._t[:n])

    def warning(self, source: str, band_hz: tuple[float, float] | None = None) -> str | None:
        """One line if the measured rate is off the nominal by more than the tolerance.

        ``band_hz`` (the IMU's fundamental band) is mentioned when it reaches above the
        measured Nyquist frequency, where it is searched only below Nyquist.
        """
        hz = self.hz
        if not math.isfinite(hz) or abs(hz - self.nominal_hz) <= RATE_TOLERANCE * self.nominal_hz:
            return None
        line = (
            f"{source or '<stream>'}: {self.stream} stream measured at {hz:.2f} Hz, "
            f"nominal {self.nominal_hz:g} Hz ({self.key}): processed at its measured rate"
        )
        if band_hz is not None and band_hz[1] > 0.5 * hz:
            line += (
                f"; features.fundamental_band_hz = [{band_hz[0]:g}, {band_hz[1]:g}] Hz "
                f"searched below its {0.5 * hz:.3g} Hz Nyquist"
            )
        return line


def check_band_below_nyquist(config: VehicleConfig, imu_hz: float, source: str = "") -> None:
    """Refuse a fundamental search band that lies wholly at or above the IMU's Nyquist.

    A band reaching above Nyquist is searched below it (the warning line of a stream at
    another rate says so); a band with nothing below it would leave the harmonic columns
    NaN in every window.

    Raises
    ------
    FeatureError
        One line naming ``features.fundamental_band_hz``, the band and the rate.
    """
    lo, hi = config.features.fundamental_band_hz
    nyquist = 0.5 * imu_hz
    if math.isfinite(nyquist) and lo >= nyquist:
        raise FeatureError(
            f"{source or '<stream>'}: features.fundamental_band_hz = [{lo:g}, {hi:g}] Hz "
            f"lies above the IMU Nyquist frequency {nyquist:.3g} Hz (IMU measured at "
            f"{imu_hz:.2f} Hz): lower the band or record the IMU faster"
        )
