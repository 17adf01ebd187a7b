"""Motor-current statistics on a segment (seed 002 eqs. 17-18: current reads the resistance).

Observed signatures (seed 002): asphalt regular small peaks, gravel many high peaks, sand
low peaks and the highest mean, mud flat and high. The statistics below describe exactly
those: level, spread, peak rate and height, shape.

Rate dependence: the means (``current_mean``, left/right, asymmetry, and ``current_rms``,
dominated by the mean) do not depend on the sample rate. The spread and shape statistics
do: ``current_std`` integrates the current's spectrum up to the Nyquist frequency, and the
peak rate and height, crest, skew and kurtosis count samples (a faster stream resolves more
and sharper peaks). Compare them only between runs at similar motor rates.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CURRENT_STATS", "current_stats"]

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


def current_stats(
    current_left: np.ndarray,
    current_right: np.ndarray,
    *,
    fs: float,
    prominence_std: float = 1.0,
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
    from scipy.signal import find_peaks

    il = np.asarray(current_left, dtype=float)
    ir = np.asarray(current_right, dtype=float)
    out = dict.fromkeys(CURRENT_STATS, np.nan)
    if il.size == 0 or il.size != ir.size:
        return out
    i = 0.5 * (il + ir)
    mean = float(i.mean())
    centred = i - mean
    std = float(np.sqrt(np.mean(centred**2)))
    rms = float(np.sqrt(np.mean(i**2)))
    duration = i.size / fs
    out.update(
        current_mean=mean,
        current_std=std,
        current_rms=rms,
        current_left_mean=float(il.mean()),
        current_right_mean=float(ir.mean()),
    )
    out["current_crest"] = float(np.max(np.abs(i)) / rms) if rms > 0 else np.nan
    if std > 0:
        z = centred / std
        out["current_skew"] = float(np.mean(z**3))
        out["current_kurtosis"] = float(np.mean(z**4) - 3.0)
        peaks, _ = find_peaks(i, prominence=prominence_std * std)
        out["current_peak_rate"] = peaks.size / duration
        out["current_peak_height"] = float(centred[peaks].mean()) if peaks.size else np.nan
    else:
        # A constant current has no peaks; its shape statistics are undefined.
        out["current_peak_rate"] = 0.0
    denom = abs(out["current_left_mean"]) + abs(out["current_right_mean"])
    if denom > 0:
        out["current_asym"] = (out["current_left_mean"] - out["current_right_mean"]) / denom
    return out
