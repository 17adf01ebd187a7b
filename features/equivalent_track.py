"""Skid-steer kinematics (seed 002 eqs. 5-9) and the equivalent-track filter (eqs. 10-16).

Model: the yaw rate of a skid-steer vehicle is ``w_z = dV / B_s`` with ``dV = v_R - v_L`` the
signed track-speed difference and ``B_s`` the *equivalent track*, larger than the gauge ``B``
because the tracks slip and skid in a turn. The filter estimates ``x = 1 / B_s`` as a random
walk observed through ``z = w_z`` (IMU yaw rate) with ``H = dV``: a scalar Kalman filter (the
"EKF" of the paper; the measurement is linear in ``x``).

The filter is scalar, but :class:`EquivalentTrackEKF` accepts an array state, i.e. a batch of
independent scalar filters updated in lock step; :func:`estimate_equivalent_track` uses that
to run one filter per window over a 2-D (window, sample) array with a Python loop over the
sample index only.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EquivalentTrackEKF",
    "FilterMemo",
    "estimate_equivalent_track",
    "slip",
    "turn_radius",
    "yaw_rate_no_slip",
    "yaw_rate_with_slip",
]


def turn_radius(v_outer: np.ndarray, v_inner: np.ndarray, *, gauge: float) -> np.ndarray:
    """Turning radius without slip, eq. 5: ``R = (B/2) (v_o + v_i) / (v_o - v_i)`` [m].

    Parameters
    ----------
    v_outer, v_inner : ndarray
        Outer and inner track speeds [m/s].
    gauge : float
        Track width ``B`` [m].

    Returns
    -------
    ndarray
        Radius [m]; +/-inf for straight motion (equal speeds).
    """
    vo = np.asarray(v_outer, dtype=float)
    vi = np.asarray(v_inner, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return 0.5 * gauge * (vo + vi) / (vo - vi)


def yaw_rate_no_slip(v_outer: np.ndarray, v_inner: np.ndarray, *, gauge: float) -> np.ndarray:
    """Yaw rate without slip, eq. 6: ``w_z = (v_o - v_i) / B`` [rad/s]."""
    return (np.asarray(v_outer, dtype=float) - np.asarray(v_inner, dtype=float)) / gauge


def slip(ground_speed: np.ndarray, track_speed: np.ndarray) -> np.ndarray:
    """Longitudinal slip of a track, eq. 7: ``i = 1 - V / (r w)`` [-].

    Parameters
    ----------
    ground_speed : ndarray
        Ground speed ``V`` of that track [m/s].
    track_speed : ndarray
        Sprocket speed times radius ``r w`` [m/s].

    Returns
    -------
    ndarray
        Slip [-]; NaN where the track does not move.
    """
    v = np.asarray(ground_speed, dtype=float)
    rw = np.asarray(track_speed, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rw != 0, 1.0 - v / np.where(rw != 0, rw, 1.0), np.nan)


def yaw_rate_with_slip(
    v_outer: np.ndarray,
    v_inner: np.ndarray,
    *,
    slip_outer: np.ndarray,
    slip_inner: np.ndarray,
    gauge: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Turning radius and yaw rate with slip, eqs. 8-9.

    ``R' = (B/2) (v_o(1-i_o) + v_i(1-i_i)) / (v_o(1-i_o) - v_i(1-i_i))``,
    ``w_z' = (v_o(1-i_o) - v_i(1-i_i)) / B``.

    Returns
    -------
    radius : ndarray
        Turning radius [m].
    yaw_rate : ndarray
        Yaw rate [rad/s].
    """
    vo = np.asarray(v_outer, dtype=float) * (1.0 - np.asarray(slip_outer, dtype=float))
    vi = np.asarray(v_inner, dtype=float) * (1.0 - np.asarray(slip_inner, dtype=float))
    return turn_radius(vo, vi, gauge=gauge), yaw_rate_no_slip(vo, vi, gauge=gauge)


