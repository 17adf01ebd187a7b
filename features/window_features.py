"""The features of a batch of windows, computed from the samples inside each window.

:func:`compute_windows` is the numerical core of :mod:`.windows` (which cuts the streams
into windows, batch or streaming): stream validity, IMU statistics and spectra, current
statistics and spectrum, the equivalent track, mu_R and the per-motion normalisation, all
vectorised over windows of equal length.

Sample rates. Every stream is processed at its measured rate (:mod:`.rates`), so one table
may hold runs recorded at different rates. Which features depend on the rate, measured on a
simulated run against its copy decimated (anti-aliased) to half the IMU and motor rates
(``tests/features/test_rates.py`` asserts the tolerances in brackets):

- rate-free by construction: the means (currents, speeds, yaw rate, attitude, ``acc_x``,
  asymmetry, per-speed and per-motion currents) [0.5 %], mu_R [2e-3], the manoeuvre
  fractions [0.01], the equivalent track [1 %]; the harmonic frequencies [0.05 Hz];
  PSD levels, a density per Hz at the fixed resolution ``1 / welch_segment_s`` (the Welch
  segment is ``welch_segment_s`` seconds at any rate) [0.5 dB]; band powers, the integral
  of that density [0.5 dB] for a band below both Nyquist frequencies (a band above the
  measured Nyquist is NaN, and near it the slower sensor's anti-alias filter rolls off);
- normalised here: ``current_psd_db``, the current's power over its band per Hz of the
  *nominal* band (:func:`_current_psd`; the plain mean density would gain 3 dB at half the
  rate) [2 dB: what remains is the current's power above the slower Nyquist], and
  ``equivalent_track_var``, whose filter noises are set per second at any rate
  (:func:`_equivalent_track`) [2 %];
- rate-dependent, not normalised: statistics over all samples of a noisy signal, which
  integrate its spectrum up to the Nyquist frequency: the ``*_std`` of the IMU axes and
  their per-motion forms (an axis whose white noise dominates loses 1/sqrt(2) of it at half
  the rate; measured median -10 % for ``ax_std``, -7 % for ``gz_std``, 0.1 % for
  ``acc_z_std`` whose vibration lies in band), ``yaw_rate_abs_mean`` (rectified noise,
  -7 %), and the current shape statistics (:func:`~.currents.current_stats`: std -2.5 %,
  peak rate, peak height, crest, skew, kurtosis count samples). Nothing in one recording
  tells what a slower sensor would have kept; compare them across rates with care, or use
  the band powers, which carry the same information per band.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.features.currents import CURRENT_STATS, current_stats
from tracksense.features.equivalent_track import estimate_equivalent_track
from tracksense.features.resistance import low_pass, motion_resistance, tilt_from_gravity
from tracksense.features.segmentation import (
    MANEUVERS,
    STOPPED,
    STRAIGHT,
    TURNING,
    majority,
    segment,
)
from tracksense.features.spectra import (
    band_power_db,
    current_psd_db,
    harmonics_from_psd,
    welch_psd,
)
from tracksense.features.table import (
    ACC_BANDS_HZ,
    CONTRACT_COLUMNS,
    HARMONIC_ORDERS,
    IMU_AXES,
    IMU_BANDS_HZ,
    band_column,
)

__all__ = ["IMU_COLUMNS", "MOTOR_COLUMNS", "WindowSettings", "compute_windows"]

IMU_COLUMNS = ("t", *IMU_AXES)
MOTOR_COLUMNS = ("t", "current_left", "current_right", "speed_left", "speed_right")
_TURN = MANEUVERS.index(TURNING)
_STRAIGHT = MANEUVERS.index(STRAIGHT)
_STOP = MANEUVERS.index(STOPPED)

# Windows per vectorised Welch call.
_CHUNK = 128
# Up to this many windows, all IMU axes go through one Welch call (see _imu_features).
_STACK_WINDOWS = 8


@dataclass(frozen=True)
class WindowSettings:
    """Algorithm settings of the window extractor (not vehicle constants).

    Attributes
    ----------
    min_turn_fraction : float
        Fraction of motor samples labelled turning needed for the equivalent track [-].
    min_straight_fraction : float
        Fraction of straight samples needed for mu_R [-].
    min_moving_fraction : float
        Fraction of non-stopped samples needed for the current statistics [-].
    ekf_q : float
        Equivalent-track random-walk variance per turning sample at the nominal motor rate
        [1/m^2] (scaled by nominal / measured rate: a variance per second).
    ekf_r : float
        Yaw-rate noise variance at the nominal IMU rate [(rad/s)^2] (scaled by measured /
        nominal rate: white noise of a given density).
    ekf_p0_rel : float
        Prior standard deviation of ``1/B_s`` relative to ``1/gauge`` [-].
    peak_prominence_std : float
        Current-peak prominence in standard deviations [-].
    gap_periods : float
        A gap is tolerated up to this many median sample periods (low-rate streams) [-].
    min_spectral_samples : int
        Fewest samples for any spectrum [samples].
    motion_floor_m_s : float
        v0 of the per-motion normalisation, keeps standstill windows finite [m/s].
    """

    min_turn_fraction: float = 0.5
    min_straight_fraction: float = 0.5
    min_moving_fraction: float = 0.5
    ekf_q: float = 1e-8
    ekf_r: float = 1e-3
    ekf_p0_rel: float = 0.5
    peak_prominence_std: float = 1.0
    gap_periods: float = 2.5
    min_spectral_samples: int = 8
    motion_floor_m_s: float = 0.05


_HARM_COLS = [(f"acc_h{k}_hz", f"acc_h{k}_db") for k in HARMONIC_ORDERS]
_ACC_BP_COLS = [band_column("acc", b) for b in ACC_BANDS_HZ]
_IMU_BP_COLS = {a: [band_column(f"imu_{a}", b) for b in IMU_BANDS_HZ] for a in IMU_AXES}
_STD_COLS = {a: ("acc_z_std" if a == "az" else f"{a}_std") for a in IMU_AXES}


def _groups(rows: np.ndarray, keys: np.ndarray) -> list[np.ndarray]:
    """``rows`` (sorted) grouped by equal ``keys`` rows, in key order (``np.unique``; one
    group without it when all are equal, as in a live window)."""
    if (keys == keys[0]).all():
        return [rows]
    return [rows[(keys == key).all(axis=1)] for key in np.unique(keys, axis=0)]


def _stream_checks(
    t: np.ndarray,
    data: np.ndarray,
    i0: np.ndarray,
    i1: np.ndarray,
    starts: np.ndarray,
    *,
    window_s: float,
    rate_hz: np.ndarray,
    config: VehicleConfig,
    settings: WindowSettings,
) -> tuple[list[str], np.ndarray]:
    """Per-window reason ("" if fine) and sample rate [Hz] of one stream.

    ``rate_hz`` (per window) is the stream's measured rate that sets the sample count a
    window needs; the returned rate is the window's own (its median interval).
    """
    need = rate_hz * window_s * config.features.min_valid_fraction
    bad_row = ~np.isfinite(data).all(axis=0)
    nan_cum = np.concatenate(([0], np.cumsum(bad_row)))
    reasons: list[str] = []
    fs = np.full(starts.size, np.nan)
    for w in range(starts.size):
        a, b = int(i0[w]), int(i1[w])
        n = b - a
        if n < max(need[w], 2):
            reasons.append(f"too_few_samples({n})")
            continue
        tw = t[a:b]
        dt = np.diff(tw)
        period = float(np.median(dt))
        fs[w] = 1.0 / period
        edge = max(tw[0] - starts[w], starts[w] + window_s - tw[-1])
        gap = max(float(dt.max()), float(edge))
        limit = max(config.features.max_gap_s, settings.gap_periods * period)
        if gap > limit:
            reasons.append(f"gap({gap:.3g}s)")
        elif nan_cum[b] - nan_cum[a]:
            reasons.append("nan")
        else:
            reasons.append("")
    return reasons, fs


def _imu_features(
    imu: Mapping[str, np.ndarray],
    i0: np.ndarray,
    n: np.ndarray,
    fs: np.ndarray,
    rows: np.ndarray,
    out: dict[str, np.ndarray],
    *,
    config: VehicleConfig,
    base_hz: np.ndarray,
) -> None:
    """IMU features of the windows ``rows``, vectorised over windows of equal length.

    ``base_hz`` (per window) is the track-pitch excitation whose odd harmonics are searched.

    Welch is run with ``fs = 1`` and rescaled per window (``f * fs``, ``Pxx / fs``), so that
    windows whose sample rates differ by timing jitter still share one call.
    """
    seg = config.features.welch_segment_s
    nperseg = np.minimum(np.round(seg * fs[rows]).astype(int), n[rows])
    keys = np.stack([n[rows], nperseg], axis=1)
    groups = _groups(rows, keys)
    # Chunks of windows keep the stacked copies small enough for the cache.
    for sel in (g[i : i + _CHUNK] for g in groups for i in range(0, g.size, _CHUNK)):
        length = int(n[sel[0]])
        nps = int(min(round(seg * fs[sel[0]]), length))
        idx = i0[sel][:, None] + np.arange(length)
        fsel = fs[sel]
        means = {}
        X = [imu[axis][idx] for axis in IMU_AXES]  # per axis: (window, sample)
        if len(sel) <= _STACK_WINDOWS:
            # a few windows (the live loop): one scipy call for all axes, its per-call
            # overhead dominates; for many, the stacked copy would cost more than the calls
            f1, P_all = welch_psd(np.stack(X), fs=1.0, nperseg=nps, axis=-1)
        else:
            per_axis = [welch_psd(x, fs=1.0, nperseg=nps, axis=-1) for x in X]
            f1, P_all = per_axis[0][0], np.stack([P for _, P in per_axis])
        f = f1[None, :] * fsel[:, None]
        P_all /= fsel[:, None]
        # every axis's bands in one call (axis, window, band)
        bp_all = band_power_db(f, P_all, bands=IMU_BANDS_HZ, fs=fsel)
        for k, axis in enumerate(IMU_AXES):
            x = X[k]
            means[axis] = x.mean(axis=-1)
            out[_STD_COLS[axis]][sel] = x.std(axis=-1)
            if axis == "gz":
                out["yaw_rate_abs_mean"][sel] = np.abs(x).mean(axis=-1)
            Pxx = P_all[k]
            for j, c in enumerate(_IMU_BP_COLS[axis]):
                out[c][sel] = bp_all[k, :, j]
            if axis != "az":
                continue
            bp = band_power_db(f, Pxx, bands=ACC_BANDS_HZ, fs=fsel)
            for j, c in enumerate(_ACC_BP_COLS):
                out[c][sel] = bp[:, j]
            hz, db = harmonics_from_psd(
                f,
                Pxx,
                fs=fsel,
                band=config.features.fundamental_band_hz,
                orders=HARMONIC_ORDERS,
                base_hz=base_hz[sel],
            )
            for j, (ch, cd) in enumerate(_HARM_COLS):
                out[ch][sel] = hz[:, j]
                out[cd][sel] = db[:, j]
        # Attitude of the window from its mean specific force (the strongest low pass).
        out["pitch_mean"][sel], out["roll_mean"][sel] = tilt_from_gravity(
            means["ax"], means["ay"], means["az"]
        )
        out["acc_x_mean"][sel], out["yaw_rate_mean"][sel] = means["ax"], means["gz"]


def compute_windows(
    imu: Mapping[str, np.ndarray],
    motors: Mapping[str, np.ndarray],
    starts: np.ndarray,
    *,
    config: VehicleConfig,
    window_s: float,
    settings: WindowSettings,
    recording: str = "",
    label: str = "",
    rates_hz: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Feature columns of the windows starting at ``starts`` (the shared core).

    ``imu`` and ``motors`` map the :data:`IMU_COLUMNS` / :data:`MOTOR_COLUMNS` names to 1-D
    arrays with strictly increasing ``t`` [s]. ``rates_hz`` maps ``"imu"`` and ``"motors"``
    to each window's measured stream rate [Hz] (see :mod:`.rates`); where it is missing or
    NaN, the nominal rate of ``config.sensors``. Returns a dict of column arrays in
    :data:`~tracksense.features.table.CONTRACT_COLUMNS`.
    """
    nw = starts.size
    out = _empty_columns(starts, window_s, recording=recording, label=label)
    # 1. the samples of each window, and each stream's validity
    ends = starts + window_s
    s = _Spans(
        imu_data=np.stack([imu[a] for a in IMU_AXES]),
        mot_data=np.stack([motors[c] for c in MOTOR_COLUMNS[1:]]),
        ii0=np.searchsorted(imu["t"], starts),
        ii1=np.searchsorted(imu["t"], ends),
        mi0=np.searchsorted(motors["t"], starts),
        mi1=np.searchsorted(motors["t"], ends),
        rate_imu=_rates(rates_hz, "imu", config.sensors.imu_rate_hz, nw),
        rate_mot=_rates(rates_hz, "motors", config.sensors.motor_rate_hz, nw),
    )
    out["n_imu"], out["n_motor"] = (
        (s.ii1 - s.ii0).astype(np.int64),
        (s.mi1 - s.mi0).astype(np.int64),
    )
    checks = [
        _stream_checks(t, data, i0, i1, starts, window_s=window_s, rate_hz=rate, config=config,
                       settings=settings)
        for t, data, i0, i1, rate in (
            (imu["t"], s.imu_data, s.ii0, s.ii1, s.rate_imu),
            (motors["t"], s.mot_data, s.mi0, s.mi1, s.rate_mot),
        )
    ]  # fmt: skip
    (imu_why, s.fs_imu), (mot_why, s.fs_mot) = checks
    s.imu_ok = np.array([not r for r in imu_why], dtype=bool)
    s.mot_ok = np.array([not r for r in mot_why], dtype=bool)
    notes: list[list[str]] = [[] for _ in range(nw)]
    # 2. IMU statistics, spectra and harmonics
    _imu_stage(imu, motors, s, out, notes, config=config, settings=settings)
    # 3. per window: motion, segmentation, current statistics, mu_R; EKF inputs collected
    psd_rows: list[int] = []
    ekf: list[tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
    for w in np.flatnonzero(s.mot_ok).tolist():
        psd, ekf_in = _motor_window(w, imu["t"], motors["t"], s, out, notes[w], config, settings)
        if psd:
            psd_rows.append(w)
        if ekf_in is not None:
            ekf.append((w, ekf_in))
    # 4. current PSD and equivalent track, vectorised over the windows that have them
    if psd_rows:
        _current_psd(motors, s.mi0, s.mi1 - s.mi0, s.fs_mot, np.array(psd_rows), out, config=config)
    if ekf:
        _track_groups(ekf, s, out, notes, config=config, settings=settings)
    # 5. per-motion normalisation and the reasons
    _normalised(out, gauge=config.vehicle.gauge_m, floor=settings.motion_floor_m_s)
    out["valid"] = s.imu_ok & s.mot_ok
    out["invalid_reason"] = [
        ";".join(x for x in (f"imu:{r}" if r else "", f"motors:{q}" if q else "") if x)
        for r, q in zip(imu_why, mot_why, strict=True)
    ]
    out["nan_reasons"] = [";".join(n) for n in notes]
    return out


@dataclass
class _Spans:
    """Per-window sample spans and stream state shared by the stages of compute_windows."""

    imu_data: np.ndarray  # (6, n) IMU axes
    mot_data: np.ndarray  # (4, n) currents and track speeds
    ii0: np.ndarray  # first / one-past-last IMU sample of each window
    ii1: np.ndarray
    mi0: np.ndarray  # the same for the motors
    mi1: np.ndarray
    rate_imu: np.ndarray  # measured stream rates per window [Hz]
    rate_mot: np.ndarray
    fs_imu: np.ndarray = field(default_factory=lambda: np.zeros(0))  # windows' own rates
    fs_mot: np.ndarray = field(default_factory=lambda: np.zeros(0))
    imu_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    mot_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def _empty_columns(
    starts: np.ndarray, window_s: float, *, recording: str, label: str
) -> dict[str, Any]:
    """Every contract column of ``starts.size`` windows, numeric ones NaN (rows of one
    array: one allocation instead of one per column)."""
    nw = starts.size
    block = np.full((len(CONTRACT_COLUMNS), nw), np.nan)
    out: dict[str, Any] = dict(zip(CONTRACT_COLUMNS, block, strict=True))
    out.update(
        recording=[recording] * nw,
        label=[label] * nw,
        t_start=starts.astype(float),
        t_end=starts + window_s,
        maneuver=["unknown"] * nw,
        valid=np.zeros(nw, bool),
    )
    return out


def _imu_stage(
    imu: Mapping[str, np.ndarray],
    motors: Mapping[str, np.ndarray],
    s: _Spans,
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    config: VehicleConfig,
    settings: WindowSettings,
) -> None:
    """IMU features of the valid windows long enough for a spectrum, and their notes."""
    n_imu = s.ii1 - s.ii0
    spectral = np.flatnonzero(s.imu_ok & (n_imu >= settings.min_spectral_samples))
    if spectral.size:
        base_hz = (
            _pitch_frequency(motors, s.mi0, s.mi1, config=config)
            if config.features.harmonic_base == "track_pitch"
            else np.full(n_imu.size, np.nan)
        )
        _imu_features(imu, s.ii0, n_imu, s.fs_imu, spectral, out, config=config, base_hz=base_hz)
    h1 = out["acc_h1_hz"]
    for w in np.flatnonzero(s.imu_ok):
        if n_imu[w] < settings.min_spectral_samples:
            notes[w].append("imu_features:too_short")
        elif not np.isfinite(h1[w]):
            notes[w].append("acc_h1:no_peak_in_band")
        else:
            above = [f"acc_h{k}" for k in HARMONIC_ORDERS if k * h1[w] >= 0.5 * s.fs_imu[w]]
            if above:
                notes[w].append(f"{','.join(above)}:above_nyquist")


def _motor_window(
    w: int,
    ti: np.ndarray,
    tm: np.ndarray,
    s: _Spans,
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
    out["speed_mean"][w] = np.mean(0.5 * (vl + vr))
    out["dv_mean"][w] = np.mean(vr - vl)
    if imu_ok:
        ti_w = ti[a:b]
        yaw = np.interp(t, ti_w, s.imu_data[5, a:b])
        codes = segment(t, vl, vr, yaw, config=config.segmentation, as_codes=True)
        out["maneuver"][w] = majority(codes)
        moving = float(np.mean(codes != _STOP))
        turning = float(np.mean(codes == _TURN))
        straight_mask = codes == _STRAIGHT
        straight = float(np.mean(straight_mask))
        out["turning_fraction"][w], out["straight_fraction"][w] = turning, straight
    else:
        moving = float(np.mean(np.abs(0.5 * (vl + vr)) >= config.segmentation.stop_speed_m_s))
        turning = straight = np.nan
    psd = False
    if moving >= settings.min_moving_fraction:
        # Magnitudes: turning on the spot drives one side backwards, and the load is
        # what the terrain costs either way (signed currents would cancel).
        stats = current_stats(
            np.abs(il), np.abs(ir), fs=s.fs_mot[w], prominence_std=settings.peak_prominence_std
        )
        for k in CURRENT_STATS:
            out[k][w] = stats[k]
        if not np.isfinite(stats["current_skew"]):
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


def _track_groups(
    ekf: list[tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray]]],
    s: _Spans,
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    config: VehicleConfig,
    settings: WindowSettings,
) -> None:
    """The equivalent track of the turning windows, one lock-step filter per noise scale."""
    rows = [w for w, _ in ekf]
    # the filter's noises are set at the nominal rates; per second they stay the same
    scale = np.stack(
        [
            s.rate_imu[rows] / config.sensors.imu_rate_hz,
            config.sensors.motor_rate_hz / s.rate_mot[rows],
        ],
        axis=1,
    )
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
        )


