"""Welch power spectral densities: of signals, and of many windows of a stream at once.

:func:`welch_psd` is :func:`scipy.signal.welch` (50 % overlap, mean-detrended segments,
density scaling) as one strided transform. :func:`welch_psd_windows` takes many windows of
one stream and transforms each distinct segment once; :class:`SegmentSpectra` keeps a
stream's segment spectra between calls, so that a window shares the segments of the one
before it, and those complete before its end can be computed ahead of it (the live loop).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

__all__ = [
    "SegmentSpectra",
    "segment_powers",
    "segment_views",
    "welch_psd",
    "welch_psd_windows",
]


def welch_psd(
    x: np.ndarray,
    *,
    fs: float,
    nperseg: int,
    axis: int = -1,
    window: str = "hann",
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD: :func:`scipy.signal.welch` with 50 % overlap, each segment
    mean-detrended, density scaling, the mean over segments.

    The segments are one strided view and go through one :func:`scipy.fft.rfft` call, the
    window from :func:`scipy.signal.get_window` (cached): ``scipy.signal.welch`` detrends and
    transforms segment by segment, whose per-call overhead, not the FFT, dominates a 10 s
    window (1.5 -> 0.6 ms for six IMU axes, 0.5 -> 0.06 ms for two currents; batches of 128
    windows are faster too). Equal to ``scipy.signal.welch`` to round-off (tested).

    Parameters
    ----------
    x : ndarray
        Signal(s), uniformly sampled along ``axis`` [unit].
    fs : float
        Sample rate [Hz].
    nperseg : int
        Segment length [samples]; clipped to the signal length.
    axis : int
        Time axis.
    window : str
        Window name understood by :func:`scipy.signal.get_window`.

    Returns
    -------
    f : ndarray
        Frequencies [Hz].
    Pxx : ndarray
        PSD [unit^2/Hz], frequency along ``axis``.
    """
    from numpy.lib.stride_tricks import sliding_window_view
    from scipy.fft import rfftfreq

    x = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    nperseg = int(max(1, min(nperseg, x.shape[-1])))
    step = nperseg - nperseg // 2
    segs = sliding_window_view(x, nperseg, axis=-1)[..., ::step, :]
    P = segment_powers(segs, window, nperseg).sum(axis=-2)
    _density(P, fs=fs, nperseg=nperseg, window=window, segments=segs.shape[-2])
    return rfftfreq(nperseg, 1.0 / fs), np.moveaxis(P, -1, axis)


