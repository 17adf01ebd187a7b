"""Manoeuvre labels per motor sample: stopped, straight, turning, accelerating.

Each feature family needs its own manoeuvre: the equivalent track needs turns, the motion
resistance steady straight motion. The labels come from the (smoothed) track speeds and the
IMU yaw rate resampled onto motor time, with thresholds from ``config.segmentation``.
Stopped means both sides still: a pivot (sides counter-rotating, mean speed ~0) is a turn
even when slip keeps its yaw rate small, and its motor currents are the terrain's load.
"""

from __future__ import annotations

import numpy as np

from tracksense.config import SegmentationConfig
from tracksense.features.rates import median

__all__ = [
    "ACCELERATING",
    "MANEUVERS",
    "STOPPED",
    "STRAIGHT",
    "TURNING",
    "UNKNOWN",
    "gradient",
    "majority",
    "resample_onto",
    "segment",
]

STOPPED = "stopped"
STRAIGHT = "straight"
TURNING = "turning"
ACCELERATING = "accelerating"
UNKNOWN = "unknown"
# Order matters: the integer code of a label is its index here.
MANEUVERS = (STOPPED, STRAIGHT, TURNING, ACCELERATING)
_CODE = {name: i for i, name in enumerate(MANEUVERS)}
_UNKNOWN_CODE = -1


def resample_onto(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``x(t)`` onto ``t_new`` (held constant beyond the ends).

    Parameters
    ----------
    t_new : ndarray
        Target times [s].
    t : ndarray
        Source times [s], increasing.
    x : ndarray
        Source values [unit].

    Returns
    -------
    ndarray
        Values at ``t_new`` [unit]; all NaN if the source is empty.
    """
    t_new = np.asarray(t_new, dtype=float)
    if len(t) == 0:
        return np.full(t_new.shape, np.nan)
    return np.interp(t_new, t, x)


def _smooth(x: np.ndarray, size: int) -> np.ndarray:
    from scipy.ndimage import uniform_filter1d

    x = np.asarray(x, dtype=float)
    if size <= 1 or x.size == 0:
        return x.copy()
    return uniform_filter1d(x, size=size, axis=-1, mode="nearest")


def gradient(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``np.gradient(x, t)`` of 1-D ``x`` [unit] at increasing times ``t`` (>= 2 samples)
    [unit/s]: the same operations in the same order (central differences of second order
    inside, one-sided at the ends), without its generic per-call machinery."""
    dx = np.diff(t)
    out = np.empty(x.shape)
    if (dx == dx[0]).all():  # uniform spacing: numpy's scalar-step formulas
        h = dx[0]
        out[1:-1] = (x[2:] - x[:-2]) / (2.0 * h)
        out[0], out[-1] = (x[1] - x[0]) / h, (x[-1] - x[-2]) / h
        return out
    dx1, dx2 = dx[:-1], dx[1:]
    a = -(dx2) / (dx1 * (dx1 + dx2))
    b = (dx2 - dx1) / (dx1 * dx2)
    c = dx1 / (dx2 * (dx1 + dx2))
    out[1:-1] = a * x[:-2] + b * x[1:-1] + c * x[2:]
    out[0], out[-1] = (x[1] - x[0]) / dx[0], (x[-1] - x[-2]) / dx[-1]
    return out


def _merge_short_runs(codes: np.ndarray, t: np.ndarray, min_s: float) -> np.ndarray:
    """Relabel runs shorter than ``min_s`` seconds with the label of the run before them."""
    if codes.size == 0 or min_s <= 0:
        return codes
    change = np.flatnonzero(np.diff(codes)) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [codes.size]))
    out = codes.copy()
    if starts.size == 1:
        return out
    # Duration of a run: from its first sample to the first sample of the next run.
    t_end = np.append(t, t[-1])
    durations = t_end[ends] - t[starts]
    keep = durations >= min_s
    if not keep.any():
        return out
    prev = -1
    for s, e, k in zip(starts.tolist(), ends.tolist(), keep.tolist(), strict=True):
        if k:
            prev = int(out[s])
        elif prev >= 0:
            out[s:e] = prev
    # Short runs at the start take the label of the first long run.
    first_long = int(np.argmax(keep))
    out[: starts[first_long]] = codes[starts[first_long]]
    return out