def _rates(
    rates_hz: Mapping[str, np.ndarray] | None, stream: str, nominal_hz: float, nw: int
) -> np.ndarray:
    """Per-window measured rate of a stream [Hz], the nominal one where unknown."""
    if rates_hz is None or stream not in rates_hz:
        return np.full(nw, float(nominal_hz))
    r = np.asarray(rates_hz[stream], dtype=float)
    return np.where(np.isfinite(r), r, nominal_hz)


def _current_psd(
    motors: Mapping[str, np.ndarray],
    i0: np.ndarray,
    n: np.ndarray,
    fs: np.ndarray,
    rows: np.ndarray,
    out: dict[str, Any],
    *,
    config: VehicleConfig,
) -> None:
    """Current PSD amplitude of the windows ``rows``, one Welch call per window length.

    Rate-normalised: the band power of the current over (0, fs/2] divided by the nominal
    bandwidth ``sensors.motor_rate_hz / 2`` instead of the measured one. At the nominal
    rate this is seed 002's mean PSD level; at another rate a current band-limited below
    both Nyquist frequencies gives the same figure (the plain mean density would scale as
    1/fs: +3 dB at half the rate).
    """
    nperseg = np.minimum(np.round(config.features.welch_segment_s * fs[rows]).astype(int), n[rows])
    keys = np.stack([n[rows], nperseg], axis=1)
    for sel in _groups(rows, keys):
        key = keys[np.searchsorted(rows, sel[0])]
        idx = i0[sel][:, None] + np.arange(int(key[0]))
        # fs = 1: the mean density per unit of normalised frequency, i.e. the band power
        # over fs/2; per Hz of the nominal band, -10 log10(nominal rate) dB.
        db = current_psd_db(
            motors["current_left"][idx], motors["current_right"][idx], fs=1.0, nperseg=int(key[1])
        )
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
    )
    # B_s <= 0 means the yaw rate opposes the track-speed difference: an axis or side
    # convention mismatch (or sliding), not a track width. NaN, with the reason.
    bad = ~(b_s > 0)
    out["equivalent_track"][rows] = np.where(bad, np.nan, b_s)
    out["equivalent_track_var"][rows] = np.where(bad, np.nan, var)
    for r, is_bad in zip(rows, bad, strict=True):
        if is_bad:
            notes[r].append("equivalent_track:non_positive")


