"""Out-of-distribution gate: call a window ``unknown`` when it is far from the training data.

The distance is the mean Euclidean distance to the k nearest training windows on
standardised features (sklearn ``StandardScaler`` + ``NearestNeighbors``). The threshold is
a quantile of the same distance measured on the training windows themselves (leave-one-out:
each window's own zero distance is dropped). A NaN feature contributes no distance: after
standardisation it sits at the training mean, which is the only neutral choice for a
distance; a window with every feature NaN is ``unknown``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from tracksense.classifiers.reference import FeatureTableMixin

__all__ = ["DistanceGate"]


class DistanceGate(FeatureTableMixin, BaseEstimator):
    """kNN-distance novelty gate on standardised features.

    Parameters
    ----------
    features : {"full", "paper"} or list of str
        Columns the distance is computed on.
    n_neighbors : int
        k of the kNN distance.
    quantile : float
        Training quantile of the distance used as the threshold (0.99: about 1 % of
        in-distribution windows are rejected).
    """

    def __init__(
        self,
        features: str | Sequence[str] = "full",
        *,
        n_neighbors: int = 5,
        quantile: float = 0.99,
    ) -> None:
        self.features = features
        self.n_neighbors = n_neighbors
        self.quantile = quantile

    def _matrix(self, X: Any, reset: bool) -> np.ndarray:
        from sklearn.utils.validation import validate_data

        from tracksense.classifiers.reference import _is_table, require_columns

        if _is_table(X):
            names = self._wanted(X) if reset else list(self.feature_names_in_)
            require_columns(X, names, type(self).__name__)
            X = X[names]
        return validate_data(self, X, reset=reset, dtype=np.float64, ensure_all_finite="allow-nan")

    def fit(self, X: Any, y: Any = None) -> DistanceGate:
        """Learn the scaling, the training neighbours and the distance threshold."""
        from sklearn.neighbors import NearestNeighbors
        from sklearn.preprocessing import StandardScaler

        if not 0.0 < self.quantile <= 1.0:
            raise ValueError(f"quantile={self.quantile}: must be in (0, 1]")
        Xa = self._matrix(X, reset=True)
        self.scaler_ = StandardScaler().fit(Xa)  # ignores NaN in fit
        Z = np.nan_to_num(self.scaler_.transform(Xa), nan=0.0)
        k = min(self.n_neighbors, max(len(Z) - 1, 1))
        self.reference_ = Z  # the standardised training windows (what a model file keeps)
        self.nn_ = NearestNeighbors(n_neighbors=k).fit(Z)
        d, _ = self.nn_.kneighbors(Z, n_neighbors=min(k + 1, len(Z)))
        train_d = d[:, 1:].mean(axis=1) if d.shape[1] > 1 else d[:, 0]
        self.threshold_ = float(np.quantile(train_d, self.quantile))
        return self

    def distance(self, X: Any) -> np.ndarray:
        """Mean distance to the k nearest training windows (standardised units)."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        Xa = self._matrix(X, reset=False)
        Z = np.nan_to_num(self.scaler_.transform(Xa), nan=0.0)
        d, _ = self.nn_.kneighbors(Z)
        return d.mean(axis=1)

    def is_unknown(self, X: Any) -> np.ndarray:
        """True where the window is farther from the training data than the threshold."""
        from tracksense.classifiers.reference import _is_table

        unknown = self.distance(X) > self.threshold_
        Xa = (
            X[list(self.feature_names_in_)].to_numpy(dtype=float)
            if (_is_table(X) and hasattr(self, "feature_names_in_"))
            else np.asarray(X, float)
        )
        return unknown | ~np.isfinite(Xa).any(axis=1)
