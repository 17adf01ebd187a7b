"""Spectral features: Welch PSDs, the track-pitch fundamental and its odd harmonics, band powers.

Seed 002 (Galati & Reina 2019) reads the terrain from the vertical-acceleration PSD: the
track pitch excites a fundamental near 10 Hz at 0.75 m/s and its odd harmonics (3rd, 5th,
7th); the PSD level at each harmonic is terrain dependent. Everything here is a pure function
over arrays with a trailing time (or frequency) axis, so that many windows are processed in
one call (a 2-D array with ``axis=-1``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from tracksense.features.welch import welch_psd, welch_psd_windows

__all__ = [
    "EDGE_BIN_FRACTION",
    "NYQUIST_BIN_FRACTION",
    "band_power_db",
    "current_psd_db",
    "find_fundamental",
    "harmonics",
    "harmonics_from_psd",
    "psd_level_db",
    "welch_psd",
    "welch_psd_windows",
]

# PSD values and band powers at or below this level [unit^2/Hz, unit^2] count as zero: they
# are round-off of a constant signal, far below any sensor's noise floor. Peaks and powers
# there are NaN (undefined in dB), not a spurious very low number.
_DB_FLOOR = 1e-30
# A bin this close to a band edge, in bin widths, is taken to lie on it (see band_power_db).
EDGE_BIN_FRACTION = 0.01
# A band whose top edge passes Nyquist by less than half a bin misses no bin that exists:
# its power is complete. A rate measured from quantised timestamps (float seconds since
# 1970: ~0.24 us) sits a few 1e-5 off nominal, so a band ending on the nominal Nyquist
# passes the measured one by a hair.
NYQUIST_BIN_FRACTION = 0.5
_NEIGHBOURS = np.arange(-1, 2)


def _to_db(p: np.ndarray) -> np.ndarray:
    return 10.0 * np.log10(np.asarray(p, dtype=float) + _DB_FLOOR)


def _refine_peak(f: np.ndarray, db: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-bin peak by a parabola through the dB values of the peak bin and its neighbours.

    ``f`` is (n_freq,) or broadcastable to ``db`` (..., n_freq); ``idx`` (...,) integer.
    A parabola in log power is exact for a Gaussian main lobe and close for Hann; it
    removes most of the scalloping loss (up to 1.4 dB for Hann) and the bin quantisation.
    Edge bins and non-maxima stay on their bin.
    """
    n = db.shape[-1]
    # the bin and its neighbours, clipped to the axis, in one gather per array (flat rows:
    # plain fancy indexing, not take_along_axis's index machinery)
    near = np.minimum(np.maximum(idx[..., None] + _NEIGHBOURS, 0), n - 1).reshape(-1, 3)
    rows = np.arange(near.shape[0])[:, None]
    shape = (*idx.shape, n)
    y0, y1, y2 = np.broadcast_to(db, shape).reshape(-1, n)[rows, near].T.reshape(3, *idx.shape)
    fm, fi, fp = np.broadcast_to(f, shape).reshape(-1, n)[rows, near].T.reshape(3, *idx.shape)
    df = fp - fm
    denom = y0 - 2.0 * y1 + y2
    interior = (idx >= 1) & (idx <= n - 2) & (y1 >= y0) & (y1 >= y2) & (denom < 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.where(interior, 0.5 * (y0 - y2) / np.where(interior, denom, -1.0), 0.0)
    delta = np.minimum(np.maximum(delta, -0.5), 0.5)  # np.clip's value, without its overhead
    return fi + delta * 0.5 * df, y1 - 0.25 * (y0 - y2) * delta


def _masked_peak(f: np.ndarray, db: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Refined peak of ``db`` restricted to ``mask`` (same shape); NaN where mask is empty."""
    masked = np.where(mask, db, -np.inf)
    idx = np.argmax(masked, axis=-1)
    f_peak, db_peak = _refine_peak(f, db, idx)
    # empty, or its maximum not finite (the masked-out -inf)
    bad = ~np.isfinite(np.max(masked, axis=-1))
    return np.where(bad, np.nan, f_peak), np.where(bad, np.nan, db_peak)


def find_fundamental(
    f: np.ndarray, Pxx: np.ndarray, *, band: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Fundamental: the highest PSD peak inside ``band``, refined between bins.

    Parameters
    ----------
    f : ndarray
        Frequencies [Hz], shape (n_freq,) or broadcastable to ``Pxx``.
    Pxx : ndarray
        PSD [unit^2/Hz], frequency on the last axis.
    band : (float, float)
        Search band [Hz], inclusive.

    Returns
    -------
    f1 : ndarray
        Fundamental frequency [Hz] (NaN if the band holds no bin or the PSD is NaN).
    db1 : ndarray
        PSD at the refined peak [dB re unit^2/Hz].
    """
    f = np.asarray(f, dtype=float)
    Pxx = np.asarray(Pxx, dtype=float)
    return _fundamental(f, Pxx, _to_db(Pxx), band)


def _fundamental(
    f: np.ndarray, Pxx: np.ndarray, db: np.ndarray, band: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`find_fundamental` on the PSD's dB values ``db`` (computed once by callers)."""
    # A zero PSD (constant signal) has no peak: NaN rather than a spurious floor value.
    mask = (f >= band[0]) & (f <= band[1]) & np.isfinite(db) & (Pxx > _DB_FLOOR)
    return _masked_peak(f, db, mask)


def harmonics_from_psd(
    f: np.ndarray,
    Pxx: np.ndarray,
    *,
    fs: np.ndarray | float,
    band: tuple[float, float],
    orders: Sequence[int] = (1, 3, 5, 7),
    tolerance_hz: float | None = None,
    base_hz: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Frequency and PSD level of each harmonic ``k * f1`` of the fundamental found in ``band``.

    With ``base_hz`` (the known excitation, e.g. track speed / track pitch), harmonics of
    order k > 1 are searched near ``k * base_hz`` instead, where it is finite: the in-band
    peak of order 1 may be a body resonance rather than the excitation (seed 002 Table 4:
    mud's first peak at 7.3 Hz, its 3rd, 5th, 7th at 30, 50, 70 Hz).

    The peak of harmonic k is searched within ``k * f1 +/- tol`` (``tol`` default: the larger
    of two frequency bins and 2 % of ``k * f1``), only strictly below Nyquist, and refined
    between bins. Order 1 is the fundamental itself (:func:`find_fundamental`, searched in
    ``band`` only). A harmonic whose nominal frequency ``k * f1`` is at or above Nyquist is NaN.

    Parameters
    ----------
    f : ndarray
        Frequencies [Hz], (n_freq,) or broadcastable to ``Pxx``.
    Pxx : ndarray
        PSD [unit^2/Hz], frequency on the last axis, shape (..., n_freq).
    fs : float or ndarray
        Sample rate(s) [Hz], broadcastable to ``Pxx.shape[:-1]``.
    band : (float, float)
        Band of the fundamental [Hz].
    orders : sequence of int
        Harmonic orders; order 1 is the fundamental itself.
    tolerance_hz : float, optional
        Half-width of each harmonic search [Hz].
    base_hz : float or ndarray, optional
        Excitation frequency [Hz] for the orders k > 1, broadcastable to ``Pxx.shape[:-1]``;
        NaN falls back to the fundamental.

    Returns
    -------
    freqs, dbs : ndarray
        Shape (..., len(orders)): frequency [Hz] and PSD [dB re unit^2/Hz] of each harmonic.
    """
    f = np.asarray(f, dtype=float)
    Pxx = np.asarray(Pxx, dtype=float)
    db = _to_db(Pxx)
    if Pxx.size == Pxx.shape[-1] and f.size == Pxx.size and len(orders):
        # one spectrum (the live loop): per order on the row, the same float operations
        lead = Pxx.shape[:-1]
        base1 = np.nan if base_hz is None else float(np.asarray(base_hz, dtype=float).flat[0])
        got = _harmonics_row(
            f.ravel(), Pxx.ravel(), db.ravel(), 0.5 * float(np.asarray(fs).flat[0]), band,
            orders, base1, tolerance_hz,
        )  # fmt: skip
        return tuple(np.array(v, dtype=float).reshape(*lead, len(orders)) for v in got)  # type: ignore[return-value]
    fb = np.broadcast_to(f, db.shape)
    nyq = 0.5 * np.broadcast_to(np.asarray(fs, dtype=float), db.shape[:-1])
    f1, db1 = _fundamental(f, Pxx, db, band)
    bin_hz = np.abs(fb[..., 1] - fb[..., 0]) if db.shape[-1] > 1 else np.zeros(db.shape[:-1])
    freqs = np.full((*db.shape[:-1], len(orders)), np.nan)
    dbs = np.full_like(freqs, np.nan)
    base = f1 if base_hz is None else np.where(np.isfinite(base_hz), base_hz, f1)
    if 1 in orders:
        # The first harmonic is the fundamental itself, peak searched in ``band`` only.
        j = list(orders).index(1)
        below = f1 < nyq
        freqs[..., j] = np.where(below, f1, np.nan)
        dbs[..., j] = np.where(below, db1, np.nan)
    higher = [j for j, k in enumerate(orders) if k != 1]
    if not higher:
        return freqs, dbs
    # every higher order at once, (..., order, freq): the same peaks as order by order
    k = np.array([orders[j] for j in higher], dtype=float)
    target = k * base[..., None]
    tol = (
        np.maximum(2.0 * bin_hz[..., None], 0.02 * target)
        if tolerance_hz is None
        else np.full_like(target, tolerance_hz)
    )
    with np.errstate(invalid="ignore"):
        ok = ((fb < nyq[..., None]) & np.isfinite(db) & (Pxx > _DB_FLOOR))[..., None, :]
        mask = (np.abs(fb[..., None, :] - target[..., None]) <= tol[..., None]) & ok
        fk, dk = _masked_peak(f[..., None, :], db[..., None, :], mask)
        below = target < nyq[..., None]
    freqs[..., higher] = np.where(below, fk, np.nan)
    dbs[..., higher] = np.where(below, dk, np.nan)
    return freqs, dbs


def _harmonics_row(
    f: np.ndarray,
    Pxx: np.ndarray,
    db: np.ndarray,
    nyq: float,
    band: tuple[float, float],
    orders: Sequence[int],
    base_hz: float,
    tolerance_hz: float | None,
) -> tuple[list[float], list[float]]:
    """:func:`harmonics_from_psd` of one spectrum (1-D ``f``, ``Pxx``, ``db``): the peaks
    found and refined as the vectorised path finds them (its masks, first maximum, and
    :func:`_refine_peak`'s operations in the same order, on floats), without its broadcasts
    over (window, order, frequency)."""
    n = db.size
    usable = np.isfinite(db) & (Pxx > _DB_FLOOR)
    fl, dl = f.item, db.item  # the few values read, as Python floats

    def peak(mask: np.ndarray) -> tuple[float, float]:
        masked = np.where(mask, db, -np.inf)
        i = int(np.argmax(masked))
        if not math.isfinite(float(masked[i])):
            return math.nan, math.nan
        a, c = max(i - 1, 0), min(i + 1, n - 1)
        y0, y1, y2 = dl(a), dl(i), dl(c)
        denom = y0 - 2.0 * y1 + y2
        delta = 0.0
        if 1 <= i <= n - 2 and y1 >= y0 and y1 >= y2 and denom < 0:
            delta = min(max(0.5 * (y0 - y2) / denom, -0.5), 0.5)
        return fl(i) + delta * 0.5 * (fl(c) - fl(a)), y1 - 0.25 * (y0 - y2) * delta

    f1, db1 = peak((f >= band[0]) & (f <= band[1]) & usable)
    bin_hz = abs(fl(1) - fl(0)) if n > 1 else 0.0
    base = base_hz if math.isfinite(base_hz) else f1
    below_nyq = (f < nyq) & usable
    freqs, dbs = [], []
    for k in orders:
        if k == 1:
            hz, level, target = f1, db1, f1
        else:
            target = float(k) * base
            tol = max(2.0 * bin_hz, 0.02 * target) if tolerance_hz is None else tolerance_hz
            if math.isnan(target) or math.isnan(tol):
                hz = level = math.nan
            else:
                hz, level = peak((np.abs(f - target) <= tol) & below_nyq)
        ok = target < nyq
        freqs.append(hz if ok else math.nan)
        dbs.append(level if ok else math.nan)
    return freqs, dbs


def harmonics(
    x: np.ndarray,
    *,
    fs: float,
    band: tuple[float, float],
    orders: Sequence[int] = (1, 3, 5, 7),
    nperseg: int,
    axis: int = -1,
) -> tuple[np.ndarray, np.ndarray]:
    """Odd-harmonic frequencies and PSD levels of a signal (Welch, then harmonics_from_psd).

    Parameters
    ----------
    x : ndarray
        Signal(s), e.g. vertical acceleration [m/s^2], time along ``axis``.
    fs : float
        Sample rate [Hz].
    band : (float, float)
        Band of the fundamental [Hz].
    orders : sequence of int
        Harmonic orders.
    nperseg : int
        Welch segment length [samples].
    axis : int
        Time axis.

    Returns
    -------
    freqs, dbs : ndarray
        (..., len(orders)) frequency [Hz] and PSD [dB re unit^2/Hz]; NaN at or above Nyquist.
    """
    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    f, Pxx = welch_psd(x, fs=fs, nperseg=nperseg, axis=-1)
    return harmonics_from_psd(f, Pxx, fs=fs, band=band, orders=orders)


def band_power_db(
    f: np.ndarray,
    Pxx: np.ndarray,
    *,
    bands: Sequence[tuple[float, float]],
    fs: np.ndarray | float,
) -> np.ndarray:
    """Power in each band, ``10 log10(sum(Pxx[lo <= f < hi]) * df)``.

    A band whose upper edge lies above Nyquist, or that holds no bin, is NaN (a partial band
    would not be comparable between sample rates); so is a band of exactly zero power (a
    constant signal), whose level in dB is undefined. A bin within :data:`EDGE_BIN_FRACTION`
    of a bin width of a band edge counts as on the edge (it belongs to the band above); a
    band ending less than half a bin above Nyquist ends on it (it misses no bin). The bins
    of a window sit at ``k fs / nperseg`` with ``fs`` measured from its timestamps, and the
    last digits of that measurement must not move a bin from one band to the next.

    Rate dependence: the density is per Hz and the power its integral, so a band below the
    Nyquist frequency of two recordings has the same power in both (up to the anti-alias
    roll-off of the slower one near its Nyquist frequency).

    Parameters
    ----------
    f : ndarray
        Frequencies [Hz], (n_freq,) or broadcastable to ``Pxx``; increasing, uniformly
        spaced.
    Pxx : ndarray
        PSD [unit^2/Hz], frequency on the last axis.
    bands : sequence of (lo, hi)
        Band edges [Hz].
    fs : float or ndarray
        Sample rate(s) [Hz], broadcastable to ``Pxx.shape[:-1]``.

    Returns
    -------
    ndarray
        (..., len(bands)) band power [dB re unit^2].
    """
    f = np.asarray(f, dtype=float)
    Pxx = np.asarray(Pxx, dtype=float)
    n = Pxx.shape[-1]
    lead = Pxx.shape[:-1]
    nyq = 0.5 * np.broadcast_to(np.asarray(fs, dtype=float), lead)
    if not len(bands):
        return np.full((*lead, 0), np.nan)
    if f.size == n > 1 and np.size(fs) == 1:
        return _band_power_one_row(f.reshape(-1), Pxx, bands, float(np.asarray(fs).flat[0]))
    # the bins of a band are a run [a, c) of the increasing frequencies: found on f's own
    # shape (one row per window, not per axis), summed as slices of the flat PSD
    df = np.abs(f[..., 1] - f[..., 0]) if n > 1 else np.zeros(f.shape[:-1])
    lo, hi = (np.array(e, dtype=float)[:, None] for e in zip(*bands, strict=True))
    fe = (f + EDGE_BIN_FRACTION * df[..., None])[..., None, :]
    a = np.broadcast_to(np.count_nonzero(fe < lo, axis=-1), (*lead, lo.size))
    c = np.broadcast_to(np.count_nonzero(fe < hi, axis=-1), (*lead, lo.size))
    rows = int(np.prod(lead, dtype=np.int64))
    flat = np.concatenate((Pxx.reshape(-1), [0.0]))  # the pad keeps c = n in range
    base = (n * np.arange(rows)).reshape(*lead, 1)
    idx = np.stack((base + a, base + c), axis=-1).reshape(-1)
    held = c > a
    sums = np.where(held, np.add.reduceat(flat, idx)[::2].reshape(a.shape), 0.0)
    power = sums * np.broadcast_to(df, lead)[..., None]
    edge = NYQUIST_BIN_FRACTION * df[..., None]  # a band ending on Nyquist ends on it
    ok = held & (hi[:, 0] <= nyq[..., None] + edge) & (power > _DB_FLOOR)
    return np.where(ok, _to_db(power), np.nan)


def _band_power_one_row(
    f: np.ndarray, Pxx: np.ndarray, bands: Sequence[tuple[float, float]], fs: float
) -> np.ndarray:
    """:func:`band_power_db` with one frequency row ``f`` (n,) for every row of ``Pxx``
    (..., n) (the live loop): each band's bins found by a binary search on ``f`` (the
    count of bins below an edge, as the general path counts them), summed as the same
    slices of the flat PSD."""
    n = f.size
    lead = Pxx.shape[:-1]
    rows = Pxx.size // n
    idx, held, in_band, df = _band_slices(f.tobytes(), rows, bands, fs)
    flat = np.concatenate((Pxx.reshape(-1), [0.0]))  # the pad keeps c = n in range
    sums = np.where(held, np.add.reduceat(flat, idx)[::2].reshape(rows, held.size), 0.0)
    power = sums * df
    ok = in_band & (power > _DB_FLOOR)
    return np.where(ok, _to_db(power), np.nan).reshape(*lead, held.size)


# _band_slices of recent frequency rows (a live window's rows repeat: its rate is one of
# the few its clock gives)
_SLICES: dict[tuple[bytes, int, int, float], tuple[Any, ...]] = {}


def _band_slices(
    f_bytes: bytes, rows: int, bands: Sequence[tuple[float, float]], fs: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    """For :func:`_band_power_one_row`: the reduceat indices of each band's bins in
    ``rows`` flat PSD rows over the frequencies ``f_bytes`` (float64), whether a band holds
    bins, whether it ends below Nyquist, and the bin width."""
    key = (f_bytes, rows, id(bands), fs)
    got = _SLICES.get(key)
    if got is not None and got[0] is bands:
        return got[1:]
    f = np.frombuffer(f_bytes, dtype=float)
    n = f.size
    df = np.abs(f[1] - f[0])
    lo, hi = _band_edges(tuple((float(a), float(b)) for a, b in bands))
    fe = f + EDGE_BIN_FRACTION * df
    if not np.isfinite(df):  # NaN frequencies: no bin lies below or above an edge
        a = c = np.zeros(lo.size, dtype=np.int64)
    else:
        a, c = np.searchsorted(fe, lo), np.searchsorted(fe, hi)
    base = n * np.arange(rows)[:, None]
    idx = np.stack((base + a, base + c), axis=-1).reshape(-1)
    held = c > a
    in_band = held & (hi <= 0.5 * fs + NYQUIST_BIN_FRACTION * df)
    if len(_SLICES) >= 64:
        _SLICES.clear()
    _SLICES[key] = (bands, idx, held, in_band, df)
    return idx, held, in_band, df


@lru_cache(maxsize=16)
def _band_edges(bands: tuple[tuple[float, float], ...]) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper edges of ``bands`` [Hz] (read-only arrays)."""
    lo, hi = (np.array(e, dtype=float) for e in zip(*bands, strict=True))
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def current_psd_db(
    current_left: np.ndarray,
    current_right: np.ndarray,
    *,
    fs: float,
    nperseg: int,
    axis: int = -1,
) -> np.ndarray:
    """Motor-current PSD amplitude of seed 002 [dB re 1 A^2/Hz].

    Defined as ``10 log10(mean_{0 < f <= fs/2} (P_L(f) + P_R(f)) / 2)``: the Welch PSD of each
    (mean-detrended) motor current, averaged over left and right (as the paper's table) and
    over all non-DC frequencies. The paper does not say which statistic of the PSD it reports;
    the band mean is robust to the window length and to the sample rate of the currents.

    Parameters
    ----------
    current_left, current_right : ndarray
        Motor currents [A], time along ``axis``.
    fs : float
        Sample rate [Hz].
    nperseg : int
        Welch segment length [samples].
    axis : int
        Time axis.

    Returns
    -------
    ndarray
        PSD amplitude [dB re 1 A^2/Hz]; NaN with fewer than 2 frequency bins or for constant
        currents (zero PSD).
    """
    both = np.stack([np.asarray(current_left, float), np.asarray(current_right, float)])
    _, Pxx = welch_psd(both, fs=fs, nperseg=nperseg, axis=axis if axis < 0 else axis + 1)
    Pxx = np.moveaxis(Pxx, axis if axis < 0 else axis + 1, -1)
    return psd_level_db(Pxx[0], Pxx[1])


def psd_level_db(psd_left: np.ndarray, psd_right: np.ndarray) -> np.ndarray:
    """:func:`current_psd_db` from the two currents' PSDs (..., n_freq) [A^2/Hz]: the mean
    of ``(P_L + P_R) / 2`` over the non-DC bins [dB re 1 A^2/Hz]; NaN with fewer than 2 bins
    or a zero PSD."""
    mean_lr = 0.5 * (psd_left + psd_right)
    if mean_lr.shape[-1] < 2:
        return np.full(mean_lr.shape[:-1], np.nan)
    level = mean_lr[..., 1:].mean(axis=-1)
    return np.where(level > _DB_FLOOR, _to_db(level), np.nan)