def _pitch_frequency(
    motors: Mapping[str, np.ndarray], i0: np.ndarray, i1: np.ndarray, *, config: VehicleConfig
) -> np.ndarray:
    """Track-pitch excitation per window: mean |track speed| / pitch [Hz], NaN off-band.

    The sprocket drives the track links, so this is set by the track speed, not the ground
    speed: slip does not move it.
    """
    v = np.abs(0.5 * (motors["speed_left"] + motors["speed_right"]))
    ok = np.isfinite(v)
    cs = np.concatenate(([0.0], np.cumsum(np.where(ok, v, 0.0))))
    cn = np.concatenate(([0], np.cumsum(ok)))
    n = cn[i1] - cn[i0]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = (cs[i1] - cs[i0]) / n / config.tracks.pitch_m
    lo, hi = config.features.fundamental_band_hz
    return np.where((n > 0) & (f >= lo) & (f <= hi), f, np.nan)


def _normalised(out: dict[str, Any], *, gauge: float, floor: float) -> None:
    """Features per unit of motion: currents and vibration grow with speed and turn rate.

    motion = |v| + |w_z| B/2 + v0 [m/s] (v0 keeps near-standstill windows finite).
    """
    motion = np.abs(out["speed_mean"]) + np.abs(out["yaw_rate_abs_mean"]) * gauge / 2 + floor
    out["current_per_speed"] = out["current_mean"] / (np.abs(out["speed_mean"]) + floor)
    out["current_per_motion"] = out["current_mean"] / motion
    out["acc_z_std_per_motion"] = out["acc_z_std"] / motion
    out["gz_std_per_motion"] = out["gz_std"] / motion
    shift = 20 * np.log10(motion)
    for band in IMU_BANDS_HZ:
        name = band_column("imu_az", band)
        out[f"{name}_per_motion"] = out[name] - shift
