"""Operating point of a window and observables conditioned on it.

Vibration and current-ripple levels are not terrain constants: the track links strike the
ground at ``f = v_track / pitch``, so the excitation frequency and the energy per second
both grow with track speed, and a skid turn adds lateral scrubbing of the track over the
ground. A terrain model that ignores the operating point spreads one class over the whole
speed range and overlaps its neighbours.

Two regressors describe the operating point, both computed from the window's inputs:

- ``s = 10 log10(v_track / V_REF)`` [dB], with ``v_track = (|u_o| + |u_i|) / 2
  = max(|V|, |w_z| B / 2)`` the mean ground speed of the two tracks (``u = V +/- w_z B/2``)
  and ``V_REF`` the speed of Galati & Reina's runs (0.75 m/s, their table 4), so that an
  intercept is the level at the paper's speed. A level whose power spectral density grows
  as a power of speed, ``PSD ~ v^n``, is linear in ``s`` with slope ``n``. In a pivot turn
  (``V = 0``) the tracks still run at ``|w_z| B / 2``: the body speed would wrongly say
  standstill;
- ``tau = (|w_z| B / 2) / v_track`` in [0, 1]: the share of the track motion that is
  differential (0 straight, 1 pivot), which carries the skid.

:class:`ConditionalGaussian` is a per-class, per-column linear-Gaussian model
``x ~ N(b0 + b1 s + b2 tau, (1 - tau) var_straight + tau var_turn)``, fitted by
ridge-regularised least squares and heteroscedastic in the turn share: how much of a
window's spread a turn adds is measured, not assumed. Without inputs (a plain array) the
regressors are zero and it reduces to one Gaussian per column.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tracksense.config import VehicleConfig

__all__ = ["V_REF", "ConditionalGaussian", "design", "operating_point"]

V_REF = 0.75  # track speed of the seed-002 runs [m/s]
N_COEF = 3  # intercept, speed term, turn term
_RIDGE = 1e-3  # per-window weight of the zero prior on the slopes (keeps a fit defined)
_TURN_SPLIT = 0.5  # tau above which a window counts as a turn for the variance split
_MIN_ROWS = 3


def operating_point(
    inputs: dict[str, np.ndarray], vehicle: VehicleConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Speed term ``s`` [dB re V_REF] and turn share ``tau`` [-] of each window.

    Parameters
    ----------
    inputs : dict of arrays
        ``speed_mean`` [m/s] and ``yaw_rate_abs_mean`` [rad/s].
    vehicle : VehicleConfig
        Gauge ``B`` [m]; the stop speed floors ``v_track`` (below it nothing is excited).

    Returns
    -------
    s, tau : ndarray
        NaN where an input is not finite.
    """
    V = np.abs(np.asarray(inputs["speed_mean"], dtype=float))
    w = np.abs(np.asarray(inputs["yaw_rate_abs_mean"], dtype=float))
    half_diff = w * vehicle.vehicle.gauge_m / 2.0
    v_track = np.maximum(np.maximum(V, half_diff), vehicle.segmentation.stop_speed_m_s)
    s = 10.0 * np.log10(v_track / V_REF)
    tau = np.clip(half_diff / v_track, 0.0, 1.0)
    return s, tau


