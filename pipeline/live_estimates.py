"""The physics bank's physical estimates of a live window, under the temporal filter."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["live_estimates"]


def live_estimates(
    phys: Any, filt: Any, X: Any, post: list[float]
) -> dict[str, float | str | None]:
    """The physics bank's estimates of a classified window (``X`` its 1-row table) under
    the recursion's hypothesis posterior; under a class-level filter (the HMM), each
    hypothesis weighs its class's filtered probability ``post`` times its share of that
    class in the window's own posterior, so the estimates follow the decision. Empty for
    other models (``phys`` None). NaN (a rigid surface's soil parameters) becomes None
    (JSON null)."""
    if phys is None or X is None:
        return {}
    log_x = getattr(filt, "log_x_post", None)
    if log_x is not None:
        proba = np.exp(log_x)[None, :]
    else:
        lp, owner = phys.hypothesis_log_likelihood(X)[0] + phys.log_prior_, phys.owner_
        top = np.full(len(post), -np.inf)
        np.maximum.at(top, owner, lp)  # each class's best, so that its share is finite
        own = np.exp(lp - np.where(np.isfinite(top), top, 0.0)[owner])
        by_class = np.bincount(owner, weights=own, minlength=len(post))[owner]
        n_sub = np.bincount(owner, minlength=len(post))[owner]
        share = np.where(by_class > 0, own / np.maximum(by_class, 1e-300), 1.0 / n_sub)
        proba = (np.asarray(post)[owner] * share)[None, :]
    row = phys.estimate(X, proba=proba).iloc[0]
    return {
        str(k): (float(v) if math.isfinite(v) else None)
        if isinstance(v, (int, float, np.number))
        else str(v)
        for k, v in row.items()
    }
