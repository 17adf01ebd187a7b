"""Motor-current statistics on a segment (seed 002 eqs. 17-18: current reads the resistance).

Observed signatures (seed 002): asphalt regular small peaks, gravel many high peaks, sand
low peaks and the highest mean, mud flat and high. The statistics below describe exactly
those: level, spread, peak rate and height, shape.

Rate dependence: the means (``current_mean``, left/right, asymmetry, and ``current_rms``,
dominated by the mean) do not depend on the sample rate. Over all samples, the spread and
shape statistics would: ``current_std`` integrates the current's spectrum up to the Nyquist
frequency, and the peak rate and height, crest, skew and kurtosis count samples (a faster
stream resolves more and sharper peaks). With ``band_hz`` (``features.
current_statistics_hz``) they are taken on the current band-limited to ``[0, band_hz]``
(:mod:`.band_limit`), which any stream faster than ``2 band_hz`` measures alike: measured
on simulated runs against their copies at half the motor rate, std within 0.05 % in the
median window (-2.5 % over the samples); tolerances in ``tests/features/test_rates.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "CURRENT_LEVELS",
    "CURRENT_SHAPE",
    "CURRENT_STATS",
    "current_levels",
    "current_shape",
    "current_stats",
    "window_current_stats",
]

# Names of the statistics returned by current_stats, in order.
CURRENT_STATS = (
    "current_mean",
    "current_std",
    "current_rms",
    "current_peak_rate",
    "current_peak_height",
    "current_crest",
    "current_skew",
    "current_kurtosis",
    "current_asym",
    "current_left_mean",
    "current_right_mean",
)
# Grid of the band-limited current (band_limit.band_grids): its maximum and peaks within 2 %
# of the amplitude of a tone at the band's edge.
PEAK_OVERSAMPLE = 4
# The spread and shape statistics, which over all samples would depend on the sample rate.
CURRENT_SHAPE = (
    "current_std",
    "current_peak_rate",
    "current_peak_height",
    "current_crest",
    "current_skew",
    "current_kurtosis",
)

# The level statistics: the rest of CURRENT_STATS, rate-free over the samples.
CURRENT_LEVELS = tuple(k for k in CURRENT_STATS if k not in CURRENT_SHAPE)


def current_stats(
    current_left: np.ndarray,
    current_right: np.ndarray,
    *,
    fs: float,
    prominence_std: float = 1.0,
    band_hz: float | None = None,
) -> dict[str, float]:
    """Statistics of the mean motor current ``I = (I_L + I_R) / 2`` over one segment.

    Parameters
    ----------
    current_left, current_right : ndarray
        Motor currents [A], uniformly sampled (NaN-free; the caller flags NaN windows).
    fs : float
        Sample rate [Hz], for the peak rate.
    prominence_std : float
        Minimum peak prominence as a multiple of the standard deviation of ``I``
        (scale-free, so the same setting works at any current level).
    band_hz : float, optional
        Take the spread and shape statistics on ``I`` band-limited to ``[0, band_hz]``
        (see :func:`window_current_stats`); default: over the samples.

    Returns
    -------
    dict
        ``current_mean`` [A], ``current_std`` [A], ``current_rms`` [A],
        ``current_peak_rate`` [peaks/s] and ``current_peak_height`` [A above the mean]
        (:func:`scipy.signal.find_peaks` with the prominence above; height NaN without peaks),
        ``current_crest`` = max|I| / RMS [-], ``current_skew`` [-], ``current_kurtosis``
        (excess) [-] (both NaN for a constant current), ``current_asym`` =
        ``(mean I_L - mean I_R) / (|mean I_L| + |mean I_R|)`` [-],
        ``current_left_mean``, ``current_right_mean`` [A]. All NaN for an empty segment.
    """
    il = np.asarray(current_left, dtype=float)
    ir = np.asarray(current_right, dtype=float)
    if il.size == 0 or il.size != ir.size:
        return dict.fromkeys(CURRENT_STATS, np.nan)
    cols = window_current_stats(
        il[None], ir[None], np.array([fs], dtype=float), prominence_std=prominence_std,
        band_hz=band_hz,
    )  # fmt: skip
    return {k: float(v[0]) for k, v in cols.items()}


def window_current_stats(
    current_left: np.ndarray,
    current_right: np.ndarray,
    fs: np.ndarray,
    *,
    prominence_std: float = 1.0,
    band_hz: float | None = None,
) -> dict[str, np.ndarray]:
    """:func:`current_stats` of windows of equal length, vectorised over windows.

    ``current_left`` / ``current_right`` are (w, n) [A], ``fs`` (w,) [Hz]; the spread and
    shape statistics are :func:`current_shape`'s. The means and ``current_rms`` are over
    the samples.
    """
    il = np.asarray(current_left, dtype=float)
    ir = np.asarray(current_right, dtype=float)
    i = 0.5 * (il + ir)
    out = current_levels(il, ir, i)
    out.update(current_shape(i, fs, prominence_std=prominence_std, band_hz=band_hz))
    return {k: out[k] for k in CURRENT_STATS}


def current_levels(
    current_left: np.ndarray, current_right: np.ndarray, current: np.ndarray | None = None
) -> dict[str, Any]:
    """The level statistics (:data:`CURRENT_LEVELS`) of windows (..., n) [A] over the
    samples: ``current_mean``, ``current_rms``, ``current_asym``, ``current_left_mean``,
    ``current_right_mean`` (see :func:`current_stats`), without the shape statistics
    (:func:`current_shape`). ``current`` is ``(I_L + I_R) / 2`` when the caller has it.
    """
    il, ir = current_left, current_right
    i = 0.5 * (il + ir) if current is None else current
    lm, rm = _mean(il), _mean(ir)
    denom = np.abs(lm) + np.abs(rm)
    with np.errstate(invalid="ignore", divide="ignore"):
        asym = np.where(denom > 0, (lm - rm) / denom, np.nan)
    return {
        "current_mean": _mean(i),
        "current_rms": np.sqrt(_mean(i**2)),
        "current_asym": asym,
        "current_left_mean": lm,
        "current_right_mean": rm,
    }


def _mean(x: np.ndarray) -> Any:
    """``x.mean(axis=-1)`` to the bit (numpy's sum along the axis over the count), without
    its wrapper (a few per live window)."""
    return np.add.reduce(x, axis=-1) / x.shape[-1]


def current_shape(
    current: np.ndarray,
    fs: np.ndarray,
    *,
    prominence_std: float = 1.0,
    band_hz: float | None = None,
) -> dict[str, np.ndarray]:
    """The spread and shape statistics (:data:`CURRENT_SHAPE`) of windows ``current`` (w, n)
    [A] at rates ``fs`` (w,) [Hz].

    Without ``band_hz``, over the samples. With it, ``current_std`` is the standard
    deviation of the current band-limited to ``[0, band_hz]``
    (:func:`~.band_limit.band_variance`), and the peaks, crest (max / RMS), skew and kurtosis
    are those of the band-limited current on its grid (:func:`~.band_limit.band_grids`:
    at least ``16 band_hz`` points per second at any rate); where ``band_hz`` lies at or above a
    window's Nyquist frequency, all six are NaN. The peak rate is per window duration
    ``n / fs``. A constant current has std 0, no peaks, and NaN skew, kurtosis and height.
    """
    from tracksense.features.band_limit import band_grids, band_terms, band_variance

    i = np.asarray(current, dtype=float)
    fs = np.asarray(fs, dtype=float)
    w, n = i.shape
    mean = _mean(i)
    out = dict(zip(CURRENT_SHAPE, np.full((len(CURRENT_SHAPE), w), np.nan), strict=True))
    if band_hz is None:
        # a constant current has no spread (exactly, not to round-off)
        constant = i.max(axis=-1) == i.min(axis=-1)
        std = np.where(constant, 0.0, np.sqrt(np.mean((i - mean[:, None]) ** 2, axis=-1)))
        grids: Any = [(np.arange(w), i)]
    else:
        terms, k = band_terms(i, fs, band_hz)  # a constant window's terms are exactly 0
        std = np.sqrt(band_variance(terms, k, n))
        # the grid the peak statistics were defined on: peaks found with a prominence
        # move with the grid (1-10 % in peak height and rate between 3212 and 3240 points)
        grids = band_grids(terms, k, n, oversample=PEAK_OVERSAMPLE, exact_length=True)
    out["current_std"] = std
    for rows, grid in grids:
        # a few windows at a time: their grids' temporaries stay in the cache (each row's
        # statistics its own, whatever the rows beside it)
        for a in range(0, rows.size, _SHAPE_ROWS):
            r = rows[a : a + _SHAPE_ROWS]
            _shape(grid[a : a + _SHAPE_ROWS], r, mean[r], std[r], n / fs[r], out, prominence_std)
    return out


# Windows whose shape statistics are taken together (4 grids of 6404 points: ~200 KB each
# temporary)
_SHAPE_ROWS = 4


def _shape(
    grid: np.ndarray,
    rows: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    duration: np.ndarray,
    out: dict[str, np.ndarray],
    prominence_std: float,
) -> None:
    """Crest, skew, kurtosis and peaks of the windows ``rows`` from their values ``grid``
    (rows, points) over ``duration`` [s]; skew, kurtosis and peak height NaN (no peaks)
    for a constant current."""
    from scipy.signal import find_peaks

    m = grid.shape[-1]
    centred = grid - mean[:, None]
    rms = np.sqrt(np.add.reduce(grid * grid, axis=-1) / m)
    spread = std > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        out["current_crest"][rows] = np.where(rms > 0, np.abs(grid).max(axis=-1) / rms, np.nan)
        z = centred / std[:, None]
        z2 = z * z
        skew = np.add.reduce(z2 * z, axis=-1) / m
        kurt = np.add.reduce(z2 * z2, axis=-1) / m - 3.0
    out["current_skew"][rows] = np.where(spread, skew, np.nan)
    out["current_kurtosis"][rows] = np.where(spread, kurt, np.nan)
    out["current_peak_rate"][rows] = 0.0
    for j in np.flatnonzero(spread).tolist():
        peaks, _ = find_peaks(grid[j], prominence=prominence_std * std[j])
        out["current_peak_rate"][rows[j]] = peaks.size / duration[j]
        if peaks.size:
            out["current_peak_height"][rows[j]] = float(centred[j, peaks].mean())
