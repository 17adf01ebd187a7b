"""Feature-table plumbing shared by the classifiers, and the gradient-boosting reference.

Every tracksense classifier takes a feature table (a pandas DataFrame, one row per window)
and picks its feature columns by name; a table that lacks one of them is refused with one
line (:class:`~tracksense.errors.FeatureError`). Plain numpy arrays are accepted as well,
their columns taken as given (this is what scikit-learn's estimator checks feed).

:class:`GradientBoostingReference` is the generic baseline the physics-aware classifiers
must beat: scikit-learn's histogram gradient boosting on every numeric feature, NaN handled
natively. After fitting, only its trees are kept, as plain structured numpy arrays, so that a
saved model (see :mod:`tracksense.classifiers.persistence`) predicts exactly as the fitted one
without pickle.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

# The estimator base classes are needed at class-definition time; sklearn.base is light.
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers.kernels import (
    Forest,
    JointLogLikelihoodMixin,
    boosting_scores,
)
from tracksense.errors import FeatureError

# META_COLUMNS: the table's own list of columns that describe a window, never a feature
# of it (label bookkeeping and sample counts included), so that an estimator fitted on an
# extracted table never learns label_fraction.
from tracksense.features.table import META_COLUMNS

__all__ = [
    "META_COLUMNS",
    "PAPER_FEATURES",
    "FeatureTableMixin",
    "GradientBoostingReference",
    "is_table",
    "numeric_feature_columns",
]

LABEL_COLUMN = "label"
# The four numbers per sample of Galati & Reina 2019.
PAPER_FEATURES = ("equivalent_track", "current_mean", "acc_h1_db", "current_psd_db")


def numeric_feature_columns(table: Any) -> list[Any]:
    """Labels of the numeric, non-metadata columns of a feature table (table order)."""
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    return [
        c
        for c in table.columns
        if str(c) not in META_COLUMNS
        and is_numeric_dtype(table[c].dtype)
        and not is_bool_dtype(table[c].dtype)
    ]


def is_table(X: Any) -> bool:
    """Whether ``X`` is a DataFrame-like table (named columns, positional rows)."""
    return hasattr(X, "columns") and hasattr(X, "iloc")


def require_columns(table: Any, names: Sequence[str], who: str) -> None:
    """Raise FeatureError naming every column of ``names`` that ``table`` lacks."""
    missing = [str(n) for n in names if n not in table.columns]
    if missing:
        raise FeatureError(f"{who}: feature table lacks column(s): {', '.join(missing)}")


class FeatureTableMixin:
    """Column selection and validation for estimators fed feature tables.

    The estimator defines a ``features`` parameter: ``"full"`` (every numeric non-metadata
    column), ``"paper"`` (:data:`PAPER_FEATURES`) or an explicit list of column names.
    """

    features: Any

    def __sklearn_tags__(self) -> Any:
        tags = super().__sklearn_tags__()  # type: ignore[misc]
        tags.input_tags.allow_nan = True  # NaN = feature invalid for that window
        return tags

    def _wanted(self, table: Any) -> list[Any]:
        if isinstance(self.features, str):
            if self.features == "full":
                return numeric_feature_columns(table)
            if self.features == "paper":
                return list(PAPER_FEATURES)
            raise ValueError(f"features={self.features!r}: use 'full', 'paper' or a list")
        return list(self.features)

    def _fit_matrix(self, X: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validate a training table; set classes_; return (X float array, class index)."""
        from sklearn.utils.multiclass import check_classification_targets
        from sklearn.utils.validation import validate_data

        if y is None and is_table(X) and LABEL_COLUMN in X.columns:
            y = X[LABEL_COLUMN].to_numpy()
        if y is None:
            raise ValueError(
                f"{type(self).__name__} requires y to be passed, but the target y is None"
            )
        if is_table(X):
            names = self._wanted(X)
            require_columns(X, names, type(self).__name__)
            if not names:
                raise FeatureError(f"{type(self).__name__}: feature table has no feature column")
            X = X[names]
        Xa, ya = validate_data(
            self, X, y, dtype=np.float64, ensure_all_finite="allow-nan", ensure_min_samples=1
        )
        check_classification_targets(ya)
        self.classes_, y_idx = np.unique(ya, return_inverse=True)
        return Xa, y_idx

    def _predict_matrix(self, X: Any) -> np.ndarray:
        """Validate a table at predict time, selecting the training columns by name."""
        from sklearn.utils.validation import check_is_fitted, validate_data

        check_is_fitted(self)
        names = getattr(self, "feature_names_in_", None)
        if is_table(X) and names is not None:
            require_columns(X, list(names), type(self).__name__)
            # Columns are picked by name, so the name checks of validate_data are done;
            # skipping it saves ~1.5 ms a call, which is the live loop's whole budget.
            Xa = X[list(names)].to_numpy(dtype=np.float64)
            if np.isinf(Xa).any():
                raise ValueError("Input X contains infinity or a value too large.")
            return Xa
        return validate_data(self, X, reset=False, dtype=np.float64, ensure_all_finite="allow-nan")

    def feature_names(self) -> list[str]:
        """Feature names used by the fitted model (``x0..`` when fitted on an array)."""
        names = getattr(self, "feature_names_in_", None)
        if names is not None:
            return [str(n) for n in names]
        return [f"x{i}" for i in range(int(self.n_features_in_))]  # type: ignore[attr-defined]


