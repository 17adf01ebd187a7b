"""Small signal helpers of the simulator: a 2nd-order low-pass, coloured noise in time and
in distance, and a smooth sign (numpy / scipy.signal; no simulator state)."""

from __future__ import annotations

import numpy as np

from tracksense.pipeline.simulate.world import F64

__all__ = ["colored_noise", "lowpass2", "patch_field", "smooth_sign"]


def lowpass2(x: F64, *, f_hz: float, zeta: float, fs: float) -> F64:
    """Unit-gain 2nd-order low-pass w^2 / (s^2 + 2 zeta w s + w^2), bilinear, zero initial."""
    from scipy import signal

    w = 2.0 * np.pi * f_hz
    b, a = signal.bilinear([w * w], [1.0, 2.0 * zeta * w, w * w], fs=fs)
    return signal.lfilter(b, a, x)


def colored_noise(rng: np.random.Generator, n: int, *, f_hz: float, fs: float) -> F64:
    """Unit-variance noise low-passed at ``f_hz`` (1st-order AR)."""
    from scipy import signal

    rho = np.exp(-2.0 * np.pi * f_hz / fs)
    y = signal.lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], rng.standard_normal(n))
    return y


def patch_field(distance: F64, length_m: float, rng: np.random.Generator) -> F64:
    """Unit-variance spatial field with correlation length ``length_m`` (AR(1) in distance)."""
    from scipy import signal

    dx = 0.05
    m = int(np.ceil((distance.max() - distance.min()) / dx)) + 2
    rho = np.exp(-dx / length_m)
    f = signal.lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], rng.standard_normal(m))
    f = f / max(float(np.std(f)), 1e-9) if m > 50 else f  # short runs: AR(1) is unit already
    return np.interp(distance, distance.min() + dx * np.arange(m), f)


def smooth_sign(x: F64, x0: float) -> F64:
    return np.tanh(x / x0)
