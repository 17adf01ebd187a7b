"""Synthetic driving for warming the feature path: no real data, only timing changes.

A live loop computes one window every hop and idles in between; on a quiet machine the
caches its code and data sat in are cold by the next window. :func:`synthetic_drive` makes a
stretch of plausible streams (straight, then turning, with a track-vibration line) at given
rates; :class:`FeatureWarmer` runs the window feature code on one such window, on arrays
made once, and throws the columns away.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.features.window_features import IMU_COLUMNS, MOTOR_COLUMNS, compute_windows
from tracksense.features.window_settings import WindowSettings

__all__ = ["FeatureWarmer", "synthetic_drive"]


def synthetic_drive(
    config: VehicleConfig, span_s: float, turn_s: float, imu_hz: float, motor_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """``span_s`` seconds of driving, straight until ``turn_s`` then turning: the IMU and
    motor streams as (columns, samples) arrays in :data:`IMU_COLUMNS` /
    :data:`MOTOR_COLUMNS` order, times from 0 [s]."""
    ti = np.arange(0.0, span_s, 1.0 / imu_hz)
    tm = np.arange(0.0, span_s, 1.0 / motor_hz)
    rng = np.random.default_rng(0)
    yaw = np.where(tm >= turn_s, 0.5, 0.0)  # rad/s
    v, dv = 0.8, 1.25 * yaw  # m/s (track 1.25 m)
    cur = 20.0 + 5.0 * yaw + rng.normal(0.0, 0.5, (2, tm.size))
    f = 0.25 * config.sensors.imu_rate_hz * rng.uniform(0.05, 0.2)  # a vibration line
    acc = rng.normal(0.0, 0.05, (3, ti.size))
    acc[2] += 9.81 + np.sin(2 * np.pi * f * ti)
    gyro = rng.normal(0.0, 0.01, (3, ti.size))
    gyro[2] += np.interp(ti, tm, yaw)
    return np.vstack([ti, acc, gyro]), np.vstack([tm, cur, v - dv, v + dv])


class FeatureWarmer:
    """One window's features on synthetic data made once (half straight, half turning, so
    every feature family runs), computed and discarded by :meth:`run`.

    Parameters
    ----------
    config : VehicleConfig
    window_s : float
        Window length [s].
    imu_hz, motor_hz : float
        Stream rates [Hz] (the window's sizes follow them).
    settings : WindowSettings, optional
    """

    def __init__(
        self,
        config: VehicleConfig,
        window_s: float,
        imu_hz: float,
        motor_hz: float,
        settings: WindowSettings | None = None,
    ) -> None:
        self.config = config
        self.window_s = float(window_s)
        self.settings = settings or WindowSettings()
        imu, mot = synthetic_drive(config, self.window_s, 0.5 * self.window_s, imu_hz, motor_hz)
        self._streams = {"imu": imu, "motors": mot}
        self._data = {
            "imu": dict(zip(IMU_COLUMNS, imu, strict=True)),
            "motors": dict(zip(MOTOR_COLUMNS, mot, strict=True)),
        }
        self._rates = {"imu": np.array([imu_hz]), "motors": np.array([motor_hz])}
        self._starts = np.zeros(1)

    def run(self) -> dict[str, Any]:
        """The window's feature columns (to be thrown away)."""
        return compute_windows(
            self._data["imu"],
            self._data["motors"],
            self._starts,
            config=self.config,
            window_s=self.window_s,
            settings=self.settings,
            rates_hz=self._rates,
            streams=self._streams,
        )
