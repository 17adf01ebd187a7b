"""The extractor's start-up warm-up: no real data, only timing changes.

:func:`preload` imports what extraction imports lazily and fills its first-call caches;
:func:`warm_window` runs two windows of synthetic driving through a throwaway
:class:`~.windows.StreamingExtractor`, so that a live loop's first real window finds every
feature family's code paths warm. (The warm-up before each window is
:class:`~.window_warm.FeatureWarmer`'s.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.features.spectra import welch_psd
from tracksense.features.window_warm import synthetic_drive
from tracksense.features.windows import StreamingExtractor

__all__ = ["preload", "warm_window"]


def preload() -> None:
    """Import what extraction imports lazily (scipy.signal, scipy.ndimage) and fill its
    first-call caches, so that a live loop's first window does not pay for them."""
    from scipy.ndimage import uniform_filter1d
    from scipy.signal import find_peaks

    x = np.zeros(64)
    welch_psd(x, fs=1.0, nperseg=16)
    find_peaks(x)
    uniform_filter1d(x, 3)


def warm_window(
    config: VehicleConfig, window_s: float | None = None, hop_s: float | None = None
) -> list[dict[str, Any]]:
    """Two windows of synthetic driving at the nominal rates (straight, then turning, with
    track vibration) through a throwaway extractor, so that a live loop's first real window
    finds the code paths of every feature family and scipy's FFT plans and window caches
    warm at its sizes. Their rows; only timing changes."""
    ex = StreamingExtractor(config, window_s, hop_s, on_warning=lambda _line: None)
    # the first window mostly straight (mu_R), the second mostly turning (equivalent track)
    imu, mot = synthetic_drive(
        config,
        ex.window_s + 2.0 * ex.hop_s,
        ex.window_s - 0.6 * ex.hop_s,
        config.sensors.imu_rate_hz,
        config.sensors.motor_rate_hz,
    )
    rows = ex.push_motors(*mot)
    rows += ex.push_imu(*imu)
    return rows + ex.flush()
