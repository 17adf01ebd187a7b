"""Checks of a CAN log's frame times before they are written (:mod:`.canlog`).

A recording holds times as int64 nanoseconds from 0 (MCAP log times are u64): a frame
time outside that (a logger's garbage stamp, not a finite number) cannot be written. A
frame more than ``features.max_gap_s`` from both of its neighbours in the file while they
are within that of each other cannot be where its stamp says: an outlier stamp, not data;
so is a short run of frames at an end of the log, over ``features.window_s`` beyond the
rest. Those are dropped, counted.

Exact repeats of a frame (same id, data and time: a logger that wrote it twice) are
dropped, counted. Each motor message's frames must go forward in time in the file: a step
back of under half the message's period is the logger's timestamp jitter (the frames are
then sorted by time, stably, a controller cycle's frames kept together: each keeps its
place among its neighbours, no time invented);
anything larger (a reversed or shuffled log) is refused, naming the id and the steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tracksense.config import FeaturesConfig
from tracksense.drivers.samples import MOTOR_COLUMNS, MotorBlock
from tracksense.errors import RecordingError

__all__ = [
    "JITTER_FRACTION",
    "MAX_TIME_S",
    "FrameTimeFixes",
    "check_order",
    "checked_times",
    "exact_repeats",
    "forward_only",
    "outlier_frames",
    "seconds_to_ns",
]

MAX_TIME_NS = (1 << 63) - 1  # int64 nanoseconds: the recording's sample times
MAX_TIME_S = MAX_TIME_NS / 1e9
# A step back below half the period keeps each frame nearer its own slot than the next one's.
JITTER_FRACTION = 0.5


@dataclass
class FrameTimeFixes:
    """What the time checks dropped or reordered, for the importer's warnings."""

    unrepresentable: int = 0
    first_unrepresentable: float = 0.0  # seconds, as the log gave it
    outliers: int = 0
    first_outlier_ns: int = 0
    repeats: int = 0
    jitter: dict[str, tuple[int, int]] = field(default_factory=dict)  # id -> steps, max ns
    same_time: int = 0  # decoded motor samples stamped as the one before (a stall's frames)

    def notes(self) -> list[str]:
        """One line per fix, for the importer's warnings."""
        out = []
        if self.unrepresentable:
            out.append(
                f"{_frames(self.unrepresentable)} stamped outside what a recording holds "
                f"(the first: {self.first_unrepresentable:g} s; 0 to {MAX_TIME_S:.0f} s) "
                "left out"
            )
        if self.outliers:
            out.append(
                f"{_frames(self.outliers)} stamped far from their neighbours (more than "
                f"features.max_gap_s; the first at {self.first_outlier_ns / 1e9:.6f} s) left out"
            )
        if self.repeats:
            out.append(f"{_frames(self.repeats, 'repeated ')} (same id, data and time) left out")
        for name, (steps, back) in self.jitter.items():
            out.append(
                f"the frames of {name} step back in time {steps} times, by up to "
                f"{back / 1e6:.3f} ms (timestamp jitter): sorted by time"
            )
        if self.same_time:
            one = self.same_time == 1
            out.append(
                f"{self.same_time} motor sample{'' if one else 's'} stamped as the one before "
                "(frames an adapter delivered at once after a stall) left out"
            )
        return out


def _frames(n: int, what: str = "") -> str:
    return f"{n} {what}frame" + ("" if n == 1 else "s")


