"""The physics channels' residual correlation and their joint density.

The channels' residuals are not independent (a window that costs more current also shows a
higher mu_r): :func:`residual_correlation` estimates their within-class correlation per
maneuver kind (:func:`maneuver_kind`) from the training residuals, shrunk toward
independence as far as held-out runs ask (:func:`run_grouped_shrinkage`), and
:func:`joint_log_density` scores them as one multivariate Gaussian, the unobserved channels
marginalised out.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "N_KINDS",
    "TURN_SPLIT",
    "joint_log_density",
    "maneuver_kind",
    "residual_correlation",
    "run_grouped_shrinkage",
]

TURN_SPLIT = 0.5  # turn share from which a window is a turn
N_KINDS = 2  # maneuver kinds of the residual correlation: straight, turn
# a channel joins a kind's correlation when observed in at least this share of its windows
_CORR_OBSERVED = 0.5
_CORR_MIN_ROWS = 10  # full windows of a kind before its correlation is estimated


def maneuver_kind(tau: np.ndarray) -> np.ndarray:
    """0 for a straight window, 1 for a turn (turn share >= 0.5; unknown: straight). The
    channels a window measures differ between the two (no equivalent track in a straight
    line), and so do their residuals' correlations."""
    return (np.nan_to_num(np.asarray(tau, dtype=float), nan=0.0) >= TURN_SPLIT).astype(int)


def residual_correlation(
    Z: np.ndarray, group: np.ndarray, kind: np.ndarray, recording: np.ndarray
) -> np.ndarray:
    """Pooled within-class correlation of standardised residuals, per maneuver kind.

    Parameters
    ----------
    Z : ndarray, shape (n, n_channels)
        Each training window's residuals over their model sd, under its own class's
        hypothesis (NaN = not measured).
    group : ndarray of int, shape (n,)
        Class of each window: residuals are centred per class before pooling.
    kind : ndarray of int, shape (n,)
        :func:`maneuver_kind` of each window.
    recording : ndarray, shape (n,)
        Run of each window: windows of one run share its payload, moisture and drivetrain
        temperature, so the independent samples are the runs.

    Returns
    -------
    ndarray, shape (N_KINDS, n_channels, n_channels)
        Shrunk correlation over the channels observed in most windows of that kind,
        computed on the windows that measured all of them (at least ``_CORR_MIN_ROWS``,
        even fewer than the columns: a singular estimate is never chosen); identity
        elsewhere. The
        shrinkage toward independence is the one under which held-out runs' residuals are
        most likely (:func:`run_grouped_shrinkage`), since windows of one run are not
        independent samples and a correlation seen within runs may not hold across them.
    """

    n_ch = Z.shape[1]
    R = np.tile(np.eye(n_ch), (N_KINDS, 1, 1))
    for k in range(N_KINDS):
        Zk, gk, rk = Z[kind == k], group[kind == k], recording[kind == k]
        if not len(Zk):
            continue
        cols = np.flatnonzero(np.isfinite(Zk).mean(axis=0) >= _CORR_OBSERVED)
        if len(cols) < 2:
            continue
        full = np.isfinite(Zk[:, cols]).all(axis=1)
        C, g, runs = Zk[full][:, cols], gk[full], rk[full]
        keep = np.zeros(len(C), dtype=bool)
        for c in np.unique(g):
            sel = g == c
            if sel.sum() >= 2:  # one window of a class says nothing about its spread
                C[sel] -= C[sel].mean(axis=0)
                keep |= sel
        C, runs = C[keep], runs[keep]
        sd = C.std(axis=0)
        # fewer rows than columns: the unshrunk estimate is singular and never chosen
        if len(C) < _CORR_MIN_ROWS or not (sd > 0).all():
            continue
        C = C / sd
        delta = run_grouped_shrinkage(C, runs)
        R[k][np.ix_(cols, cols)] = _shrunk_correlation(C, delta)
    return R


def _shrunk_correlation(C: np.ndarray, delta: float) -> np.ndarray:
    cov = C.T @ C / len(C)
    d = np.sqrt(np.diag(cov))
    return (1.0 - delta) * cov / np.outer(d, d) + delta * np.eye(C.shape[1])


_SHRINKAGE_GRID = np.linspace(0.0, 1.0, 21)
_SHRINKAGE_FOLDS = 5


