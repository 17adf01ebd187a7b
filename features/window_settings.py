"""The window extractor's settings and the per-window spans its stages share.

:class:`WindowSettings` holds the algorithm settings of :func:`~.window_features.compute_windows`
(not vehicle constants); :class:`Spans` the sample spans and stream state that its IMU
stage (window_features.py) and motor stages (motor_window.py) read; :func:`group_rows`
groups windows of equal shape for one vectorised call.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Spans", "WindowSettings", "group_rows"]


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


@dataclass
class Spans:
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


def group_rows(rows: np.ndarray, keys: np.ndarray) -> list[np.ndarray]:
    """``rows`` (sorted) grouped by equal ``keys`` rows, in key order (``np.unique``; one
    group without it when all are equal, as in a live window)."""
    if (keys == keys[0]).all():
        return [rows]
    return [rows[(keys == key).all(axis=1)] for key in np.unique(keys, axis=0)]