def _forest_of(trees: list[list[Any]]) -> Forest | None:
    """The lock-step traversal (:class:`~tracksense.classifiers.kernels.Forest`) of the
    TreePredictors of each boosting iteration."""
    return Forest.from_node_arrays([[t.nodes for t in it] for it in trees])


class GradientBoostingReference(
    FeatureTableMixin, JointLogLikelihoodMixin, ClassifierMixin, BaseEstimator
):
    """Histogram gradient boosting on all numeric features (NaN handled natively).

    Parameters
    ----------
    features : {"full", "paper"} or list of str, default "full"
        Feature columns taken from a table.
    learning_rate, max_iter, max_leaf_nodes, max_depth, min_samples_leaf, l2_regularization,
    max_features
        Passed to :class:`sklearn.ensemble.HistGradientBoostingClassifier`. The defaults are
        strongly regularised (shallow trees, large leaves, 20 % of the features per split):
        on BorealTC they lift run-grouped accuracy from 0.86 to 0.89, because what limits
        it is generalisation to unseen runs, not fit. ``min_samples_leaf`` is capped at 5 %
        of the training windows: 60 suits thousands of windows, but would forbid every
        split of a small table and leave a constant model.
    random_state : int or None
        Seed of the boosting (only used by its internal subsampling of bins).
    n_threads : int or None
        OpenMP threads for fitting (None: all cores); prediction runs on one thread.

    Attributes
    ----------
    classes_ : ndarray
    trees_ : list of list of TreePredictor
        Trees of each boosting iteration (one per class for more than two classes).
    baseline_ : ndarray of shape (1, n_trees_per_iteration)
        Raw score before the first tree.
    """

    def __init__(
        self,
        features: str | Sequence[str] = "full",
        *,
        learning_rate: float = 0.05,
        max_iter: int = 200,
        max_leaf_nodes: int | None = 31,
        max_depth: int | None = 3,
        min_samples_leaf: int = 60,
        l2_regularization: float = 0.0,
        max_features: float = 0.2,
        random_state: int | None = 0,
        n_threads: int | None = None,
    ) -> None:
        self.features = features
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.max_leaf_nodes = max_leaf_nodes
        self.max_depth = max_depth
        self.min_samples_leaf = min_samples_leaf
        self.l2_regularization = l2_regularization
        self.max_features = max_features
        self.random_state = random_state
        self.n_threads = n_threads

    def fit(self, X: Any, y: Any = None) -> GradientBoostingReference:
        """Fit the boosted trees on a feature table (or array) and labels."""
        from sklearn.ensemble import HistGradientBoostingClassifier

        Xa, y_idx = self._fit_matrix(X, y)
        if len(self.classes_) == 1:
            # One class: nothing to separate; predict it with certainty.
            self.trees_ = []
            self.baseline_ = np.zeros((1, 1))
            self.n_iter_ = 0
            self.forest_ = None
            return self
        model = HistGradientBoostingClassifier(
            learning_rate=self.learning_rate,
            max_iter=self.max_iter,
            max_leaf_nodes=self.max_leaf_nodes,
            max_depth=self.max_depth,
            min_samples_leaf=min(self.min_samples_leaf, max(1, len(y_idx) // 20)),
            l2_regularization=self.l2_regularization,
            max_features=self.max_features,
            early_stopping=False,
            categorical_features=None,
            random_state=self.random_state,
        )
        from threadpoolctl import threadpool_limits

        # A feature that is NaN in every training window (e.g. a harmonic above this
        # vehicle's Nyquist) carries nothing; scikit-learn's binning fails on it, so it
        # becomes a constant the trees never split on.
        Xa = np.where(np.isnan(Xa).all(axis=0, keepdims=True), 0.0, Xa)

        # OpenMP threads of the boosting (None: sklearn's default, all cores).
        with threadpool_limits(limits=self.n_threads, user_api="openmp"):
            model.fit(Xa, y_idx)
        # Keep only the trees (plain structured arrays) so that a reloaded model, rebuilt
        # from these arrays, follows the very same prediction path.
        self.n_iter_ = int(model.n_iter_)
        self.trees_ = [list(it) for it in model._predictors]
        self.baseline_ = np.asarray(model._baseline_prediction, dtype=np.float64).reshape(1, -1)
        self.forest_ = _forest_of(self.trees_)
        return self

    def _raw(self, Xa: np.ndarray) -> np.ndarray:
        raw = np.zeros((Xa.shape[0], self.baseline_.shape[1])) + self.baseline_
        if self.forest_ is not None:
            raw += self.forest_.raw(np.ascontiguousarray(Xa, dtype=np.float64))
        return raw

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        """Log class probabilities up to a per-row constant (the boosting raw scores)."""
        Xa = self._predict_matrix(X)
        return boosting_scores(Xa, self.baseline_, self.forest_, len(self.classes_))

    # -- persistence hooks (see persistence.py): plain arrays only -----------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
        counts = [len(t) for t in self.trees_]
        flat = [tree for trees in self.trees_ for tree in trees]
        nodes = [t.nodes for t in flat]
        arrays = {
            "baseline": self.baseline_,
            "tree_sizes": np.array([len(n) for n in nodes], dtype=np.int64),
            "trees_per_iteration": np.array(counts, dtype=np.int64),
        }
        if nodes:
            arrays["nodes"] = np.concatenate(nodes)
        return {}, arrays, {}

    def _restore(
        self, state: dict[str, Any], arrays: dict[str, np.ndarray], texts: dict[str, str]
    ) -> None:
        from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE
        from sklearn.ensemble._hist_gradient_boosting.predictor import TreePredictor

        from tracksense.errors import ModelError

        self.baseline_ = arrays["baseline"]
        sizes = arrays["tree_sizes"]
        flat: list[Any] = []
        if len(sizes):
            nodes = arrays["nodes"]
            if nodes.dtype != PREDICTOR_RECORD_DTYPE:
                # The node layout belongs to scikit-learn; another version may change it.
                raise ModelError(
                    "gradient-boosting trees were saved with a scikit-learn "
                    "whose tree-node layout differs from this one"
                )
            bounds = np.concatenate([[0], np.cumsum(sizes)])
            empty = np.zeros((0, 8), dtype=np.uint32)
            for a, b in itertools.pairwise(bounds):
                flat.append(TreePredictor(np.ascontiguousarray(nodes[a:b]), empty, empty))
        self.n_iter_ = len(arrays["trees_per_iteration"])
        self.trees_ = []
        i = 0
        for count in arrays["trees_per_iteration"]:
            self.trees_.append(flat[i : i + int(count)])
            i += int(count)
        self.forest_ = _forest_of(self.trees_) if flat else None
