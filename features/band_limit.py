"""Statistics of a window band-limited to ``[0, B]``: the same at any sample rate above 2B.

A statistic over all samples of a noisy signal (its standard deviation, the mean of its
magnitude, its peaks and moments) integrates the signal's spectrum up to the Nyquist
frequency, so a run recorded at half the rate gets another value. Taken on the window
band-limited to a fixed physical band, it depends on the signal only.

A window of ``n`` samples at rate ``fs`` spans ``T = n / fs``. Its cosine series (the
orthonormal DCT-II, :func:`scipy.fft.dct`: the Fourier series of the window and its mirror
image, which has no jump at the window edges, so no ringing) has its term ``k`` at the
frequency ``k / (2 T)``, a frequency of the signal, not of the sampling; the terms up to
``B`` are the window band-limited to ``[0, B]``. By Parseval, ``X_k^2 / n`` is the power of
term ``k`` at any rate, so the band-limited variance is ``sum(X_k^2, 1 <= k <= K) / n``
with ``K = floor(2 B T)`` (:func:`band_variance`; a term within 0.1 % of ``B`` counts as
in the band, so that timing jitter in the measured rate cannot flip ``K``). Statistics over
samples are taken on the band-limited window evaluated on a grid of at least ``2 K + 1``
points (:func:`band_grids`), about ``4 B`` per second whatever the rate: the grid mean of a
product of up to four band-limited factors equals its time average over the window, so
moments up to the fourth are exact (maxima and peaks take a finer grid, see
:func:`band_grids`).

A band at or above a window's Nyquist frequency (``K >= n``) cannot be kept: ``K`` is -1
there and the statistics are NaN.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from functools import lru_cache

import numpy as np

from tracksense.config import BAND_EDGE_TOL

__all__ = [
    "BAND_EDGE_TOL",
    "band_grids",
    "band_reaches_nyquist",
    "band_terms",
    "band_variance",
    "grid_points",
]

# A term within BAND_EDGE_TOL of the band edge is kept (tracksense.config says why; the
# vehicle file's bands are checked against the nominal rate with the same margin).


def band_reaches_nyquist(band_hz: float, fs: float) -> bool:
    """Whether a band ``[0, band_hz]`` cannot be kept at the rate ``fs``, as
    :func:`band_terms` decides it (``K`` -1, statistics NaN): at or above the Nyquist
    frequency ``fs / 2``, or within :data:`BAND_EDGE_TOL` below it (a term that close to
    the edge counts as in the band, and the Nyquist term is not a band-limited one).

    Parameters
    ----------
    band_hz : float
        Upper edge B of the band [Hz].
    fs : float
        Sample rate [Hz]; NaN gives False (the rate unknown).
    """
    return bool(2.0 * band_hz * (1.0 + BAND_EDGE_TOL) >= fs)


def band_terms(
    x: np.ndarray, fs: np.ndarray | float, band_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Cosine-series terms of windows ``x`` band-limited to ``[0, band_hz]``.

    Parameters
    ----------
    x : ndarray
        Windows (..., w, n), uniformly sampled along the last axis.
    fs : ndarray or float
        Sample rate of each window (w,) [Hz].
    band_hz : float
        Upper edge B of the band [Hz].

    Returns
    -------
    terms : ndarray
        (..., w, K_max + 1) orthonormal DCT-II terms 0..K_max (K_max the largest K, at least
        0); :func:`band_variance` and :func:`band_grids` read each window's terms up to its K.
    k : ndarray
        (w,) integer K of each window: its highest kept term; -1 where ``band_hz`` is at or
        above the window's Nyquist frequency (statistics NaN).
    """
    from scipy.fft import dct

    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    fs = np.asarray(fs, dtype=float)
    if fs.ndim == 0:
        fs = np.full(x.shape[-2], fs)
    if fs.size == 1:  # one window (the live loop): the same float operations on a scalar
        kf = (2.0 * band_hz * n) / float(fs[0]) * (1.0 + BAND_EDGE_TOL)
        k_max = math.floor(kf) if kf < n else -1  # NaN fails the test: -1
        k = np.array([k_max], dtype=np.int64)
        k_max = max(k_max, 0)
    else:
        k = np.floor((2.0 * band_hz * n) / fs * (1.0 + BAND_EDGE_TOL))  # NaN gives -1 below
        k = np.where(k < n, k, -1).astype(np.int64)
        k_max = max(int(k.max(initial=0)), 0)
    terms = dct(x, type=2, norm="ortho", axis=-1)[..., : k_max + 1]
    # a constant window has no variation: exactly, not to round-off. Only a window whose
    # first, second and last samples are equal can be constant: the full max == min pass
    # (slower than the transform) is for those few
    maybe = (x[..., 0] == x[..., min(1, n - 1)]) & (x[..., 0] == x[..., -1])
    if maybe.any():
        flat = np.zeros(maybe.shape, dtype=bool)
        flat[maybe] = x[maybe].max(axis=-1) == x[maybe].min(axis=-1)
        if flat.any():
            terms[..., 1:][flat] = 0.0
    return terms, k


