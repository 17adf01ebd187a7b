"""Out-of-distribution gate: call a window ``unknown`` when no trained terrain explains it.

Each trained class is a Gaussian over the standardised features, with a Ledoit-Wolf
shrinkage covariance (well defined with fewer windows than features); a window's score is
its Mahalanobis distance to the nearest class, per observed feature
(:class:`~tracksense.classifiers.kernels.ClassGaussianNovelty`; a NaN feature is
marginalised out). A single kNN distance over every feature, the previous gate, let a
never-trained terrain through: it sits between the classes, near enough to some window of
each; the class Gaussians see that it fits none of them (simulated campaign, 4 runs a
terrain, each terrain left out in turn, 1 % of unseen trained runs rejected: 48-87 % of
the novel terrain's windows rejected, against 17-75 % for the kNN distance).

The threshold is a quantile of the scores of **held-out runs**: each run scored by class
models fitted without it (grouped folds by ``recording``). Scores of the training windows
themselves are smaller than those of a new run of the same terrain, so a threshold set on
them rejects new runs of trained terrains. ``quantile`` is the share of windows of unseen
runs of trained terrains the gate should accept.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from tracksense.classifiers.kernels import ClassGaussianNovelty
from tracksense.classifiers.reference import LABEL_COLUMN, FeatureTableMixin

__all__ = ["DistanceGate"]

GROUP_COLUMN = "recording"
MAX_THRESHOLD_FOLDS = 10  # grouped folds of the held-out threshold
RIDGE = 1e-6  # added to each covariance diagonal [standardised units^2]


def _nan_mean(A: np.ndarray) -> np.ndarray:
    """Column means over finite values; 0 for a column with none (no warning)."""
    ok = np.isfinite(A)
    n = ok.sum(axis=0)
    return np.where(n > 0, np.where(ok, A, 0.0).sum(axis=0) / np.maximum(n, 1), 0.0)


def _class_gaussians(Z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(classes, locations, covariances) of the classes with >= 2 windows."""
    from sklearn.covariance import LedoitWolf

    classes, locs, covs = [], [], []
    for c in np.unique(y):
        Zc = Z[y == c]
        if len(Zc) < 2:
            continue  # no spread to estimate
        mu = _nan_mean(Zc)
        # a NaN feature of a training window: the class mean, for the covariance only
        filled = np.where(np.isfinite(Zc), Zc, mu)
        lw = LedoitWolf(store_precision=False).fit(filled)
        classes.append(c)
        locs.append(mu)
        covs.append(lw.covariance_ + RIDGE * np.eye(Z.shape[1]))
    return np.asarray(classes), np.asarray(locs), np.asarray(covs)


class DistanceGate(FeatureTableMixin, BaseEstimator):
    """Class-Gaussian novelty gate on standardised features, threshold from held-out runs.

    Parameters
    ----------
    features : {"full", "paper"} or list of str
        Columns the distance is computed on.
    quantile : float
        Quantile of the held-out runs' scores used as the threshold (0.99: about 1 % of
        the windows of new runs of trained terrains are rejected).

    Attributes
    ----------
    novelty_ : ClassGaussianNovelty
        The fitted class models.
    threshold_ : float
    threshold_source_ : str
        ``"held-out runs"``, or ``"training windows"`` when the table has fewer than two
        recordings.
    """

    def __init__(self, features: str | Sequence[str] = "full", *, quantile: float = 0.99) -> None:
        self.features = features
        self.quantile = quantile

    def _matrix(self, X: Any, reset: bool) -> np.ndarray:
        from sklearn.utils.validation import validate_data

        from tracksense.classifiers.reference import is_table, require_columns

        if is_table(X):
            names = self._wanted(X) if reset else list(self.feature_names_in_)
            require_columns(X, names, type(self).__name__)
            X = X[names]
        return validate_data(self, X, reset=reset, dtype=np.float64, ensure_all_finite="allow-nan")

    def _fit_novelty(self, Xa: np.ndarray, y: np.ndarray) -> ClassGaussianNovelty:
        # a column with no finite training value is centred at 0, scaled by 1
        mean = _nan_mean(Xa)
        scale = np.sqrt(_nan_mean((Xa - mean) ** 2))
        scale = np.where(scale > 0, scale, 1.0)
        with np.errstate(invalid="ignore"):
            Z = (Xa - mean) / scale
        classes, locs, covs = _class_gaussians(Z, y)
        if not len(classes):
            raise ValueError("the gate needs a class with at least 2 windows")
        return ClassGaussianNovelty(mean, scale, locs, covs)

    def fit(self, X: Any, y: Any = None) -> DistanceGate:
        """Class models on the whole table; the threshold from grouped held-out runs."""
        from sklearn.model_selection import GroupKFold

        from tracksense.classifiers.reference import is_table

        if not 0.0 < self.quantile <= 1.0:
            raise ValueError(f"quantile={self.quantile}: must be in (0, 1]")
        if y is None and is_table(X) and LABEL_COLUMN in X.columns:
            y = X[LABEL_COLUMN].to_numpy()
        if y is None:
            raise ValueError("DistanceGate needs the labels (y, or a label column)")
        y = np.asarray(y).astype(str)
        groups = X[GROUP_COLUMN].to_numpy() if is_table(X) and GROUP_COLUMN in X.columns else None
        Xa = self._matrix(X, reset=True)
        self.novelty_ = self._fit_novelty(Xa, y)
        n_groups = 0 if groups is None else len(np.unique(groups))
        if n_groups < 2:
            scores = self.novelty_.score(Xa)
            self.threshold_source_ = "training windows"
        else:
            scores = []
            folds = GroupKFold(min(MAX_THRESHOLD_FOLDS, n_groups))
            for train, test in folds.split(Xa, y, groups):
                # a class the fold never saw is novel to it by construction: not scored
                test = test[np.isin(y[test], np.unique(y[train]))]
                if len(test) and len(np.unique(y[train])) >= 1:
                    try:
                        part = self._fit_novelty(Xa[train], y[train])
                    except ValueError:
                        continue
                    scores.append(part.score(Xa[test]))
            scores = np.concatenate(scores) if scores else self.novelty_.score(Xa)
            self.threshold_source_ = "held-out runs"
        finite = scores[np.isfinite(scores)]
        self.threshold_ = float(np.quantile(finite, self.quantile)) if finite.size else np.inf
        return self

    def distance(self, X: Any) -> np.ndarray:
        """Novelty score: Mahalanobis distance to the nearest class, per feature."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        return self.novelty_.score(self._matrix(X, reset=False))

    def is_unknown(self, X: Any) -> np.ndarray:
        """True where no trained class explains the window (or it has no finite feature)."""
        return ~(self.distance(X) <= self.threshold_)