def seconds_to_ns(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nanoseconds of float seconds and the mask of those a recording holds (0 to
    :data:`MAX_TIME_NS`); the others are -1 (never cast: numpy's cast of them is undefined)."""
    ok = np.isfinite(t) & (t >= 0) & (t < MAX_TIME_S)
    ns = np.full(len(t), -1, dtype=np.int64)
    ns[ok] = np.rint(t[ok] * 1e9).astype(np.int64)
    return ns, ok


def outlier_frames(t_ns: np.ndarray, window_ns: int, gap_ns: int) -> np.ndarray:
    """Mask of the frames (in file order) stamped away from their neighbours: runs split where
    the time jumps by more than ``gap_ns`` (features.max_gap_s); a run holding no more frames
    than the log carries in ``gap_ns`` is an outlier when, in the middle, its neighbours are
    within ``gap_ns`` of each other (it cannot be where its stamp says), or, at an end, it
    lies over ``window_ns`` beyond a longer run."""
    n = len(t_ns)
    out = np.zeros(n, dtype=bool)
    if n < 3:
        return out
    d = np.abs(np.diff(t_ns))
    jumps = np.flatnonzero(d > gap_ns) + 1
    if not len(jumps):
        return out
    lo, hi = np.percentile(t_ns, [1, 99])
    rate = 0.98 * n / max((hi - lo) / 1e9, 1e-9)  # frames per second, outliers aside
    per_gap = int(rate * gap_ns / 1e9)
    most = max(1, per_gap)
    starts = np.concatenate(([0], jumps))
    stops = np.concatenate((jumps, [n]))
    for r in np.flatnonzero(stops - starts <= most):
        a, b = int(starts[r]), int(stops[r])
        if a > 0 and b < n:
            lone = abs(int(t_ns[b]) - int(t_ns[a - 1])) <= gap_ns
        else:  # at an end, beside a longer run, in a log of frames closer than the gap
            side = r + 1 if a == 0 else r - 1
            far = d[b - 1] if a == 0 else d[a - 1]
            longer = 0 <= side < len(starts) and stops[side] - starts[side] > most
            lone = per_gap > 0 and far > window_ns and longer
        out[a:b] |= lone
    return out


def exact_repeats(cols: list[np.ndarray]) -> np.ndarray:
    """Mask of frames that repeat an earlier one exactly (``cols``: times, ids, extended,
    dlc, data rows, channel: the columns of the frames). Only frames sharing a time can
    repeat one another: those alone are compared whole."""
    t = cols[0]
    n = len(t)
    out = np.zeros(n, dtype=bool)
    order = np.argsort(t, kind="stable")
    same = np.flatnonzero(np.diff(t[order]) == 0)
    if not len(same):
        return out
    near = np.zeros(n, dtype=bool)
    near[same] = near[same + 1] = True
    idx = np.sort(order[near])  # in file order
    t_ns, arb, ext, dlc, data, chan = (c[idx] for c in cols)
    # id (29 bits) and extended, dlc (4 bits), channel index (29 bits): one int64
    meta = ((arb.astype(np.int64) * 2 + ext) * 16 + dlc) << 29 | chan.astype(np.int64)
    keys = [meta, np.ascontiguousarray(data).view(np.uint64).ravel(), t_ns]
    by = np.lexsort(keys)  # stable: equal frames stay in file order, the first kept
    equal = np.ones(len(by) - 1, dtype=bool)
    for k in keys:
        equal &= k[by[1:]] == k[by[:-1]]
    out[idx[by[1:][equal]]] = True
    return out


def check_order(
    path: object, t_ns: np.ndarray, mine: np.ndarray, name: str, gap_ns: int
) -> tuple[int, int]:
    """Steps back in time and the largest (ns) of the frames ``mine`` of one message, in
    file order; (0, 0) when they go forward. More than jitter: one RecordingError. Frames
    sharing a stamp keep their file order (a USB adapter stamps the frames it held during
    a stall with one host time); refused only when one stamp covers more of the message's
    frames than it sends in ``gap_ns`` (features.max_gap_s): a stalled clock."""
    t = t_ns[mine]
    if len(t) < 2:
        return 0, 0
    d = np.diff(t)
    steps = int((d < 0).sum())
    period = (int(t.max()) - int(t.min())) / (len(t) - 1)  # mean: a shuffle keeps it
    flat = np.concatenate(([0], (d == 0).astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(flat))
    run = int((edges[1::2] - edges[::2]).max()) if len(edges) else 0  # repeats in a row
    stalled = run > 0 and (period <= 0 or run * period > gap_ns)
    if not steps and not stalled:
        return 0, 0
    back = int((np.maximum.accumulate(t) - t).max())
    if not stalled and back <= JITTER_FRACTION * period:
        return steps, back
    what = []
    if steps:
        what.append(f"go back in time {steps} times of {len(t) - 1}, by up to {back / 1e9:.3f} s")
    if stalled:
        what.append(f"repeat the time before {run} times in a row")
    raise RecordingError(
        f"{path}: the frames of {name} {' and '.join(what)} (its period "
        f"{period / 1e9:.4f} s): more than timestamp jitter, the log is out of order "
        "(reversed, shuffled or a stalled clock?)"
    )


def checked_times(
    path: object,
    kind: str,
    cols: list[np.ndarray],
    first_bad: float | None,
    features: FeaturesConfig,
    ids: dict[tuple[int, bool], str] | None,
    order: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[list[np.ndarray], FrameTimeFixes]:
    """The frames without those a recording cannot hold, outlier stamps and exact repeats,
    in time order (see :mod:`.frame_times`); a log out of order (per id and channel) or of
    times a recording cannot hold refused in one line. ``order(t_ns, ids, extended)``, if
    given, is the time order to use (a decoder's, keeping its cycles whole:
    :meth:`~tracksense.drivers.can_bus.MotorDecoder.frame_order`), else a stable sort."""
    fixes = FrameTimeFixes()
    ok = cols[0] >= 0
    bad = int((~ok).sum())
    if bad:
        if 2 * bad > len(ok):
            raise RecordingError(
                f"{path}: {kind}: {bad} of {len(ok)} frame times are outside what a "
                f"recording holds (the first: {first_bad:g} s; 0 to "
                f"{MAX_TIME_S:.0f} s): not a log of this clock"
            )
        fixes.unrepresentable, fixes.first_unrepresentable = bad, float(first_bad or 0.0)
        cols = [c[ok] for c in cols]
    window_ns = round(features.window_s * 1e9)
    gap_ns = round(features.max_gap_s * 1e9)
    far = outlier_frames(cols[0], window_ns, gap_ns)
    if far.any():
        fixes.outliers, fixes.first_outlier_ns = int(far.sum()), int(cols[0][far][0])
        cols = [c[~far] for c in cols]
    again = exact_repeats(cols)
    if again.any():
        fixes.repeats = int(again.sum())
        cols = [c[~again] for c in cols]
    t_ns, arb, ext, chan = cols[0], cols[1], cols[2], cols[5]
    several = len(np.unique(chan)) > 1
    if ids is None:  # every (id, extended) of the log
        pairs = np.unique(arb.astype(np.int64) * 2 + ext.astype(np.int64))
        keys = [(int(k) >> 1, bool(k & 1)) for k in pairs]
    else:
        keys = sorted(ids)
    for c in np.unique(chan):
        for key in keys:
            name = ids[key] if ids is not None else f"id 0x{key[0]:x}"
            mine = (arb == key[0]) & (ext == key[1]) & (chan == c)
            steps, back = check_order(path, t_ns, mine, name, gap_ns)
            if steps:
                fixes.jitter[name + (f" (channel {c})" if several else "")] = steps, back
    if (np.diff(t_ns) < 0).any():  # jitter, or a merged multi-channel log: time order
        perm = np.argsort(t_ns, kind="stable") if order is None else order(t_ns, arb, ext)
        cols = [c[perm] for c in cols]
    return cols, fixes


def forward_only(motors: MotorBlock) -> tuple[MotorBlock, int]:
    """``motors`` without the samples stamped as the one before (cycles of frames that
    shared one stamp: the first kept, as the file gives them) and how many were left out."""
    t = motors.t_ns
    same = np.concatenate(([False], np.diff(t) == 0)) if len(t) > 1 else np.zeros(len(t), bool)
    n = int(same.sum())
    if not n:
        return motors, 0
    keep = ~same
    fault = motors.fault[keep] if len(motors.fault) == len(t) else motors.fault
    cols = {name: getattr(motors, name)[keep] for name in MOTOR_COLUMNS}
    return MotorBlock(t_ns=t[keep], fault=fault, **cols), n
