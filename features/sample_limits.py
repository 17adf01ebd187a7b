"""Bounds beyond which a decoded sample is no measurement: a window holding one is invalid
with the reason ``implausible(COLUMN=VALUE)``, not valid with a mean of 5e299.

The bounds are a factor :data:`ABSURD_FACTOR` beyond what the vehicle or sensor can do, so
only corruption (a bit flip, a wrong scale, a bad decoder) crosses them, never a hard
manoeuvre: the track speeds the motor's no-load speed, the currents its traction limit
(tracksense.plausibility), the IMU the widest full scale of MEMS IMUs (the vehicle file
carries no sensor range).
"""

from __future__ import annotations

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.plausibility import no_load_speed_m_s, traction_current_limit_a

__all__ = ["ABSURD_FACTOR", "implausible_reason", "implausible_samples", "sample_limits"]

ABSURD_FACTOR = 100.0
# Full scales of MEMS IMUs (Xsens MTi: 16 g, 2000 deg/s): 100x that is no vehicle's motion.
IMU_ACC_FULL_SCALE_M_S2 = 16 * 9.80665
IMU_GYRO_FULL_SCALE_RAD_S = np.deg2rad(2000.0)


def sample_limits(config: VehicleConfig, columns: tuple[str, ...]) -> np.ndarray:
    """|value| bound per column (IMU axes ax..gz, or current_* / speed_* of the motors)."""
    speed = ABSURD_FACTOR * no_load_speed_m_s(config)
    current = ABSURD_FACTOR * traction_current_limit_a(config)
    acc = ABSURD_FACTOR * IMU_ACC_FULL_SCALE_M_S2
    gyro = ABSURD_FACTOR * IMU_GYRO_FULL_SCALE_RAD_S
    out = []
    for c in columns:
        if c.startswith("speed"):
            out.append(speed)
        elif c.startswith("current"):
            out.append(current)
        elif c.startswith("a"):
            out.append(acc)
        elif c.startswith("g"):
            out.append(gyro)
        else:
            out.append(np.inf)
    return np.asarray(out, dtype=float)


def implausible_samples(
    data: np.ndarray, limits: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """None when every sample of ``data`` (columns, samples) is within ``limits``; else the
    cumulative count of implausible samples (length samples + 1) and the (columns, samples)
    mask of the values beyond their bound. NaN is not implausible (the NaN check says it)."""
    with np.errstate(invalid="ignore"):
        over = np.abs(data) > limits[:, None]
    bad = over.any(axis=0)
    if not bad.any():
        return None
    return np.concatenate(([0], np.cumsum(bad))), over


def implausible_reason(
    data: np.ndarray, found: tuple[np.ndarray, np.ndarray], a: int, b: int, columns: tuple[str, ...]
) -> str:
    """``implausible(COLUMN=VALUE)`` of the first implausible sample in ``[a, b)``, or ""."""
    cum, over = found
    if cum[b] == cum[a]:
        return ""
    k = int(np.searchsorted(cum, cum[a] + 1)) - 1
    r = int(over[:, k].argmax())
    return f"implausible({columns[r]}={data[r, k]:.3g})"