def band_variance(terms: np.ndarray, k: np.ndarray, n: int) -> np.ndarray:
    """Variance of the band-limited windows (..., w) [unit^2]; NaN where ``k`` is -1.

    Summed over each window's own K terms (windows of equal K together), so that a window's
    value does not depend on the others of its batch, to the last bit.
    """
    if k.size and (k == k[0]).all() and k[0] >= 0:  # one K (a live window): no gather
        ac = terms[..., 1 : int(k[0]) + 1]
        return np.add.reduce(ac * ac, axis=-1) / n
    var = np.full(terms.shape[:-1], np.nan)
    for kk, rows in _by_k(k):
        # all windows (a live window): a slice, not a gathered copy
        ac = terms[..., 1 : kk + 1] if rows.size == k.size else terms[..., rows, 1 : kk + 1]
        var[..., rows] = np.add.reduce(ac * ac, axis=-1) / n
    return var


def band_grids(
    terms: np.ndarray, k: np.ndarray, n: int, *, oversample: int = 1, exact_length: bool = False
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The band-limited windows on grids of ``M >= oversample (2 K + 1)`` points, windows of
    equal K together (so a window's grid never depends on the others of its batch).

    Yields ``(rows, grid)``: indices into the window axis and (..., len(rows), M) values
    [unit] at ``(m + 1/2) T / M`` (the orthonormal inverse scaled by ``sqrt(M / n)`` keeps
    amplitudes). Windows with ``k`` -1 are left out. Means and moments need no
    oversampling; a maximum does: the grid's phase against a peak is arbitrary, and
    ``oversample = 4`` (``16 B`` points per second) finds a tone at ``B`` within
    ``1 - cos(pi / 16) = 2 %`` of its amplitude.

    ``M`` is :func:`grid_points`: the smallest 5-smooth length from ``oversample (2 K + 1)``
    on (``2 K + 1`` is often prime, e.g. 3203 for 80 Hz over 10 s, and a transform of a
    prime length goes through Bluestein's algorithm, ~8x slower). Any ``M >= 2 K + 1``
    keeps the moments exact: the grid mirrored over ``2 T`` has ``2 M`` equally spaced
    points, and a product of four factors with terms up to ``K / (2 T)`` holds frequencies
    up to ``4 K / (2 T)``, which alias onto its mean only at multiples of ``2 M > 4 K``.
    A finer grid only moves the maxima closer to the continuous window's.
    ``exact_length``: ``M = oversample (2 K + 1)`` itself, for a statistic that is neither a
    moment nor a maximum, whose value a change of grid would move: the mean magnitude
    (``yaw_rate_abs_mean``: the grid mean of ``|f|``, a quadrature of a kinked function, moves
    by up to 1e-3 between 3203 and 3240 points in a straight window) and the peaks of the
    current found with a prominence (their count, hence the peak height and rate, moves by
    1-10 % between grids: a finer grid is not closer for them, only another).
    """
    from scipy.fft import idct

    for kk, rows in _by_k(k):
        m = oversample * (2 * kk + 1) if exact_length else grid_points(kk, oversample)
        # all windows (a live window): a slice, not a gathered copy
        part = terms[..., : kk + 1] if rows.size == k.size else terms[..., rows, : kk + 1]
        sub = part * np.sqrt(m / n)
        yield rows, idct(sub, n=m, type=2, norm="ortho", axis=-1)


@lru_cache(maxsize=64)
def grid_points(k: int, oversample: int = 1) -> int:
    """Points of :func:`band_grids`' grid for the highest term ``k``: the smallest 5-smooth
    number (a fast real transform) at or above ``oversample (2 k + 1)``."""
    from scipy.fft import next_fast_len

    return int(next_fast_len(oversample * (2 * k + 1), real=True))


def _by_k(k: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """``(K, rows)`` of the windows with each K >= 0 (one group when all are equal, as in a
    live window)."""
    if k.size and (k == k[0]).all():
        if k[0] >= 0:
            yield int(k[0]), np.arange(k.size)
        return
    for kk in np.unique(k[k >= 0]).tolist():
        yield kk, np.flatnonzero(k == kk)