class EquivalentTrackEKF:
    """Scalar Kalman filter for ``x = 1/B_s`` (seed 002 eqs. 10-16), filterpy style.

    The state may be an array: each element is an independent scalar filter (a batch).

    Parameters
    ----------
    x0 : float or ndarray
        Initial state ``1/B_s`` [1/m].
    P0 : float or ndarray
        Initial state variance [1/m^2].
    Q : float
        Process-noise variance per step of the random walk [1/m^2].
    R : float
        Yaw-rate measurement-noise variance [(rad/s)^2].

    Attributes
    ----------
    x, P : ndarray
        Current state and variance.
    x_prior, P_prior : ndarray
        After the last predict().
    x_post, P_post : ndarray
        After the last update().
    H, K, y, S : ndarray
        Last measurement matrix [m/s], gain, innovation [rad/s] and innovation variance.
    """

    def __init__(
        self,
        x0: float | np.ndarray,
        P0: float | np.ndarray,
        *,
        Q: float,
        R: float,
    ) -> None:
        self.x = np.array(x0, dtype=float)
        self.P = np.broadcast_to(np.array(P0, dtype=float), self.x.shape).copy()
        self.Q = float(Q)
        self.R = float(R)
        self.H = np.zeros_like(self.x)
        self.K = np.zeros_like(self.x)
        self.y = np.zeros_like(self.x)
        self.S = np.zeros_like(self.x)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    def predict(self, active: np.ndarray | bool = True) -> None:
        """Time update of the random walk, eqs. 10-11 (only where ``active``)."""
        # eq. 10: x- = x (random walk: x_{k+1} = x_k + w_k)
        self.x_prior = self.x.copy()
        # eq. 11: P- = P + Q
        self.P_prior = self.P + np.where(active, self.Q, 0.0)
        self.x, self.P = self.x_prior, self.P_prior

    def update(
        self, z: np.ndarray | float, H: np.ndarray | float, active: np.ndarray | bool = True
    ) -> None:
        """Measurement update with ``z = w_z`` and ``H = dV``, eqs. 12-16 (only where ``active``).

        Parameters
        ----------
        z : float or ndarray
            Measured yaw rate [rad/s].
        H : float or ndarray
            Track-speed difference ``v_R - v_L`` [m/s].
        active : bool or ndarray
            Where False (not turning, or a NaN sample) the filter keeps its prior.
        """
        z = np.asarray(z, dtype=float)
        H = np.asarray(H, dtype=float)
        ok = np.asarray(active) & np.isfinite(z) & np.isfinite(H)
        self.H = np.where(ok, H, 0.0)
        # eq. 12: y = z - H x-  (innovation)
        self.y = np.where(ok, z - self.H * self.x_prior, 0.0)
        # eq. 13: S = H P- H + R
        self.S = self.H * self.P_prior * self.H + self.R
        # eq. 14: K = P- H / S
        self.K = np.where(ok, self.P_prior * self.H / self.S, 0.0)
        # eq. 15: x = x- + K y
        self.x = self.x_prior + self.K * self.y
        # eq. 16: P = (1 - K H) P-
        self.P = (1.0 - self.K * self.H) * self.P_prior
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    @property
    def track(self) -> np.ndarray:
        """Equivalent track ``B_s = 1/x`` [m]."""
        with np.errstate(divide="ignore"):
            return 1.0 / self.x

    @property
    def track_var(self) -> np.ndarray:
        """Variance of ``B_s`` by first-order propagation, ``P / x^4`` [m^2]."""
        with np.errstate(divide="ignore"):
            return self.P / self.x**4


