"""The motor-side stages of :func:`~.window_features.compute_windows`.

Per window (:func:`motor_window`): motion, segmentation, current statistics and mu_R, and
the inputs of the equivalent-track filter; vectorised over windows: the current PSD
(:func:`current_psd`), the equivalent track (:func:`track_groups`, one lock-step scalar
filter per noise scale) and the track-pitch frequency from the track speed
(:func:`pitch_frequency`, the IMU stage's harmonic base).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.features.currents import current_levels
from tracksense.features.equivalent_track import FilterMemo, estimate_equivalent_track
from tracksense.features.resistance import low_pass, motion_resistance, tilt_from_gravity
from tracksense.features.segmentation import (
    MANEUVERS,
    STOPPED,
    STRAIGHT,
    TURNING,
    UNKNOWN,
    segment,
)
from tracksense.features.spectra import psd_level_db
from tracksense.features.welch import SegmentSpectra, welch_psd_windows
from tracksense.features.window_settings import Spans, WindowSettings, group_rows

__all__ = [
    "AHEAD_S",
    "TrackAhead",
    "current_psd",
    "motor_window",
    "pitch_frequency",
    "track_ahead",
    "track_groups",
]

_TURN = MANEUVERS.index(TURNING)
# How long before a window's end its equivalent-track filter runs ahead [s]: the labels
# and the interpolated yaw rate of the last ~0.75 s (smoothing, shortest run) may change.
AHEAD_S = 1.0
_STRAIGHT = MANEUVERS.index(STRAIGHT)
_STOP = MANEUVERS.index(STOPPED)


def motor_window(
    w: int,
    ti: np.ndarray,
    tm: np.ndarray,
    s: Spans,
    out: dict[str, Any],
    notes: list[str],
    config: VehicleConfig,
    settings: WindowSettings,
) -> tuple[bool, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """Motion, segmentation, current statistics and mu_R of window ``w`` (valid motors).

    Returns whether its current PSD is computed, and its equivalent-track filter inputs
    (yaw rate, track-speed difference, turning mask; None when it has none)."""
    a, b = int(s.ii0[w]), int(s.ii1[w])
    c, d = int(s.mi0[w]), int(s.mi1[w])
    imu_ok = bool(s.imu_ok[w])
    t = tm[c:d]
    il, ir, vl, vr = s.mot_data[:, c:d]
    n = t.size
    # np.add.reduce / n: np.mean's value (its sum, over the count) without its wrapper
    out["speed_mean"][w] = np.add.reduce(0.5 * (vl + vr)) / n
    out["dv_mean"][w] = np.add.reduce(vr - vl) / n
    if imu_ok:
        ti_w = ti[a:b]
        yaw = np.interp(t, ti_w, s.imu_data[5, a:b])
        codes = segment(t, vl, vr, yaw, config=config.segmentation, as_codes=True)
        counts = np.bincount(codes[codes >= 0], minlength=len(MANEUVERS)).tolist()
        # segmentation.majority from the counts: the first most frequent known label
        out["maneuver"][w] = MANEUVERS[counts.index(max(counts))] if any(counts) else UNKNOWN
        # fractions of the samples (unknown ones, codes -1, are counted as not stopped)
        moving = (n - counts[_STOP]) / n
        turning = counts[_TURN] / n
        straight_mask = codes == _STRAIGHT
        straight = counts[_STRAIGHT] / n
        out["turning_fraction"][w], out["straight_fraction"][w] = turning, straight
    else:
        # as segment(): stopped only with both sides still (a pivot's mean speed is ~0)
        fast = np.maximum(np.abs(vl), np.abs(vr))
        moving = float(np.mean(fast >= config.segmentation.stop_speed_m_s))
        turning = straight = np.nan
    psd = False
    if moving >= settings.min_moving_fraction:
        # Magnitudes: turning on the spot drives one side backwards, and the load is
        # what the terrain costs either way (signed currents would cancel). The level
        # statistics only: the spread and shape are the band-limited ones of
        # window_features._current_shape, vectorised over the windows.
        al, ar = np.abs(il), np.abs(ir)
        i = 0.5 * (al + ar)
        for k, v in current_levels(al, ar, i).items():
            out[k][w] = v
        if i.max() == i.min():  # no spread: NaN skew and kurtosis
            notes.append("current_shape:constant")
        if t.size >= settings.min_spectral_samples:
            psd = True
        else:
            notes.append("current_psd:too_short")
    else:
        notes.append("currents:stopped")
    if not imu_ok:
        notes.append("equivalent_track,mu_r:imu_invalid")
        return psd, None
    ekf_in = None
    if turning >= settings.min_turn_fraction:
        ekf_in = (yaw, vr - vl, codes == _TURN)
    else:
        notes.append("equivalent_track:not_turning")
    if straight >= settings.min_straight_fraction:
        acc = low_pass(
            s.imu_data[:3, a:b],
            fs=s.fs_imu[w],
            smoothing_s=config.segmentation.smoothing_s,
            axis=-1,
        )
        fx, fy, fz = (np.interp(t, ti_w, acc[k]) for k in range(3))
        pitch, roll = tilt_from_gravity(fx, fy, fz)
        direction = 1.0 if out["speed_mean"][w] >= 0 else -1.0
        mu = motion_resistance(
            il, ir, fx, pitch=pitch, roll=roll, config=config, direction=direction
        )
        out["mu_r"][w] = float(mu[straight_mask].mean())
    else:
        notes.append("mu_r:not_straight")
    return psd, ekf_in


def track_groups(
    ekf: list[tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray]]],
    s: Spans,
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    config: VehicleConfig,
    settings: WindowSettings,
    memo: FilterMemo | None = None,
) -> None:
    """The equivalent track of the turning windows, one lock-step filter per noise scale
    (one window: resumed from ``memo``'s run where its inputs agree, see :func:`track_ahead`)."""
    rows = [w for w, _ in ekf]
    scale = _noise_scales(s.rate_imu[rows], s.rate_mot[rows], config)
    keys = np.unique(scale, axis=0) if len(rows) > 1 else scale
    for key in keys:
        group = np.flatnonzero((scale == key).all(axis=1))
        _equivalent_track(
            [rows[g] for g in group],
            [ekf[g][1] for g in group],
            out,
            notes,
            gauge=config.vehicle.gauge_m,
            settings=settings,
            r_scale=float(key[0]),
            q_scale=float(key[1]),
            memo=memo if len(rows) == 1 else None,
        )


def _noise_scales(rate_imu: np.ndarray, rate_mot: np.ndarray, config: VehicleConfig) -> Any:
    """(windows, 2) scales of the filter's R and Q: its noises are set at the nominal
    rates; per second they stay the same."""
    return np.stack(
        [rate_imu / config.sensors.imu_rate_hz, config.sensors.motor_rate_hz / rate_mot], axis=1
    )


class TrackAhead:
    """The equivalent-track filter of the window about to close, run ahead by
    :func:`track_ahead` into :attr:`memo` once per window, :data:`AHEAD_S` before its end:
    the close resumes it where its inputs agree (to the bit), so it only filters the rest."""

    def __init__(self) -> None:
        self.memo = FilterMemo()
        self._start = math.nan

    def due(self, start: float, last: float, window_s: float) -> bool:
        """Whether to run the window starting at ``start`` [s] now, both streams having
        reached ``last`` [s]."""
        return start != self._start and last >= start + window_s - AHEAD_S

    def run(
        self,
        imu: np.ndarray,
        motors: np.ndarray,
        start: float,
        window_s: float,
        rates: list[float],
        config: VehicleConfig,
        settings: WindowSettings,
    ) -> None:
        """:func:`track_ahead` of that window (``rates``: the measured IMU and motor rates
        at its end [Hz], NaN while unmeasured)."""
        self._start = start
        nominal = (config.sensors.imu_rate_hz, config.sensors.motor_rate_hz)
        r = tuple(x if math.isfinite(x) else float(n) for x, n in zip(rates, nominal, strict=True))
        track_ahead(
            self.memo, imu, motors, start, window_s=window_s, rates=r, config=config,
            settings=settings,
        )  # fmt: skip


def track_ahead(
    memo: FilterMemo,
    imu: np.ndarray,
    motors: np.ndarray,
    start: float,
    *,
    window_s: float,
    rates: tuple[float, float],
    config: VehicleConfig,
    settings: WindowSettings,
) -> None:
    """Run the equivalent-track filter of the window starting at ``start`` [s] ahead, on
    the samples it has so far (``imu`` (7, n) and ``motors`` (5, n): the extractor's
    buffers, t first), as :func:`motor_window` and :func:`track_groups` will at its close
    (``rates``: the IMU and motor rates [Hz] it will be judged at), into ``memo``; skipped
    when under a quarter of its IMU samples so far turn (it would hardly need the filter)."""
    ti, tm = imu[0], motors[0]
    a, b = np.searchsorted(ti, [start, start + window_s]).tolist()
    c, d = np.searchsorted(tm, [start, start + window_s]).tolist()
    gz = imu[6, a:b]
    if b - a < 2 or d - c < 2:
        return
    if np.count_nonzero(np.abs(gz) >= config.segmentation.turn_rate_rad_s) < 0.25 * (b - a):
        return
    t, vl, vr = motors[0, c:d], motors[3, c:d], motors[4, c:d]
    yaw = np.interp(t, ti[a:b], gz)
    codes = segment(t, vl, vr, yaw, config=config.segmentation, as_codes=True)
    key = _noise_scales(np.array([rates[0]]), np.array([rates[1]]), config)[0]
    x0 = 1.0 / config.vehicle.gauge_m
    dv = vr - vl
    sel = (codes == _TURN) & np.isfinite(yaw) & np.isfinite(dv)
    memo.run(
        yaw[sel], dv[sel], Q=settings.ekf_q * float(key[1]), R=settings.ekf_r * float(key[0]),
        x0=x0, P0=(settings.ekf_p0_rel * x0) ** 2,
    )  # fmt: skip


def current_psd(
    currents: np.ndarray,
    i0: np.ndarray,
    n: np.ndarray,
    fs: np.ndarray,
    rows: np.ndarray,
    out: dict[str, Any],
    *,
    config: VehicleConfig,
    t: np.ndarray | None = None,
    spectra: SegmentSpectra | None = None,
) -> None:
    """Current PSD amplitude of the windows ``rows``, one Welch call per window length.

    ``currents`` holds the left and right motor currents (2, samples) [A], ``i0`` / ``n``
    each window's first sample and sample count, ``fs`` its rate [Hz]; ``t`` the sample
    times [s] and ``spectra`` the stream's Welch segments kept between calls (optional).

    Rate-normalised: the band power of the current over (0, fs/2] divided by the nominal
    bandwidth ``sensors.motor_rate_hz / 2`` instead of the measured one. At the nominal
    rate this is seed 002's mean PSD level; at another rate a current band-limited below
    both Nyquist frequencies gives the same figure (the plain mean density would scale as
    1/fs: +3 dB at half the rate).
    """
    seg = config.features.welch_segment_s
    if rows.size == 1:  # one window (the live loop): its shape, no grouping
        w = int(rows[0])
        groups = [(rows, (int(n[w]), int(min(round(seg * fs[w]), n[w]))))]
    else:
        nperseg = np.minimum(np.round(seg * fs[rows]).astype(int), n[rows])
        keys = np.stack([n[rows], nperseg], axis=1)
        groups = [(g, keys[np.searchsorted(rows, g[0])]) for g in group_rows(rows, keys)]
    for sel, key in groups:
        # fs = 1: the mean density per unit of normalised frequency, i.e. the band power
        # over fs/2; per Hz of the nominal band, -10 log10(nominal rate) dB. The windows'
        # shared Welch segments are transformed once (current_psd_db's values, per window).
        _, P = welch_psd_windows(
            currents, i0[sel], length=int(key[0]), fs=1.0, nperseg=int(key[1]), t=t,
            spectra=spectra,
        )  # fmt: skip
        db = psd_level_db(P[0], P[1])
        out["current_psd_db"][sel] = db - 10.0 * np.log10(config.sensors.motor_rate_hz)


def _equivalent_track(
    rows: list[int],
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    gauge: float,
    settings: WindowSettings,
    r_scale: float = 1.0,
    q_scale: float = 1.0,
    memo: FilterMemo | None = None,
) -> None:
    """One scalar filter per turning window, all run in lock step on a padded 2-D array.

    ``R = ekf_r * r_scale`` and ``Q = ekf_q * q_scale``: the settings hold at the nominal
    rates; the yaw-rate noise variance of white noise grows with the IMU rate (its
    bandwidth), the random-walk variance per sample shrinks with the motor rate.
    """
    width = max(d[0].size for d in data)
    z = np.zeros((len(rows), width))
    H = np.zeros_like(z)
    mask = np.zeros(z.shape, dtype=bool)
    for r, (yaw, dv, turn) in enumerate(data):
        z[r, : yaw.size], H[r, : dv.size], mask[r, : turn.size] = yaw, dv, turn
    x0 = 1.0 / gauge
    b_s, var = estimate_equivalent_track(
        z,
        H,
        turning_mask=mask,
        Q=settings.ekf_q * q_scale,
        R=settings.ekf_r * r_scale,
        x0=x0,
        P0=(settings.ekf_p0_rel * x0) ** 2,
        memo=memo,
    )
    # B_s <= 0 means the yaw rate opposes the track-speed difference: an axis or side
    # convention mismatch (or sliding), not a track width. NaN, with the reason.
    bad = ~(b_s > 0)
    out["equivalent_track"][rows] = np.where(bad, np.nan, b_s)
    out["equivalent_track_var"][rows] = np.where(bad, np.nan, var)
    for r, is_bad in zip(rows, bad, strict=True):
        if is_bad:
            notes[r].append("equivalent_track:non_positive")


def pitch_frequency(
    motors: Mapping[str, np.ndarray], i0: np.ndarray, i1: np.ndarray, *, config: VehicleConfig
) -> np.ndarray:
    """Track-pitch excitation per window: mean |track speed| / pitch [Hz], NaN off-band.

    The sprocket drives the track links, so this is set by the track speed, not the ground
    speed: slip does not move it.
    """
    sl, sr = motors["speed_left"], motors["speed_right"]
    lo, hi = config.features.fundamental_band_hz
    if i0.size == 1 and i0[0] == 0:
        # one window at the buffer's start (the live loop): the same running sum (less 0),
        # over the window's samples only, on floats
        v = np.abs(0.5 * (sl[: int(i1[0])] + sr[: int(i1[0])]))
        ok = np.isfinite(v)
        n = int(np.count_nonzero(ok))
        f = float(np.cumsum(np.where(ok, v, 0.0))[-1]) / n / config.tracks.pitch_m if n else 0.0
        return np.array([f if n > 0 and lo <= f <= hi else np.nan])
    v = np.abs(0.5 * (sl + sr))
    ok = np.isfinite(v)
    cs = np.concatenate(([0.0], np.cumsum(np.where(ok, v, 0.0))))
    cn = np.concatenate(([0], np.cumsum(ok)))
    n = cn[i1] - cn[i0]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = (cs[i1] - cs[i0]) / n / config.tracks.pitch_m
    return np.where((n > 0) & (f >= lo) & (f <= hi), f, np.nan)