def design(s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Regressor matrix ``[1, s, tau]``, shape (n, 3)."""
    return np.column_stack([np.ones_like(s), s, tau])


def blend_variance(var_straight: Any, var_turn: Any, tau: np.ndarray) -> np.ndarray:
    """Variance at turn share ``tau``: (1 - tau) var_straight + tau var_turn."""
    return (1.0 - tau) * np.asarray(var_straight) + tau * np.asarray(var_turn)


class ConditionalGaussian:
    """Linear-Gaussian model of feature columns given the operating point, per class.

    Attributes
    ----------
    coef : ndarray, shape (n_groups, n_features, 3)
        ``b0, b1, b2`` of the mean ``b0 + b1 s + b2 tau`` (units of the column; ``b1`` per
        dB of track speed, ``b2`` at a pivot). NaN for a column without data.
    var : ndarray, shape (n_groups, n_features, 2)
        Residual variance in straight motion and in a pivot.
    """

    def __init__(self, coef: np.ndarray, var: np.ndarray) -> None:
        self.coef = coef
        self.var = var

    @classmethod
    def fit(
        cls,
        X: np.ndarray,
        group: np.ndarray,
        n_groups: int,
        regressors: tuple[np.ndarray, np.ndarray] | None,
        *,
        var_floor: np.ndarray,
    ) -> ConditionalGaussian:
        """Fit every (group, column) by ridge least squares, then the two variances.

        Parameters
        ----------
        X : ndarray, shape (n, n_features)
            Observations (NaN = missing).
        group : ndarray of int, shape (n,)
            Group (class) index of each row.
        n_groups : int
        regressors : (s, tau) or None
            Operating point per row; None fits a constant mean and one variance.
        var_floor : ndarray, shape (n_features,)
            Smallest variance kept per column.
        """
        n, n_feat = X.shape
        if regressors is None:
            s = tau = np.zeros(n)
        else:
            s, tau = regressors
        coef = np.full((n_groups, n_feat, N_COEF), np.nan)
        var = np.full((n_groups, n_feat, 2), np.nan)
        A_all = design(s, tau)
        for g in range(n_groups):
            for j in range(n_feat):
                ok = (group == g) & np.isfinite(X[:, j]) & np.isfinite(A_all).all(axis=1)
                if not ok.any():
                    continue
                A, x, t = A_all[ok], X[ok, j], tau[ok]
                # A slope the data cannot identify (constant speed, no turns) stays at 0.
                live = (
                    np.r_[True, np.ptp(A[:, 1:], axis=0) > 1e-9]
                    if len(x) >= _MIN_ROWS
                    else (np.array([True, False, False]))
                )
                b = np.zeros(N_COEF)
                Al = A[:, live]
                reg = _RIDGE * len(x) * np.diag(np.r_[0.0, np.ones(live.sum() - 1)])
                b[live] = np.linalg.solve(Al.T @ Al + reg, Al.T @ x)
                coef[g, j] = b
                r2 = (x - A @ b) ** 2
                turn = t >= _TURN_SPLIT
                total = r2.mean()
                v_s = r2[~turn].mean() if (~turn).sum() >= _MIN_ROWS else total
                v_t = r2[turn].mean() if turn.sum() >= _MIN_ROWS else total
                var[g, j] = np.maximum([v_s, v_t], var_floor[j])
        return cls(coef, var)

    def log_likelihood(
        self, X: np.ndarray, regressors: tuple[np.ndarray, np.ndarray] | None, columns: list[int]
    ) -> np.ndarray:
        """Summed Gaussian log-density of ``columns`` per row and group, (n, n_groups).

        A column that is NaN in a row, or has no model for a group, adds 0 (skipped).
        """
        n = X.shape[0]
        if regressors is None:
            s = tau = np.zeros(n)
        else:
            s, tau = regressors
        A = design(s, tau)
        out = np.zeros((n, self.coef.shape[0]))
        for g in range(self.coef.shape[0]):
            for j in columns:
                mean = A @ self.coef[g, j]
                v = blend_variance(self.var[g, j, 0], self.var[g, j, 1], tau)
                out[:, g] += gauss_log_density(X[:, j], mean, v)
        return out


def gauss_log_density(x: np.ndarray, mean: Any, var: Any, floor: float = 1e-12) -> np.ndarray:
    """Gaussian log-density, 0 where x, mean or var is not finite (channel skipped)."""
    var = np.maximum(np.asarray(var, dtype=float), floor)
    with np.errstate(invalid="ignore"):
        ll = -0.5 * ((x - mean) ** 2 / var + np.log(2.0 * np.pi * var))
    return np.where(np.isfinite(ll), ll, 0.0)
