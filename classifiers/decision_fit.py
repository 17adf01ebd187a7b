"""The reported posterior's mixture shares, fitted on held-out runs.

:func:`fit_decision_fallback` fits f, the share of the window's own probability in
``(1 - f) x+ + f p_window`` (see :mod:`~tracksense.classifiers.temporal`);
:func:`fit_decision_floor` the uniform share e of model files from before it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from tracksense.classifiers.temporal import MAX_DECISION_FLOOR

__all__ = ["fit_decision_fallback", "fit_decision_floor"]


def fit_decision_floor(
    post: ArrayLike, y_idx: ArrayLike, weights: ArrayLike | None = None
) -> float:
    """Uniform share e of the filtered posterior minimising its log loss on held-out runs.

    Parameters
    ----------
    post : ndarray (n, K)
        Filtered class posteriors (unfloored) of held-out windows.
    y_idx : ndarray of int (n,)
        True class index of each window.
    weights : ndarray (n,), optional
        Weight of each window in the log loss (the calibration's class-share weights).

    Returns
    -------
    float
        e in [0, 0.5]; 0 with no window.
    """
    from scipy.optimize import minimize_scalar

    P = np.asarray(post, dtype=float)
    y = np.asarray(y_idx, dtype=int)
    if not len(y):
        return 0.0
    p_true = P[np.arange(len(y)), y]
    K = P.shape[1]
    w = np.ones(len(y)) if weights is None else np.asarray(weights, dtype=float)

    def nll(e: float) -> float:
        return float(-(w * np.log(np.maximum((1.0 - e) * p_true + e / K, 1e-300))).mean())

    best = minimize_scalar(nll, bounds=(0.0, MAX_DECISION_FLOOR), method="bounded")
    return float(best.x) if best.fun < nll(0.0) else 0.0


def fit_decision_fallback(
    post: ArrayLike, window: ArrayLike, y_idx: ArrayLike, weights: ArrayLike | None = None
) -> float:
    """Share f of the window's own probability in the reported posterior, minimising the
    log loss of ``(1 - f) post + f window`` on held-out runs.

    Parameters
    ----------
    post : ndarray (n, K)
        Filtered class posteriors (unmixed) of held-out windows.
    window : ndarray (n, K)
        Each window's own probabilities (:meth:`HmmForwardFilter.window_proba`).
    y_idx, weights
        As :func:`fit_decision_floor`.

    Returns
    -------
    float
        f in [0, 1]; 0 with no window.
    """
    from scipy.optimize import minimize_scalar

    y = np.asarray(y_idx, dtype=int)
    if not len(y):
        return 0.0
    rows = np.arange(len(y))
    p_post = np.asarray(post, dtype=float)[rows, y]
    p_win = np.asarray(window, dtype=float)[rows, y]
    w = np.ones(len(y)) if weights is None else np.asarray(weights, dtype=float)

    def nll(f: float) -> float:
        return float(-(w * np.log(np.maximum((1.0 - f) * p_post + f * p_win, 1e-300))).mean())

    best = minimize_scalar(nll, bounds=(0.0, 1.0), method="bounded")
    return float(best.x) if best.fun < nll(0.0) else 0.0
