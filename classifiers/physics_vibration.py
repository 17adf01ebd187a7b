"""The vibration channel of the physics hypotheses: the track-pitch (or lug-pass) lines
through the hull's bounce mode on a terrain, and the PSD peak of the fundamental band the
features measure (``acc_h1_db``). Part of the forward model of terramechanics.py (which
re-exports it); a hypothesis's ``vib_*`` fields are its parameters.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.config import VehicleConfig

if TYPE_CHECKING:
    from tracksense.classifiers.terramechanics import Hypothesis

__all__ = [
    "VIB_ORDERS",
    "VIB_RANGES",
    "excitation_band_columns",
    "harmonic_level",
    "mode_gain_db",
]

VIB_ORDERS = (1, 3, 5, 7)
# Edge of the fundamental band in the PSD peak search, relative: a window's speed wanders a
# few per cent, so a harmonic at the band edge is in it for part of the window.
_BAND_EDGE_REL = 0.04


# Hull bounce mode on a terrain: literature-free, so broad ranges around the suspension's
# few-Hz-to-tens-of-Hz band (seed 002 eqs. 19-20); the prior damping of a soil contact.
VIB_RANGES = {"vib_fc": (4.0, 30.0), "vib_zeta": (0.03, 0.7)}


def mode_gain_db(f: Any, fc: float, zeta: float) -> Any:
    """|H| [dB] of a force on the hull through its bounce mode, H = s^2 / (s^2 + 2 zeta
    w_c s + w_c^2): the track-pitch excitation at ``f`` [Hz] seen as hull acceleration."""
    f = np.asarray(f, dtype=float)
    mag = f**2 / np.sqrt((fc**2 - f**2) ** 2 + (2.0 * zeta * fc * f) ** 2 + 1e-12)
    return 20.0 * np.log10(np.maximum(mag, 1e-12))


def _in_band(f: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """Share of a line at ``f`` [Hz] inside the peak-search band (soft edges)."""
    lo, hi = band
    with np.errstate(over="ignore"):
        # a band from 0 Hz has no lower edge (the config allows it)
        up = 1.0 if lo <= 0.0 else 1.0 / (1.0 + np.exp(-(f - lo) / (_BAND_EDGE_REL * lo)))
        down = 1.0 / (1.0 + np.exp(-(hi - f) / (_BAND_EDGE_REL * hi)))
    return up * down


def harmonic_level(h: Hypothesis, s: Any, tau: Any, vehicle: VehicleConfig) -> Any:
    """Level [dB] of the acceleration PSD's peak in the fundamental band (``acc_h1_db``) at
    the operating point (s, tau).

    The links strike at ``f_k = k v / pitch`` (k = 1, 3, 5, 7) with an amplitude ~ v
    (chordal excitation, seed 002 eqs. 19-20), each through the hull's bounce mode on the
    terrain: ``L_k = vib_db + d_k + vib_exponent 10 log10(v / V_REF) + |H(f_k)| - |H(k
    f_ref)|`` [dB], ``d_1 = 0`` and ``d_3..7 = vib_harmonics_db`` (table 4), plus
    ``vib_turn`` at a pivot. The feature is the highest PSD bin in the vehicle's
    ``fundamental_band_hz``: the strongest line inside it. Below ``band[0] pitch``
    the first harmonic leaves the band and the 3rd (then the 5th) is the peak measured,
    about 10 dB under the 1st, not the 1st extrapolated down the mode's skirt (40 dB per
    decade more). The exponent is held at 2 by a prior; the data move it where the soil
    damps or the roughness adds.
    """
    from tracksense.classifiers.operating_point import V_REF

    s = np.asarray(s, dtype=float)
    v = V_REF * 10.0 ** (s / 10.0)  # the tracks' mean ground speed [m/s]
    f1 = v / vehicle.tracks.pitch_m
    f_ref = V_REF / vehicle.tracks.pitch_m
    band = tuple(vehicle.features.fundamental_band_hz)
    power = np.zeros_like(f1)
    for k, d_k in zip(VIB_ORDERS, (0.0, *h.vib_harmonics_db), strict=True):
        gain = mode_gain_db(k * f1, h.vib_fc, h.vib_zeta) - mode_gain_db(
            k * f_ref, h.vib_fc, h.vib_zeta
        )
        line = _in_band(k * f1, band) * 10.0 ** ((d_k + gain) / 10.0)
        power = np.maximum(power, line)  # the peak bin: the strongest line in the band
    with np.errstate(divide="ignore"):
        shape = 10.0 * np.log10(np.maximum(power, 1e-30))
    # no line in the band at all (a crawl): the first harmonic's skirt, not -300 dB
    skirt = mode_gain_db(f1, h.vib_fc, h.vib_zeta) - mode_gain_db(f_ref, h.vib_fc, h.vib_zeta)
    shape = np.maximum(shape, skirt)
    return h.vib_db + h.vib_exponent * s + shape + h.vib_turn * np.asarray(tau, dtype=float)


# band-power columns of the IMU axes (features/spectral: imu_<axis>_bp_<lo>_<hi>_db, "p" = ".")
_BAND_COLUMN = re.compile(r"^imu_(ax|ay|az|gx|gy|gz)_bp_([0-9p]+)_([0-9p]+)_db$")


def excitation_band_columns(columns: Any, band: tuple[float, float]) -> list[str]:
    """IMU band-power columns whose band's geometric centre lies in ``band`` [Hz].

    The fundamental band is where the track links or tyre lugs strike the ground at the
    vehicle's speeds (``k v / pitch``); the terrain's roughness and stiffness show there
    on every axis of a vehicle whose body is sprung only by its tyres or its road wheels.
    A log-spaced band is in it when its geometric centre is.
    """
    out = []
    for c in map(str, columns):
        m = _BAND_COLUMN.match(c)
        if m is None:
            continue
        lo, hi = (float(v.replace("p", ".")) for v in m.group(2, 3))
        centre = float(np.sqrt(lo * hi))
        if band[0] <= centre <= band[1]:
            out.append(c)
    return out
