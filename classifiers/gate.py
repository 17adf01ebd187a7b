"""Out-of-distribution gate: call a window ``unknown`` when no trained terrain explains it.

Each trained class is a Gaussian over the standardised features; a window's score is its
Mahalanobis distance to the nearest class, per observed feature
(:class:`~tracksense.classifiers.kernels.ClassGaussianNovelty`; a NaN feature is
marginalised out). A single kNN distance over every feature, the previous gate, let a
never-trained terrain through: it sits between the classes, near enough to some window of
each; the class Gaussians see that it fits none of them.

The class model is the **predictive distribution of a window of a new run**: window = run
effect + within-run noise. The windows of one run share its payload, moisture, track
tension and driving, so the spread of the training windows is mostly within-run spread,
and a new run of a trained terrain falls outside it (4 runs a terrain: a fresh mud run's
equivalent track 1.42 against 1.20-1.28 over the training runs). The covariance is

    within_c + (1 + 1/R_c) between

``within_c`` the Ledoit-Wolf covariance of the class's windows about their run means,
``between`` the covariance of the run means about their class mean, pooled over the
classes (sum of R_c - 1 degrees of freedom; 3 per class cannot estimate it) and shrunk
(Ledoit-Wolf), 1/R_c for the class location being the mean of R_c run means. A table
without ``recording`` is one run: no between-run term.

The threshold is a quantile of the scores of **held-out runs**: each run scored by class
models fitted without it (grouped folds by ``recording``). ``quantile`` is the share of
windows of unseen runs of trained terrains the gate should accept. Only runs whose class
stays in the fold's training count: a run scored against models without its class is not
a held-out run of a trained terrain (it is novel by construction), and folds whose
training has no class of >= 2 runs are left out (their models lack the between-run term
the full model has). So a threshold needs 3 runs of one class, or 2 runs of each of two
classes: with 2 runs of one class and 1 of the others, holding out either run of the
2-run class leaves no class of 2 runs in the training (the gate is left unfitted, and
says so).

When no class has >= 2 runs (one run per class, one recording, no ``recording`` column)
the between-run spread cannot be estimated and no held-out run of a trained terrain
exists: the gate cannot be fitted honestly (a within-run-only model rejects every window
of a new run). ``fit`` then leaves it **unfitted** with ``unfit_reason_`` saying why:
``is_unknown`` gates nothing, and it cannot be saved (``train`` stores no gate and says
so). Likewise when no fold leaves a held-out run of a trained terrain.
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


def _shrunk_covariance(D: np.ndarray, dof: int) -> np.ndarray:
    """Ledoit-Wolf covariance of deviations ``D`` (rows already centred), per degree of
    freedom: ``dof`` = rows minus the means they were centred on."""
    from sklearn.covariance import LedoitWolf

    lw = LedoitWolf(store_precision=False, assume_centered=True).fit(D)
    return lw.covariance_ * (len(D) / dof)


def _run_means(Zc: np.ndarray, gc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(run means (R, d), windows with a NaN feature set to their run's mean, run index of
    each window); a feature with no finite value in a run takes the class mean."""
    runs, index = np.unique(gc, return_inverse=True)
    mu = _nan_mean(Zc)
    M = np.array([_nan_mean(Zc[index == r]) for r in range(len(runs))])
    seen = np.array([np.isfinite(Zc[index == r]).any(axis=0) for r in range(len(runs))])
    M = np.where(seen, M, mu)
    return M, np.where(np.isfinite(Zc), Zc, M[index]), index


