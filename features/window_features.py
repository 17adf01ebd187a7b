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
  *nominal* band (:func:`~.motor_window.current_psd`; the plain mean density would gain
  3 dB at half the rate) [2 dB: what remains is the current's power above the slower Nyquist];
  ``equivalent_track_var``, whose filter noises are set per second at any rate
  (:func:`~.motor_window.track_groups`) [2 %]; and the statistics over the samples of a
  noisy signal, which would integrate its spectrum up to the Nyquist frequency (over the
  samples, measured median -10 % for ``ax_std``, -7 % for ``gz_std`` and
  ``yaw_rate_abs_mean``, -2.5 % for ``current_std``): they are taken on the signal
  band-limited to a physical band of the vehicle file (:mod:`.band_limit`), the same at
  any rate above twice the band. The ``*_std`` of the IMU axes, their per-motion forms and
  ``yaw_rate_abs_mean`` in ``[0, features.imu_statistics_hz]`` [1 % in every window,
  measured <= 0.3 %]; the current spread and shape (:func:`~.currents.current_shape`: std,
  peak rate and height, crest, skew, kurtosis) in ``[0, features.current_statistics_hz]``
  [median window 0.3 % (std, crest), 1 % (peak height), 0.03 (skew, kurtosis), 0.02
  peaks/s; in the window where the vehicle sets off, a current step at its first samples,
  up to 13 % for std and 31 % for skew]. A band at or above a window's Nyquist frequency
  leaves those columns NaN with the reason in ``nan_reasons``
  (``imu_std,yaw_rate_abs_mean:band_above_nyquist``, ``current_std,current_shape:
  band_above_nyquist``; :func:`statistics_band_warning` words it for the stream's
  warning line); the bands travel with the table (:class:`~.table.TableSettings`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.features.band_limit import (
    BAND_EDGE_TOL,
    band_grids,
    band_reaches_nyquist,
    band_terms,
    band_variance,
)
from tracksense.features.currents import CURRENT_SHAPE, current_shape
from tracksense.features.equivalent_track import FilterMemo
from tracksense.features.motor_window import (
    current_psd,
    motor_window,
    pitch_frequency,
    track_groups,
)
from tracksense.features.rates import median
from tracksense.features.resistance import tilt_from_gravity
from tracksense.features.sample_limits import (
    implausible_reason,
    implausible_samples,
    sample_limits,
)
from tracksense.features.spectra import band_power_db, harmonics_from_psd
from tracksense.features.table import (
    ACC_BANDS_HZ,
    CONTRACT_COLUMNS,
    HARMONIC_ORDERS,
    IMU_AXES,
    IMU_BANDS_HZ,
    band_column,
)
from tracksense.features.welch import SegmentSpectra, segment_views, welch_psd_windows
from tracksense.features.window_settings import Spans, WindowSettings, group_rows

__all__ = [
    "IMU_COLUMNS",
    "MOTOR_COLUMNS",
    "compute_windows",
    "statistics_band_warning",
]

IMU_COLUMNS = ("t", *IMU_AXES)
MOTOR_COLUMNS = ("t", "current_left", "current_right", "speed_left", "speed_right")

# Windows per vectorised Welch call.
_CHUNK = 128
# Up to this many windows, all IMU axes go through one Welch call (see _imu_features).
_STACK_WINDOWS = 8


_HARM_HZ_COLS = [f"acc_h{k}_hz" for k in HARMONIC_ORDERS]
_HARM_DB_COLS = [f"acc_h{k}_db" for k in HARMONIC_ORDERS]
_ACC_BP_COLS = [band_column("acc", b) for b in ACC_BANDS_HZ]
_IMU_BP_COLS = {a: [band_column(f"imu_{a}", b) for b in IMU_BANDS_HZ] for a in IMU_AXES}
_STD_COLS = {a: ("acc_z_std" if a == "az" else f"{a}_std") for a in IMU_AXES}
_ALL_BANDS = (*IMU_BANDS_HZ, *ACC_BANDS_HZ)
_AZ, _GZ = IMU_AXES.index("az"), IMU_AXES.index("gz")
# The columns _imu_features fills, in the order of its values
_ROW_COLS = [
    *(_STD_COLS[a] for a in IMU_AXES),
    *(c for a in IMU_AXES for c in _IMU_BP_COLS[a]),
    *_ACC_BP_COLS,
    *_HARM_HZ_COLS,
    *_HARM_DB_COLS,
    "yaw_rate_abs_mean", "pitch_mean", "roll_mean", "acc_x_mean", "yaw_rate_mean",
]  # fmt: skip
# Which columns a statistics band above a stream's Nyquist frequency leaves NaN (the
# per-motion columns follow: their motion term holds the mean |yaw rate|).
_BAND_COLUMNS = {
    "imu": ("imu_statistics_hz", "the IMU *_std and yaw_rate_abs_mean"),
    "motors": ("current_statistics_hz", "current_std and the current shape statistics"),
}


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
    columns: tuple[str, ...],
) -> tuple[list[str], np.ndarray]:
    """Per-window reason ("" if fine) and sample rate [Hz] of one stream.

    ``rate_hz`` (per window) is the stream's measured rate that sets the sample count a
    window needs; the returned rate is the window's own (its median interval). ``columns``
    names the rows of ``data``: a value beyond its bound (:mod:`.sample_limits`) makes the
    window invalid, ``implausible(COLUMN=VALUE)``.
    """
    need = rate_hz * window_s * config.features.min_valid_fraction
    limits = _limits(config, columns)
    # NaN samples before each index, and the implausible ones: none in a clean stream
    # (every value finite and within its bound, one pass: NaN and inf fail the test)
    nan_cum = absurd = None
    if not (np.abs(data) <= limits).all():
        if not np.isfinite(data).all():
            bad_row = ~np.isfinite(data).all(axis=0)
            nan_cum = np.concatenate(([0], np.cumsum(bad_row)))
        absurd = implausible_samples(data, limits[:, 0])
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
        period = median(dt)
        fs[w] = 1.0 / period
        edge = max(tw[0] - starts[w], starts[w] + window_s - tw[-1])
        gap = max(float(dt.max()), float(edge))
        limit = max(config.features.max_gap_s, settings.gap_periods * period)
        if gap > limit:
            reasons.append(f"gap({gap:.3g}s)")
        elif nan_cum is not None and nan_cum[b] - nan_cum[a]:
            reasons.append("nan")
        else:
            why = "" if absurd is None else implausible_reason(data, absurd, a, b, columns)
            reasons.append(why)
    return reasons, fs


_LIMITS: dict[tuple[int, tuple[str, ...]], tuple[VehicleConfig, np.ndarray]] = {}


def _limits(config: VehicleConfig, columns: tuple[str, ...]) -> np.ndarray:
    """(columns, 1) :func:`~.sample_limits.sample_limits` of ``config``, kept per config
    (the same every window)."""
    key = (id(config), columns)
    got = _LIMITS.get(key)
    if got is None or got[0] is not config:
        if len(_LIMITS) > 16:
            _LIMITS.clear()
        got = _LIMITS[key] = (config, sample_limits(config, columns)[:, None])
    return got[1]


def _put(out: dict[str, Any], names: list[str], sel: np.ndarray, values: np.ndarray) -> None:
    """``out[names[j]][sel] = values[:, j]`` (values (windows, names)); one window (the live
    loop) as scalars, which skips a fancy-index assignment per column."""
    if sel.size == 1:
        w = int(sel[0])
        for name, v in zip(names, values[0].tolist(), strict=True):
            out[name][w] = v
        return
    for j, name in enumerate(names):
        out[name][sel] = values[:, j]


def _imu_features(
    data: np.ndarray,
    i0: np.ndarray,
    n: np.ndarray,
    fs: np.ndarray,
    rows: np.ndarray,
    out: dict[str, np.ndarray],
    *,
    config: VehicleConfig,
    base_hz: np.ndarray,
    t: np.ndarray | None = None,
    spectra: SegmentSpectra | None = None,
) -> None:
    """IMU features of the windows ``rows``, vectorised over windows of equal length.

    ``data`` holds the :data:`~.table.IMU_AXES` (6, samples). ``base_hz`` (per window) is
    the track-pitch excitation whose odd harmonics are searched.
    The axes' std and the mean |yaw rate| are those of the axes band-limited to
    ``[0, imu_statistics_hz]`` (:mod:`.band_limit`), so they do not depend on the rate.

    Welch is run with ``fs = 1`` and rescaled per window (``f * fs``, ``Pxx / fs``), so that
    windows whose sample rates differ by timing jitter still share one call; with
    ``spectra`` (and the sample times ``t``), its segments kept from earlier calls are reused.
    """
    seg = config.features.welch_segment_s
    band_hz = config.statistics_hz()[0]
    nperseg = np.minimum(np.round(seg * fs[rows]).astype(int), n[rows])
    keys = np.stack([n[rows], nperseg], axis=1)
    groups = group_rows(rows, keys)
    # Chunks of windows keep the stacked copies small enough for the cache.
    for sel in (g[i : i + _CHUNK] for g in groups for i in range(0, g.size, _CHUNK)):
        length = int(n[sel[0]])
        nps = int(min(round(seg * fs[sel[0]]), length))
        fsel = fs[sel]
        X = segment_views(data, i0[sel], length)  # per axis: (window, sample)
        # every axis and window in one call, the segments that windows share once
        f1, P_all = welch_psd_windows(
            data, i0[sel], length=length, fs=1.0, nperseg=nps, t=t, spectra=spectra
        )
        if len(sel) <= _STACK_WINDOWS:
            # a few windows (the live loop): one scipy call for all axes, its per-call
            # overhead dominates; for many, per axis (the stacked transforms' temporaries
            # would not stay in the cache)
            terms, kk = band_terms(X, fsel, band_hz)
            std_all = np.sqrt(band_variance(terms, kk, length))
            gz_terms = terms[_GZ]
        else:
            std_all = np.empty((len(X), len(sel)))
            for k, x in enumerate(X):
                terms, kk = band_terms(x, fsel, band_hz)
                std_all[k] = np.sqrt(band_variance(terms, kk, length))
                if k == _GZ:
                    gz_terms = terms
        # mean |yaw rate| on the band-limited grid: the rectified noise above the band is out
        yaw_abs = np.full(len(sel), np.nan)
        for r, grid in band_grids(gz_terms, kk, length, exact_length=True):
            yaw_abs[r] = np.abs(grid).mean(axis=-1)
        f = f1[None, :] * fsel[:, None]
        P_all /= fsel[:, None]
        # every axis's bands, and az's acc bands, in one call (axis, window, band): each
        # band's sum is its own slice, so the extra bands change nothing
        bp_all = band_power_db(f, P_all, bands=_ALL_BANDS, fs=fsel)
        hz, db = harmonics_from_psd(
            f,
            P_all[_AZ],
            fs=fsel,
            band=config.features.fundamental_band_hz,
            orders=HARMONIC_ORDERS,
            base_hz=base_hz[sel],
        )
        # per axis X[k].mean(axis=-1), all in one reduction (each row's sum alone)
        means = np.add.reduce(X, axis=-1) / length
        # Attitude of the window from its mean specific force (the strongest low pass).
        pitch, roll = tilt_from_gravity(means[0], means[1], means[2])
        nb = len(IMU_BANDS_HZ)
        # (window, column) values of _ROW_COLS, put in one pass
        values = np.concatenate(
            (
                std_all.T,
                bp_all[:, :, :nb].transpose(1, 0, 2).reshape(len(sel), -1),
                bp_all[_AZ][:, nb:],
                hz,
                db,
                np.stack((yaw_abs, pitch, roll, means[0], means[_GZ]), axis=1),
            ),
            axis=1,
        )
        _put(out, _ROW_COLS, sel, values)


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
    spectra: Mapping[str, SegmentSpectra] | None = None,
    streams: Mapping[str, np.ndarray] | None = None,
    track_memo: FilterMemo | None = None,
) -> dict[str, Any]:
    """Feature columns of the windows starting at ``starts`` (the shared core).

    ``imu`` and ``motors`` map the :data:`IMU_COLUMNS` / :data:`MOTOR_COLUMNS` names to 1-D
    arrays with strictly increasing ``t`` [s]. ``rates_hz`` maps ``"imu"`` and ``"motors"``
    to each window's measured stream rate [Hz] (see :mod:`.rates`); where it is missing or
    NaN, the nominal rate of ``config.sensors``. Returns a dict of column arrays in
    :data:`~tracksense.features.table.CONTRACT_COLUMNS`. ``spectra`` maps ``"imu"`` /
    ``"motors"`` to the Welch segment spectra kept for that stream between calls
    (:class:`~.welch.SegmentSpectra`: the same values, computed once). ``streams`` maps
    ``"imu"`` / ``"motors"`` to the (columns, samples) arrays whose rows are ``imu`` and
    ``motors`` in the column orders above (the extractor's buffers): used as they are
    instead of stacked again. ``track_memo``: the equivalent-track filter run ahead for a
    single window (:func:`~.motor_window.track_ahead`), resumed where its inputs agree.
    """
    nw = starts.size
    spectra = spectra or {}
    out = _empty_columns(starts, window_s, recording=recording, label=label)
    # 1. the samples of each window, and each stream's validity
    ends = starts + window_s
    streams = streams or {}
    s = Spans(
        imu_data=streams["imu"][1:] if "imu" in streams else np.stack([imu[a] for a in IMU_AXES]),
        mot_data=(
            streams["motors"][1:]
            if "motors" in streams
            else np.stack([motors[c] for c in MOTOR_COLUMNS[1:]])
        ),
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
                       settings=settings, columns=names)
        for t, data, i0, i1, rate, names in (
            (imu["t"], s.imu_data, s.ii0, s.ii1, s.rate_imu, IMU_AXES),
            (motors["t"], s.mot_data, s.mi0, s.mi1, s.rate_mot, MOTOR_COLUMNS[1:]),
        )
    ]  # fmt: skip
    (imu_why, s.fs_imu), (mot_why, s.fs_mot) = checks
    s.imu_ok = np.array([not r for r in imu_why], dtype=bool)
    s.mot_ok = np.array([not r for r in mot_why], dtype=bool)
    notes: list[list[str]] = [[] for _ in range(nw)]
    # 2. IMU statistics, spectra and harmonics
    _imu_stage(imu, motors, s, out, notes, config=config, settings=settings, spectra=spectra)
    # 3. per window: motion, segmentation, current statistics, mu_R; EKF inputs collected
    psd_rows: list[int] = []
    ekf: list[tuple[int, tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
    for w in np.flatnonzero(s.mot_ok).tolist():
        psd, ekf_in = motor_window(w, imu["t"], motors["t"], s, out, notes[w], config, settings)
        if psd:
            psd_rows.append(w)
        if ekf_in is not None:
            ekf.append((w, ekf_in))
    # 4. current shape, PSD and equivalent track, vectorised over the windows that have them
    _current_shape(s, out, notes, config=config, settings=settings)
    if psd_rows:
        current_psd(
            s.mot_data[:2], s.mi0, s.mi1 - s.mi0, s.fs_mot, np.array(psd_rows), out,
            config=config, t=motors["t"], spectra=spectra.get("motors"),
        )  # fmt: skip
    if ekf:
        track_groups(ekf, s, out, notes, config=config, settings=settings, memo=track_memo)
    # 5. per-motion normalisation and the reasons
    _normalised(out, gauge=config.vehicle.gauge_m, floor=settings.motion_floor_m_s)
    out["valid"] = s.imu_ok & s.mot_ok
    out["invalid_reason"] = [
        ";".join(x for x in (f"imu:{r}" if r else "", f"motors:{q}" if q else "") if x)
        for r, q in zip(imu_why, mot_why, strict=True)
    ]
    out["nan_reasons"] = [";".join(n) for n in notes]
    return out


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
    s: Spans,
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    config: VehicleConfig,
    settings: WindowSettings,
    spectra: Mapping[str, SegmentSpectra],
) -> None:
    """IMU features of the valid windows long enough for a spectrum, and their notes."""
    n_imu = s.ii1 - s.ii0
    spectral = np.flatnonzero(s.imu_ok & (n_imu >= settings.min_spectral_samples))
    if spectral.size:
        base_hz = (
            pitch_frequency(motors, s.mi0, s.mi1, config=config)
            if config.features.harmonic_base == "track_pitch"
            else np.full(n_imu.size, np.nan)
        )
        _imu_features(
            s.imu_data, s.ii0, n_imu, s.fs_imu, spectral, out, config=config, base_hz=base_hz,
            t=imu["t"], spectra=spectra.get("imu"),
        )  # fmt: skip
    h1, std = out["acc_h1_hz"], out["ax_std"]
    for w in np.flatnonzero(s.imu_ok):
        if n_imu[w] < settings.min_spectral_samples:
            notes[w].append("imu_features:too_short")
            continue
        if np.isnan(std[w]):  # the axes are NaN-free in a valid window: the band is above
            notes[w].append("imu_std,yaw_rate_abs_mean:band_above_nyquist")
        if not np.isfinite(h1[w]):
            notes[w].append("acc_h1:no_peak_in_band")
        else:
            above = [f"acc_h{k}" for k in HARMONIC_ORDERS if k * h1[w] >= 0.5 * s.fs_imu[w]]
            if above:
                notes[w].append(f"{','.join(above)}:above_nyquist")


def _current_shape(
    s: Spans,
    out: dict[str, Any],
    notes: list[list[str]],
    *,
    config: VehicleConfig,
    settings: WindowSettings,
) -> None:
    """The current spread and shape of the windows that have current statistics, on the
    current band-limited to ``[0, current_statistics_hz]`` (rate-free; see
    :func:`~.currents.window_current_stats`), vectorised over windows of equal length."""
    rows = np.flatnonzero(s.mot_ok & np.isfinite(out["current_mean"]))
    if not rows.size:
        return
    band_hz = config.statistics_hz()[1]
    n = s.mi1 - s.mi0
    for sel in group_rows(rows, n[rows][:, None]):
        il, ir = segment_views(s.mot_data[:2], s.mi0[sel], int(n[sel[0]]))
        # magnitudes, as the level statistics (motor_window): turning on the spot drives one
        # side backwards
        stats = current_shape(
            0.5 * (np.abs(il) + np.abs(ir)),
            s.fs_mot[sel],
            prominence_std=settings.peak_prominence_std,
            band_hz=band_hz,
        )
        for k in CURRENT_SHAPE:
            out[k][sel] = stats[k]
        for w in sel[np.isnan(stats["current_std"])].tolist():
            notes[w].append("current_std,current_shape:band_above_nyquist")


def statistics_band_warning(config: VehicleConfig, stream: str, rate_hz: float) -> str | None:
    """The clause a stream's rate warning line adds when its statistics band
    (``features.imu_statistics_hz`` for ``"imu"``, ``current_statistics_hz`` for
    ``"motors"``) lies at or above its measured Nyquist frequency, where those statistics
    are NaN (also within :data:`~.band_limit.BAND_EDGE_TOL` below it, where
    :func:`~.band_limit.band_terms` leaves them NaN too); None when the band is below it
    (or the rate unknown).
    """
    key, columns = _BAND_COLUMNS[stream]
    band_hz = config.statistics_hz()[0 if stream == "imu" else 1]
    nyquist = 0.5 * rate_hz
    if not np.isfinite(nyquist) or not band_reaches_nyquist(band_hz, rate_hz):
        return None
    where = (
        f"above its {nyquist:.3g} Hz Nyquist"
        if band_hz >= nyquist
        else f"within {100 * BAND_EDGE_TOL:g} % below its {nyquist:.6g} Hz Nyquist (taken as at it)"
    )
    return f"features.{key} = {band_hz:g} Hz lies {where}: {columns} are NaN"


def _rates(
    rates_hz: Mapping[str, np.ndarray] | None, stream: str, nominal_hz: float, nw: int
) -> np.ndarray:
    """Per-window measured rate of a stream [Hz], the nominal one where unknown."""
    if rates_hz is None or stream not in rates_hz:
        return np.full(nw, float(nominal_hz))
    r = np.asarray(rates_hz[stream], dtype=float)
    return np.where(np.isfinite(r), r, nominal_hz)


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
    for name in _IMU_BP_COLS["az"]:
        out[f"{name}_per_motion"] = out[name] - shift
