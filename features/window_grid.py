"""The windows of the time grid ``[origin + k hop, + window_s)`` that hold samples."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["windows_with_samples"]


def windows_with_samples(
    times: list[np.ndarray], origin: float, k_lo: int, k_hi: int, window_s: float, hop_s: float
) -> np.ndarray:
    """Indices k in [k_lo, k_hi] of the windows [origin + k hop, + window_s) that may hold a
    sample of ``times`` (sorted, [s]): a superset by one window at each edge of a run, so the
    caller's exact test decides. Sized by the samples, never by the time span they cover."""
    runs: list[tuple[int, int]] = []
    for t in times:
        if t.size == 0:
            continue
        if t.size < 2 or float(np.diff(t).max()) <= window_s:
            # no silence longer than a window (the live loop): one run, from its ends (a run
            # breaks only where samples lie more than window_s + hop_s apart); in floats,
            # as the arrays below
            lo = math.floor((float(t[0]) - origin - window_s) / hop_s)
            hi = math.floor((float(t[-1]) - origin) / hop_s) + 1
            runs.append((max(lo, k_lo), min(hi, k_hi)))
            continue
        lo_a = np.floor((t - origin - window_s) / hop_s)  # windows k, lo < k <= hi, hold t
        hi_a = np.floor((t - origin) / hop_s) + 1
        new = np.flatnonzero(np.concatenate(([True], lo_a[1:] > hi_a[:-1] + 1)))
        ends = np.append(new[1:], t.size) - 1
        lows, highs = np.maximum(lo_a[new], k_lo).tolist(), np.minimum(hi_a[ends], k_hi).tolist()
        runs += [(int(a), int(b)) for a, b in zip(lows, highs, strict=True)]
    merged: list[list[int]] = []  # the union of the runs, sorted
    for a, b in sorted(r for r in runs if r[0] <= r[1]):
        if merged and a <= merged[-1][1] + 1:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    if not merged:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([np.arange(a, b + 1, dtype=np.int64) for a, b in merged])