def welch_psd_windows(
    x: np.ndarray,
    starts: np.ndarray,
    *,
    length: int,
    fs: float,
    nperseg: int,
    window: str = "hann",
    t: np.ndarray | None = None,
    spectra: SegmentSpectra | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`welch_psd` of the windows ``x[..., s : s + length]`` for each ``s`` in
    ``starts``, each distinct segment transformed once.

    Windows that overlap by a whole number of Welch steps (50 % overlapping windows of a
    stream at a steady rate: a 10 s window at a 5 s hop shares 4 of its 9 segments with
    the next) share those segments' spectra; each window's PSD is the mean of its own
    segments, in the same order, so it equals :func:`welch_psd` of that window alone to
    round-off (tested).

    Parameters
    ----------
    x : ndarray
        Stream(s) (..., samples), uniformly sampled along the last axis [unit].
    starts : ndarray
        (w,) first sample of each window [samples].
    length : int
        Samples per window (>= 1; ``starts + length`` within the stream).
    fs : float
        Sample rate [Hz].
    nperseg : int
        Segment length [samples]; clipped to ``length``.
    window : str
        Window name understood by :func:`scipy.signal.get_window`.
    t : ndarray, optional
        Sample times of ``x`` (samples,) [s], strictly increasing; with ``spectra``.
    spectra : SegmentSpectra, optional
        Segment spectra of this stream kept from earlier calls (the windows before, or
        computed ahead): those found are reused, the others computed and added.

    Returns
    -------
    f : ndarray
        Frequencies [Hz] (read-only).
    Pxx : ndarray
        (..., w, n_freq) PSD of each window [unit^2/Hz].
    """
    x = np.asarray(x, dtype=float)
    nperseg = int(max(1, min(nperseg, length)))
    step = nperseg - nperseg // 2
    n_seg = (length - nperseg) // step + 1
    seg_starts = np.asarray(starts, dtype=np.int64)[:, None] + step * np.arange(n_seg)
    if seg_starts.shape[0] == 1:  # one window (the live loop): its segments, no search
        first, which = seg_starts[0], None
    else:
        first, which = np.unique(seg_starts, return_inverse=True)
        which = which.reshape(seg_starts.shape)
    if spectra is not None and t is not None:
        # only the last window's segments can start a later window: the others are not kept
        # (a whole recording in one call would keep all of them)
        keep = int(seg_starts[-1, 0])
        tt = np.asarray(t, dtype=float)
        if which is None:  # summed as they come: no stacked copy (the same bits, in order)
            P = spectra.powers(x, tt, first, nperseg, window, keep_from=keep, summed=True)[
                ..., None, :
            ]
        else:
            pw = spectra.powers(x, tt, first, nperseg, window, keep_from=keep)
            P = _window_sums(pw, which)
    else:
        pw = segment_powers(segment_views(x, first, nperseg), window, nperseg)
        P = pw.sum(axis=-2)[..., None, :] if which is None else _window_sums(pw, which)
    _density(P, fs=fs, nperseg=nperseg, window=window, segments=n_seg)
    return _freqs(nperseg, float(fs)), P


def _window_sums(pw: np.ndarray, which: np.ndarray) -> np.ndarray:
    """``pw[..., which, :].sum(axis=-2)``: each window's sum over its segments (``which``
    (windows, segments) indexes the segment axis of ``pw``). Windows whose segments run
    on evenly (a steady stream's hops) are summed through a strided view instead of a
    gathered copy: the same additions in the same order, so the same bits."""
    from numpy.lib.stride_tricks import as_strided

    w, m = which.shape
    hop = int(which[1, 0] - which[0, 0]) if w > 1 else 0
    run = which[0, 0] + hop * np.arange(w)[:, None] + np.arange(m)
    if w < 2 or hop < 1 or not np.array_equal(which, run):
        return pw[..., which, :].sum(axis=-2)
    s = pw.strides
    view = as_strided(
        pw[..., int(which[0, 0]) :, :],
        shape=(*pw.shape[:-2], w, m, pw.shape[-1]),
        strides=(*s[:-2], hop * s[-2], s[-2], s[-1]),
        writeable=False,
    )
    return view.sum(axis=-2)


@lru_cache(maxsize=64)
def _freqs(nperseg: int, fs: float) -> np.ndarray:
    """``scipy.fft.rfftfreq(nperseg, 1 / fs)``, read-only (cached: the same every window)."""
    from scipy.fft import rfftfreq

    f = rfftfreq(nperseg, 1.0 / fs)
    f.setflags(write=False)
    return f


def segment_views(x: np.ndarray, first: np.ndarray, nperseg: int) -> np.ndarray:
    """The segments of ``x`` (..., samples) starting at the samples ``first`` (increasing)
    (..., len(first), nperseg): a strided view when they are evenly spaced, else a copy."""
    from numpy.lib.stride_tricks import as_strided

    if first.size == 1:  # one segment (the live loop's last one): a plain slice
        a = int(first[0])
        return x[..., None, a : a + nperseg]
    if (np.diff(first) == first[1] - first[0]).all():
        # as sliding_window_view's view, without its per-call checks
        step = int(first[1] - first[0])
        a = int(first[0])
        shape = (*x.shape[:-1], first.size, nperseg)
        strides = (*x.strides[:-1], step * x.strides[-1], x.strides[-1])
        return as_strided(x[..., a:], shape=shape, strides=strides, writeable=False)
    from numpy.lib.stride_tricks import sliding_window_view

    return sliding_window_view(x, nperseg, axis=-1)[..., first, :]


def segment_powers(segs: np.ndarray, window: str, nperseg: int) -> np.ndarray:
    """Squared magnitude of the spectrum of each segment of ``segs`` (..., segment,
    nperseg), mean-detrended and windowed: (..., segment, n_freq) (``re^2 + im^2``, one
    array: a kept segment is one array to stack, not two)."""
    w, _ = _window(window, nperseg)
    if segs.ndim > 2 and segs.shape[0] > 1 and segs.nbytes > _CACHE_BYTES:
        # a batch of several streams (the IMU axes): one stream at a time, so that its
        # temporaries stay in the cache (2x faster for six axes of 69 segments; the same
        # operations per segment, so the same bits)
        p = np.empty((*segs.shape[:-1], nperseg // 2 + 1))
        for k in range(segs.shape[0]):
            _powers(segs[k], w, p[k])
        return p
    return _powers(segs, w)


def _powers(segs: np.ndarray, w: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`segment_powers` with the window ``w``, into ``out`` when given."""
    from scipy.fft import rfft

    # in place where it can be: each fresh temporary of a batch is page faults, not FLOPs
    # np.mean's value (its sum over the count) without its wrapper
    d = segs - np.add.reduce(segs, axis=-1, keepdims=True) / segs.shape[-1]
    d *= w
    S = rfft(d, axis=-1)
    del d
    p = np.square(S.real, out=out)
    p += np.square(S.imag)
    return p


# The segments of a batch above this size are transformed one stream at a time [bytes]:
# about half a core's L2 cache, which holds a stream's segments and their spectrum.
_CACHE_BYTES = 1 << 20


def _density(P: np.ndarray, *, fs: float, nperseg: int, window: str, segments: int) -> None:
    """Summed segment powers ``P`` (..., n_freq) to the one-sided density, in place."""
    P *= _window(window, nperseg)[1] / (fs * segments)  # the mean over segments
    P[..., 1 : None if nperseg % 2 else -1] *= 2.0  # one-sided: all but DC (and Nyquist)


@lru_cache(maxsize=64)
def _window(name: str, n: int) -> tuple[np.ndarray, float]:
    """Periodic window of ``n`` samples and the density scale ``1 / sum(w^2)``."""
    from scipy.signal import get_window

    w = get_window(name, n)
    w.setflags(write=False)
    return w, float(1.0 / (w * w).sum())


class SegmentSpectra:
    """The Welch segment spectra of one stream, kept between calls.

    A segment is named by the times of its first and last samples and its length: in a
    stream whose samples only come in time order (each later than every one before, as
    :class:`~.windows.StreamingExtractor` keeps them), those name its samples, so a stored
    spectrum is that of the same samples, to the bit. :meth:`forget_before` drops the
    segments no later window starts with.
    """

    def __init__(self) -> None:
        # (t first, t last, nperseg, window) -> the segment's powers, and whether the array
        # is its own (not a view into a batch's array)
        self._store: dict[tuple[float, float, int, str], tuple[np.ndarray, bool]] = {}
        # the keys of a window's segments but its last, and their sum (sum_ahead)
        self._head: tuple[tuple[tuple[float, float, int, str], ...], np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._store)

    def _lookup(
        self, t: np.ndarray, first: np.ndarray, nperseg: int, window: str
    ) -> tuple[list[tuple[float, float, int, str]], list[int]]:
        """The segments' keys (first and last sample time, length, window) and the
        positions of those not stored."""
        lo, hi = t[first].tolist(), t[first + (nperseg - 1)].tolist()
        keys = [(a, b, nperseg, window) for a, b in zip(lo, hi, strict=True)]
        return keys, [j for j, k in enumerate(keys) if k not in self._store]

    def powers(
        self,
        x: np.ndarray,
        t: np.ndarray,
        first: np.ndarray,
        nperseg: int,
        window: str,
        *,
        keep_from: int = 0,
        summed: bool = False,
    ) -> np.ndarray:
        """:func:`segment_powers` of the segments of ``x`` (..., samples) at sample times
        ``t`` [s] starting at ``first`` (increasing sample indices), each computed once;
        those starting at or after the sample ``keep_from`` are kept (as copies).
        ``summed``: their sum over the segments (..., n_freq) instead, added in their order
        (as ``.sum(axis=-2)`` of the stacked powers adds them, to the bit) without stacking
        them."""
        keys, missing = self._lookup(t, first, nperseg, window)
        head = self._head
        ahead = summed and head is not None and missing in ([], [len(keys) - 1])
        if ahead and head is not None and head[0] == tuple(keys[:-1]):
            # the segments but the last summed ahead, in their order: the same additions
            if missing:
                last = segment_powers(segment_views(x, first[-1:], nperseg), window, nperseg)
                self._keep(keys, missing, [0], first, keep_from, last)
                last = last[..., 0, :]
            else:
                last = self._store[keys[-1]][0]
            total = head[1].copy()
            total += last
            return total
        if 2 * len(missing) > len(keys):
            # few to reuse (a batch of windows): all in one call, as a strided view (the
            # few kept ones recomputed, to the same bits) rather than gathered
            pw = segment_powers(segment_views(x, first, nperseg), window, nperseg)
            self._keep(keys, missing, missing, first, keep_from, pw)
            return pw.sum(axis=-2) if summed else pw
        fresh: dict[int, np.ndarray] = {}
        if missing:
            pw = segment_powers(segment_views(x, first[missing], nperseg), window, nperseg)
            self._keep(keys, missing, range(len(missing)), first, keep_from, pw)
            fresh = {j: pw[..., i, :] for i, j in enumerate(missing)}
        parts = [fresh[j] if j in fresh else self._store[k][0] for j, k in enumerate(keys)]
        if not summed:
            return np.stack(parts, axis=-2)
        total = parts[0].copy()
        for p in parts[1:]:
            total += p
        return total

    def _keep(
        self,
        keys: list[tuple[float, float, int, str]],
        missing: list[int],
        rows: Sequence[int],
        first: np.ndarray,
        keep_from: int,
        pw: np.ndarray,
    ) -> None:
        """Store the computed segments (``pw[..., rows[i], :]`` is segment ``missing[i]``)
        that start at or after ``keep_from``, as copies: a view would hold the whole batch."""
        for i, j in zip(rows, missing, strict=True):
            if first[j] >= keep_from:
                self._store[keys[j]] = (pw[..., i, :].copy(), True)

    def sum_ahead(self, t: np.ndarray, first: np.ndarray, nperseg: int, window: str) -> None:
        """Sum the stored segments starting at ``first`` (sample times ``t``), in their
        order, for the window whose segments they are but its last: :meth:`powers` of that
        window (``summed``) then adds only the last one (the same additions in the same
        order, so the same bits)."""
        keys, missing = self._lookup(t, first, nperseg, window)
        if missing or not keys:
            return
        total = self._store[keys[0]][0].copy()
        for k in keys[1:]:
            total += self._store[k][0]
        self._head = (tuple(keys), total)

    def forget_before(self, t0: float) -> None:
        """Drop the segments starting before ``t0`` [s]; the others keep copies of their
        spectra (not views holding a batch's arrays)."""
        if self._head is not None and self._head[0][0][0] < t0:
            self._head = None
        store = self._store
        for k in [k for k in store if k[0] < t0]:
            del store[k]
        for k, (pw, own) in store.items():
            if not own:
                store[k] = (pw.copy(), True)
