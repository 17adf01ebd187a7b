"""The next window's Welch segments, computed ahead of its close.

A live loop's closing push should cost little: between pushes, once a stream's samples
complete every segment of the next window but its last (half-overlapping segments of
``features.welch_segment_s`` at the stream's measured rate), their powers go into the
stream's :class:`~.welch.SegmentSpectra` under their samples' times, and the window reads
the values it would compute.
"""

from __future__ import annotations

import math

import numpy as np

from tracksense.features.held_blocks import HeldBlocks
from tracksense.features.rates import StreamRate
from tracksense.features.welch import SegmentSpectra

__all__ = ["WelchAhead"]


class WelchAhead:
    """One stream's Welch segments ahead of the next window.

    Parameters
    ----------
    rows : slice
        The rows of the stream's (columns, samples) blocks that get spectra.
    spectra : SegmentSpectra
        Where the powers go (the extractor's, read by its windows).
    """

    def __init__(self, rows: slice, spectra: SegmentSpectra) -> None:
        self.rows = rows
        self.spectra = spectra
        self._due: tuple[float, float] | None = None  # window start, time [s] to look again

    def run(
        self,
        start: float,
        last: float,
        rate: StreamRate,
        held: HeldBlocks,
        segment_s: float,
        window_s: float,
    ) -> None:
        """The segments of the window starting at ``start`` [s] but its last, once the held
        samples (``last`` [s] the latest) complete them; else when to look again."""
        due = self._due
        if due is not None and due[0] == start and last < due[1]:
            return
        if not (rate.frozen and held.blocks and math.isfinite(rate.hz)):
            return
        nps = round(segment_s * rate.hz)
        step = nps - nps // 2
        n_win = round(window_s * rate.hz)  # the samples a window should hold
        want = (n_win - nps) // step if nps >= 2 else 0  # all but the last segment
        # when the last of them should be complete (checked against the samples)
        ready = start + ((want - 1) * step + nps - 1) / rate.hz if want >= 1 else math.inf
        if due is None or due[0] != start:
            self._due = (start, ready)
            if last < ready:
                return
        data = held.merged()
        t = data[0]
        i0 = int(np.searchsorted(t, start))
        avail = min(t.size - i0, n_win)
        if want < 1 or avail < want * step + nps - step:
            # not yet (the first sample after the start came late): at its next sample
            later = math.nextafter(last, math.inf) if want >= 1 else math.inf
            self._due = (start, later)
            return
        self._due = (start, math.inf)
        first = step * np.arange(want)
        hi = i0 + int(first[-1]) + nps
        self.spectra.powers(data[self.rows, i0:hi], t[i0:hi], first, nps, "hann")
        self.spectra.sum_ahead(t[i0:hi], first, nps, "hann")