def estimate_equivalent_track(
    yaw_rate: np.ndarray,
    dv: np.ndarray,
    *,
    turning_mask: np.ndarray,
    Q: float,
    R: float,
    x0: float,
    P0: float,
    memo: FilterMemo | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Equivalent track from a yaw-rate and track-speed-difference sequence, during turns only.

    The filter is switched off (neither predict nor update) outside ``turning_mask``: straight
    motion has no excitation (seed 002). Samples with NaN are skipped too.

    Parameters
    ----------
    yaw_rate : ndarray
        IMU yaw rate ``w_z`` [rad/s], shape (n,) or (n_windows, n): one independent filter per
        row, time on the last axis.
    dv : ndarray
        ``v_R - v_L`` [m/s], same shape.
    turning_mask : ndarray of bool
        Samples where the vehicle turns, same shape.
    Q : float
        Process-noise variance per turning sample [1/m^2].
    R : float
        Yaw-rate noise variance [(rad/s)^2].
    x0 : float
        Prior ``1/B_s`` [1/m] (e.g. ``1/gauge``).
    P0 : float
        Prior variance of ``x`` [1/m^2].
    memo : FilterMemo, optional
        For one sequence: the run kept from an earlier call (the same window's filter run
        ahead on its first samples), resumed where the inputs still agree, to the bit.

    Returns
    -------
    B_s : ndarray
        Equivalent track [m], shape (,) or (n_windows,); NaN where no turning sample updated it.
    var_B_s : ndarray
        Its variance ``P / x^4`` [m^2].
    """
    z = np.asarray(yaw_rate, dtype=float)
    H = np.asarray(dv, dtype=float)
    mask = np.asarray(turning_mask, dtype=bool) & np.isfinite(z) & np.isfinite(H)
    if z.ndim == 1:
        # One sequence: only turning samples change the filter, so run over those alone.
        z, H, mask = z[mask][None, :], H[mask][None, :], np.ones((1, int(mask.sum())), bool)
        b, v = estimate_equivalent_track(z, H, turning_mask=mask, Q=Q, R=R, x0=x0, P0=P0, memo=memo)
        return b[0], v[0]
    if memo is not None and z.shape[0] == 1:
        x1, P1 = memo.run(z[0, mask[0]], H[0, mask[0]], Q=Q, R=R, x0=x0, P0=P0)
        kf = EquivalentTrackEKF(np.array([x1]), np.array([P1]), Q=Q, R=R)
    elif z.shape[0] <= _ROWS_PER_ROW_LOOP:
        x, P = _per_row(z, H, mask, Q=Q, R=R, x0=x0, P0=P0)
        kf = EquivalentTrackEKF(x, P, Q=Q, R=R)
    else:
        kf = _lock_step(z, H, mask, Q=Q, R=R, x0=x0, P0=P0)
    updated = mask.any(axis=1)
    return np.where(updated, kf.track, np.nan), np.where(updated, kf.track_var, np.nan)


# Up to this many filters run as plain float loops: one window (the live loop) has ~1000
# turning samples, and a numpy step on 1-element arrays costs ~25 us, a float step ~0.5 us.
_ROWS_PER_ROW_LOOP = 4


def _lock_step(
    z: np.ndarray, H: np.ndarray, mask: np.ndarray, *, Q: float, R: float, x0: float, P0: float
) -> EquivalentTrackEKF:
    """Every row's filter in lock step, one numpy step per column where some row turns."""
    # Drop columns where no row turns: they change nothing.
    cols = np.flatnonzero(mask.any(axis=0))
    kf = EquivalentTrackEKF(np.full(z.shape[0], x0), P0, Q=Q, R=R)
    for j in cols:
        active = mask[:, j]
        kf.predict(active)
        kf.update(z[:, j], H[:, j], active)
    return kf


def _per_row(
    z: np.ndarray, H: np.ndarray, mask: np.ndarray, *, Q: float, R: float, x0: float, P0: float
) -> tuple[np.ndarray, np.ndarray]:
    """The same filters as :func:`_lock_step`, one row at a time over its active samples.

    An inactive step of the lock step is exactly the identity (P + 0, K = 0), and the
    active step below does the same float operations in the same order, so both give
    bit-identical states (tests/features/test_equivalent_track.py checks it).
    """
    n = z.shape[0]
    xs, Ps = np.full(n, float(x0)), np.full(n, float(P0))
    for r in range(n):
        x, P = float(x0), float(P0)
        sel = mask[r]
        for zk, hk in zip(z[r, sel].tolist(), H[r, sel].tolist(), strict=True):
            P = P + Q  # eq. 11
            y = zk - hk * x  # eq. 12
            S = hk * P * hk + R  # eq. 13
            K = P * hk / S  # eq. 14
            x = x + K * y  # eq. 15
            P = (1.0 - K * hk) * P  # eq. 16
        xs[r], Ps[r] = x, P
    return xs, Ps


class FilterMemo:
    """One scalar filter's run (its inputs and the state after each of them), kept to
    resume a later run whose inputs start with the same values.

    The live loop runs a turning window's filter ahead, on the samples it has a second
    before its end, and resumes it at the close after the longest prefix of inputs that
    is bit for bit the same (near the end of the early run the manoeuvre labels and the
    yaw rate may still change): the state after the same inputs is the same, to the bit,
    so the result is that of the whole run, and the close only filters the rest.
    """

    def __init__(self) -> None:
        self._key: tuple[float, float, float, float] | None = None
        self._z = self._h = np.zeros(0, dtype=np.uint64)
        self._states: list[tuple[float, float]] = []
        self.resumed = 0  # inputs the last run took from the kept one (for tests)

    def run(
        self, z: np.ndarray, h: np.ndarray, *, Q: float, R: float, x0: float, P0: float
    ) -> tuple[float, float]:
        """The state (x, P) after filtering every sample of ``z``, ``h`` (1-D, all active)
        from (x0, P0), as :func:`_per_row` computes it; this run is kept."""
        zb = np.ascontiguousarray(z, dtype=float).view(np.uint64)
        hb = np.ascontiguousarray(h, dtype=float).view(np.uint64)
        m = 0
        if self._key == (Q, R, x0, P0):
            n = min(zb.size, self._z.size)
            differ = np.flatnonzero((zb[:n] != self._z[:n]) | (hb[:n] != self._h[:n]))
            m = int(differ[0]) if differ.size else n
        states = self._states[:m]
        x, P = states[-1] if m else (float(x0), float(P0))
        for zk, hk in zip(z[m:].tolist(), h[m:].tolist(), strict=True):
            P = P + Q  # eq. 11 (the operations of _per_row, in its order)
            y = zk - hk * x  # eq. 12
            S = hk * P * hk + R  # eq. 13
            K = P * hk / S  # eq. 14
            x = x + K * y  # eq. 15
            P = (1.0 - K * hk) * P  # eq. 16
            states.append((x, P))
        self._key, self._z, self._h, self._states = (Q, R, x0, P0), zb.copy(), hb.copy(), states
        self.resumed = m
        return x, P