def run_grouped_shrinkage(C: np.ndarray, runs: np.ndarray) -> float:
    """Shrinkage of the residual correlation toward independence under which held-out
    runs are most likely: ``_SHRINKAGE_FOLDS`` folds grouped by run, the Gaussian
    log-likelihood of each held-out run's rows under the correlation of the other runs,
    the best of a grid on [0, 1]; 1 (independent) with fewer than 2 runs."""
    from sklearn.model_selection import GroupKFold

    n_groups = len(np.unique(runs))
    if n_groups < 2:
        return 1.0
    total = np.zeros(len(_SHRINKAGE_GRID))
    split = GroupKFold(n_splits=min(_SHRINKAGE_FOLDS, n_groups))
    for train, test in split.split(C, groups=runs):
        for i, delta in enumerate(_SHRINKAGE_GRID):
            Rs = _shrunk_correlation(C[train], float(delta))
            sign, logdet = np.linalg.slogdet(Rs)
            try:  # a singular correlation (collinear columns, fewer rows than columns)
                if sign <= 0 or not np.isfinite(logdet):
                    raise np.linalg.LinAlgError("not positive definite")
                L = np.linalg.cholesky(Rs)
            except np.linalg.LinAlgError:
                total[i] = -np.inf  # has no density: never chosen
                continue
            q = np.sum(np.linalg.solve(L, C[test].T) ** 2, axis=0)
            total[i] += -0.5 * float(np.sum(q + logdet))
    if not np.isfinite(total).any():
        return 1.0
    return float(_SHRINKAGE_GRID[int(np.argmax(total))])


def _gaussian_terms(Rs: np.ndarray, zs: np.ndarray) -> tuple[np.ndarray, float]:
    """Mahalanobis terms of ``zs`` and the log-determinant under correlation ``Rs``:
    Cholesky, or for a singular ``Rs`` (a model file's, collinear channels) the
    pseudo-inverse and the log of its positive eigenvalues (the density on its support)."""
    try:
        L = np.linalg.cholesky(Rs)
        q = np.sum(np.linalg.solve(L, zs.T) ** 2, axis=0)
        return q, 2.0 * float(np.sum(np.log(np.diag(L))))
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(Rs)
        pos = w > 1e-10 * max(float(w.max()), 1e-300)
        proj = zs @ V[:, pos]
        return np.sum(proj**2 / w[pos], axis=1), float(np.sum(np.log(w[pos])))


def joint_log_density(
    Z: np.ndarray, var: np.ndarray, R: np.ndarray, kind: np.ndarray
) -> np.ndarray:
    """Multivariate Gaussian log-density of standardised residuals, (n, n_hyp).

    Parameters
    ----------
    Z : ndarray, shape (n, n_hyp, n_channels)
        Residual over its sd, per window and hypothesis (NaN = channel not observed).
    var : ndarray, same shape
        The channels' variances ``S`` (the covariance is ``D R D``, ``D = diag(sqrt(S))``).
    R : ndarray, shape (N_KINDS, n_channels, n_channels)
        Residual correlation per maneuver kind (:func:`residual_correlation`).
    kind : ndarray of int, shape (n,)

    An unobserved channel is marginalised out (the sub-block of the observed ones); a
    window with no observed channel scores 0. With ``R`` = identity this is the sum of the
    channels' independent Gaussian log-densities.
    """
    n, H, F = Z.shape
    z = Z.reshape(n * H, F)
    v = var.reshape(n * H, F)
    obs = np.isfinite(z) & np.isfinite(v)
    z, v = np.where(obs, z, 0.0), np.where(obs, v, 1.0)
    k = np.repeat(np.asarray(kind, dtype=np.int64), H)
    # one group per (maneuver kind, observed-channel pattern): rows of a packed array, so
    # any number of channels (an integer bitmask overflows at 63)
    pattern = np.column_stack([k.view(np.uint8).reshape(-1, 8), np.packbits(obs, axis=1)])
    _, first, group = np.unique(pattern, axis=0, return_index=True, return_inverse=True)
    group = group.reshape(-1)
    out = -0.5 * np.sum(np.where(obs, np.log(2.0 * np.pi * v), 0.0), axis=1)
    for g, r0 in enumerate(first):
        rows = np.flatnonzero(group == g)
        cols = np.flatnonzero(obs[r0])
        if not len(cols):
            continue
        Rs = R[int(k[r0])][np.ix_(cols, cols)]
        q, logdet = _gaussian_terms(Rs, z[np.ix_(rows, cols)])
        out[rows] -= 0.5 * (q + logdet)
    return out.reshape(n, H)