def _class_gaussians(
    Z: np.ndarray, y: np.ndarray, groups: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(classes, locations, predictive covariances, pooled between-run dof) of the classes
    with >= 2 windows: a new run's window = run effect + within-run noise."""
    parts = []
    for c in np.unique(y):
        Zc = Z[y == c]
        if len(Zc) < 2:
            continue  # no spread to estimate
        M, filled, index = _run_means(Zc, groups[y == c])
        parts.append((c, M, filled - M[index], len(M)))
    if not parts:
        return np.array([]), np.empty((0, Z.shape[1])), np.empty((0,) + Z.shape[1:] * 2), 0
    # run effects (payload, moisture, track tension, speed profile) act alike on every
    # terrain: their covariance is pooled over the classes' run means (R_c - 1 dof each);
    # one class's 3-4 runs cannot estimate it
    dev = [M - M.mean(axis=0) for _, M, _, R in parts if R >= 2]
    dof_between = sum(len(D) - 1 for D in dev)
    d = Z.shape[1]
    between = _shrunk_covariance(np.vstack(dev), dof_between) if dof_between else np.zeros((d, d))
    classes, locs, covs = [], [], []
    for c, M, resid, R in parts:
        # within-run spread of the class; runs of one window each have none
        within = _shrunk_covariance(resid, len(resid) - R) if len(resid) > R else np.zeros((d, d))
        # predictive covariance of a new run's window around the mean of R run means:
        # within + between + between / R (the run means also carry within / n, kept:
        # conservative by ~1/n)
        classes.append(c)
        locs.append(M.mean(axis=0))
        covs.append(within + (1.0 + 1.0 / R) * between + RIDGE * np.eye(d))
    return np.asarray(classes), np.asarray(locs), np.asarray(covs), dof_between


def _no_runs_reason(y: np.ndarray, groups: np.ndarray, *, has_groups: bool) -> str | None:
    """Why no class has >= 2 runs (None: one has): the between-run spread and a
    held-out-run threshold both need one."""
    runs = {c: len(np.unique(groups[y == c])) for c in np.unique(y)}
    if max(runs.values()) >= 2:
        return None
    if not has_groups:
        return "no class has >= 2 runs (the table has no recording column)"
    if len(np.unique(groups)) < 2:
        return "no class has >= 2 runs (the table has 1 recording)"
    return "no class has >= 2 runs (1 run per class)"


class DistanceGate(FeatureTableMixin, BaseEstimator):
    """Class-Gaussian novelty gate (new-run predictive covariances) on standardised
    features, threshold from held-out runs.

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
    between_run_dof_ : int
        Degrees of freedom of the pooled between-run covariance (0: one run a class).
    threshold_ : float
        ``inf`` when unfitted.
    threshold_source_ : str
        ``"held-out runs"``, or ``"unfitted"``.
    unfit_reason_ : str or None
        Why the gate could not be fitted (None: fitted); an unfitted gate gates nothing.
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
            if reset:
                # a column never measured in training (a band above the training IMU's
                # Nyquist frequency) says nothing about a window: left out, not centred at
                # 0, where a faster sensor's finite value would be far from every class
                names = [n for n in names if X[n].notna().to_numpy().any()]
            X = X[names]
        return validate_data(self, X, reset=reset, dtype=np.float64, ensure_all_finite="allow-nan")

    def _fit_novelty(
        self, Xa: np.ndarray, y: np.ndarray, groups: np.ndarray
    ) -> tuple[ClassGaussianNovelty, int]:
        # a column with no finite training value is centred at 0, scaled by 1
        mean = _nan_mean(Xa)
        scale = np.sqrt(_nan_mean((Xa - mean) ** 2))
        scale = np.where(scale > 0, scale, 1.0)
        with np.errstate(invalid="ignore"):
            Z = (Xa - mean) / scale
        classes, locs, covs, dof_between = _class_gaussians(Z, y, groups)
        if not len(classes):
            raise ValueError("the gate needs a class with at least 2 windows")
        return ClassGaussianNovelty(mean, scale, locs, covs), dof_between

    def fit(self, X: Any, y: Any = None) -> DistanceGate:
        """Class models on the whole table; the threshold from grouped held-out runs (or,
        without a class of >= 2 runs, an unfitted gate: ``unfit_reason_``)."""
        from tracksense.classifiers.reference import is_table

        if not 0.0 < self.quantile <= 1.0:
            raise ValueError(f"quantile={self.quantile}: must be in (0, 1]")
        if y is None and is_table(X) and LABEL_COLUMN in X.columns:
            y = X[LABEL_COLUMN].to_numpy()
        if y is None:
            raise ValueError("DistanceGate needs the labels (y, or a label column)")
        y = np.asarray(y).astype(str)
        has_groups = is_table(X) and GROUP_COLUMN in X.columns
        if has_groups:
            groups = X[GROUP_COLUMN].to_numpy().astype(str)
        else:  # no recordings: one run, no between-run spread to learn
            groups = np.zeros(len(y), dtype=str)
        Xa = self._matrix(X, reset=True)
        self.novelty_, self.between_run_dof_ = self._fit_novelty(Xa, y, groups)
        self.unfit_reason_ = _no_runs_reason(y, groups, has_groups=has_groups)
        scores, skipped = (
            (None, None) if self.unfit_reason_ else self._held_out_scores(Xa, y, groups)
        )
        if scores is None and self.unfit_reason_ is None:
            self.unfit_reason_ = skipped
        finite = np.empty(0) if scores is None else scores[np.isfinite(scores)]
        if self.unfit_reason_ is None and not finite.size:
            self.unfit_reason_ = "no held-out run of a trained terrain has a finite score"
        threshold = float(np.quantile(finite, self.quantile)) if finite.size else np.inf
        if self.unfit_reason_ is None and not threshold > 0:
            # every held-out window at its class's centre: no spread to set a threshold by
            self.unfit_reason_ = "the held-out runs' scores are all 0 (no feature varies)"
        fitted = self.unfit_reason_ is None
        self.threshold_ = threshold if fitted else np.inf
        self.threshold_source_ = "held-out runs" if fitted else "unfitted"
        return self

    def _held_out_scores(
        self, Xa: np.ndarray, y: np.ndarray, groups: np.ndarray
    ) -> tuple[np.ndarray | None, str]:
        """Scores of held-out runs whose class stays in their fold's training, by class
        models fitted without them; None and why, when no fold gives any."""
        from sklearn.model_selection import GroupKFold

        scores = []
        kept_class = False  # some fold held out a run of a class its training keeps
        folds = GroupKFold(min(MAX_THRESHOLD_FOLDS, len(np.unique(groups))))
        for train, test in folds.split(Xa, y, groups):
            # a class the fold never saw is novel to it by construction: no evidence
            test = test[np.isin(y[test], np.unique(y[train]))]
            if not len(test):
                continue
            kept_class = True
            try:
                part, dof = self._fit_novelty(Xa[train], y[train], groups[train])
            except ValueError:
                continue
            if dof:  # a fold model without the between-run term is not the full model's
                scores.append(part.score(Xa[test]))
        if scores:
            return np.concatenate(scores), ""
        if kept_class:  # e.g. 2 runs of one class, 1 of the others
            return None, (
                "no fold's training keeps a class of >= 2 runs beside a held-out run of a "
                "trained class (needs 3 runs of one class, or 2 runs of each of two classes)"
            )
        return None, "no fold holds out a run of a class its training keeps"

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "threshold_") and self.unfit_reason_ is None

    def distance(self, X: Any) -> np.ndarray:
        """Novelty score: Mahalanobis distance to the nearest class, per feature."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        return self.novelty_.score(self._matrix(X, reset=False))

    def is_unknown(self, X: Any) -> np.ndarray:
        """True where no trained class explains the window (or it has no finite feature);
        all False for a gate that could not be fitted (``unfit_reason_``)."""
        if getattr(self, "unfit_reason_", None) is not None:
            return np.zeros(len(X), dtype=bool)
        return ~(self.distance(X) <= self.threshold_)