def segment(
    t: np.ndarray,
    speed_left: np.ndarray,
    speed_right: np.ndarray,
    yaw_rate: np.ndarray,
    *,
    config: SegmentationConfig,
    as_codes: bool = False,
) -> np.ndarray:
    """Manoeuvre label of each motor sample.

    Rules on the signals smoothed over ``config.smoothing_s`` (moving average), by priority:
    ``stopped`` if both sides are still, ``|v_l| < stop_speed`` and ``|v_r| < stop_speed``,
    and ``|w_z| < turn_rate``; ``turning`` if ``|w_z| >= turn_rate`` or the sides
    counter-rotate (``v_l * v_r < 0``: a pivot, whose yaw rate can stay small when the tracks
    slip); ``accelerating`` if ``|dv/dt| >= accel`` (``v`` the mean of both sides); else
    ``straight``.
    Runs shorter than ``config.min_segment_s`` take the label of the run before them.
    Samples with a NaN input are labelled ``unknown``.

    Parameters
    ----------
    t : ndarray
        Motor sample times [s], increasing.
    speed_left, speed_right : ndarray
        Track speeds [m/s], signed, forward positive.
    yaw_rate : ndarray
        IMU yaw rate on motor time [rad/s] (see :func:`resample_onto`).
    config : SegmentationConfig
        Thresholds.
    as_codes : bool
        Return integer codes (index into :data:`MANEUVERS`, -1 unknown) instead of strings.

    Returns
    -------
    ndarray
        Labels (object array of str) or int8 codes, one per sample.
    """
    t = np.asarray(t, dtype=float)
    vl = np.asarray(speed_left, dtype=float)
    vr = np.asarray(speed_right, dtype=float)
    wz = np.asarray(yaw_rate, dtype=float)
    n = t.size
    codes = np.full(n, _UNKNOWN_CODE, dtype=np.int8)
    ok = np.isfinite(t) & np.isfinite(vl) & np.isfinite(vr) & np.isfinite(wz)
    every = bool(ok.all())  # a valid window: no copies through the mask
    if every or ok.any():
        tt, vl, vr, wz = (t, vl, vr, wz) if every else (t[ok], vl[ok], vr[ok], wz[ok])
        dt = median(np.diff(tt)) if tt.size > 1 else 0.0
        size = round(config.smoothing_s / dt) if dt > 0 else 1
        # all signals in one filter call (each row filtered alone, as in separate calls)
        v, w, sl, sr = _smooth(np.stack((0.5 * (vl + vr), wz, vl, vr)), size)
        acc = gradient(v, tt) if tt.size > 1 else np.zeros_like(v)
        c = np.full(tt.size, _CODE[STRAIGHT], dtype=np.int8)
        c[np.abs(acc) >= config.accel_m_s2] = _CODE[ACCELERATING]
        slow = np.abs(w) < config.turn_rate_rad_s
        # a pivot: the mean speed is ~0 but each side moves, so it is a turn, not a stop
        c[~slow | (sl * sr < 0.0)] = _CODE[TURNING]
        still = (np.abs(sl) < config.stop_speed_m_s) & (np.abs(sr) < config.stop_speed_m_s)
        c[still & slow] = _CODE[STOPPED]
        merged = _merge_short_runs(c, tt, config.min_segment_s)
        if every:
            codes = merged
        else:
            codes[ok] = merged
    if as_codes:
        return codes
    names = np.array((*MANEUVERS, UNKNOWN), dtype=object)
    return names[codes]


def majority(codes: np.ndarray) -> str:
    """Most frequent manoeuvre among integer codes; ``unknown`` if none is known."""
    codes = np.asarray(codes)
    codes = codes[codes >= 0]
    if codes.size == 0:
        return UNKNOWN
    return MANEUVERS[int(np.argmax(np.bincount(codes, minlength=len(MANEUVERS))))]
