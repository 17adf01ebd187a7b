"""Probability calibration by temperature scaling, fitted inside the training data only.

:class:`TemperatureScaledClassifier` wraps any tracksense classifier. In :meth:`fit` it
gets held-out log-probabilities on the training table with an inner split grouped by
``recording`` (StratifiedGroupKFold; StratifiedKFold without recordings), finds the
temperature T minimising their negative log-likelihood, then refits the wrapped classifier
on the whole training table. ``predict_proba = softmax(log p / T)``: T > 1 softens an
over-confident model, and the arg-max (hence accuracy) is unchanged.

The inner split has many folds of which only a few are fitted: each inner model then learns
from 90 % of the training runs, so its confidence on runs it has not seen is close to the
final model's. With 3 folds the inner models, trained on 2/3 of the runs, generalise worse
than the final model and T comes out too high: on BorealTC (GBM, run-grouped) T = 2.4 and an
underconfident model (ECE 0.11), where the test folds themselves would pick T = 1.5; 3
fitted folds of 10 give T = 1.6 and ECE 0.02-0.03 for the same 3 + 1 fits. Used inside
:func:`~tracksense.classifiers.evaluation.cross_validate_classifier`, the calibration
never sees the test fold.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers.kernels import calibrated_log_proba
from tracksense.classifiers.reference import (
    LABEL_COLUMN,
    JointLogLikelihoodMixin,
    _is_table,
)

__all__ = ["TemperatureScaledClassifier"]

GROUP_COLUMN = "recording"
_LOG_FLOOR = np.log(1e-12)  # log-probability of a class missing from an inner fold


def _mixture_nll(logp: np.ndarray, y_idx: np.ndarray, log_t: float, epsilon: float) -> float:
    lp = calibrated_log_proba(logp, float(np.exp(log_t)), epsilon)
    return float(-lp[np.arange(len(y_idx)), y_idx].mean())


def _fit_calibration(
    logp: np.ndarray, y_idx: np.ndarray, *, uniform_mixture: bool
) -> tuple[float, float]:
    """(T, epsilon) minimising the held-out negative log-likelihood."""
    from scipy.optimize import minimize, minimize_scalar

    best = minimize_scalar(
        lambda log_t: _mixture_nll(logp, y_idx, log_t, 0.0), bounds=(-3.0, 3.0), method="bounded"
    )
    if not uniform_mixture:
        return float(np.exp(best.x)), 0.0
    # epsilon = 0.5 sigmoid(u) stays in (0, 0.5); start from the temperature-only optimum
    res = minimize(
        lambda v: _mixture_nll(logp, y_idx, float(np.clip(v[0], -3, 3)), 0.5 / (1 + np.exp(-v[1]))),
        x0=np.array([best.x, -6.0]),
        method="Nelder-Mead",
        options={"xatol": 1e-4, "fatol": 1e-7},
    )
    if res.fun >= best.fun:
        return float(np.exp(best.x)), 0.0
    return float(np.exp(np.clip(res.x[0], -3, 3))), float(0.5 / (1 + np.exp(-res.x[1])))


class TemperatureScaledClassifier(JointLogLikelihoodMixin, ClassifierMixin, BaseEstimator):
    """Temperature scaling of a wrapped classifier, calibrated by inner cross-validation.

    Parameters
    ----------
    estimator : classifier
        Unfitted classifier with ``predict_log_proba``; cloned, never modified.
    inner_folds : int
        Folds of the inner split; each inner model learns from ``1 - 1 / inner_folds`` of
        the training data (capped at the number of recordings when grouped).
    calibration_folds : int or None
        How many of the inner folds are fitted (None: all). The temperature is one number;
        the windows of 3 folds of 10 (~30 % of the training table) fix it, at the cost of
        3 fits instead of 10.
    seed : int
        Shuffling seed of the inner split.
    group_split : bool
        Group the inner split by ``recording`` (the default: calibrated for runs the model
        has not seen). False splits by window, matching a window-level outer protocol;
        calibrating for unseen runs there would make the model underconfident.
    uniform_mixture : bool
        Also fit a share ``epsilon`` of the uniform distribution mixed into the scaled
        probabilities (jointly with T, by the same likelihood). A model that mistakes a
        whole unseen run does so with confidence; one temperature cannot soften those
        windows without also softening the right ones, a floor can.

    Attributes
    ----------
    temperature_ : float
    epsilon_ : float
        Uniform share, in [0, 0.5]; 0 without ``uniform_mixture``.
    """

    def __init__(
        self,
        estimator: Any,
        *,
        inner_folds: int = 10,
        calibration_folds: int | None = 3,
        seed: int = 0,
        group_split: bool = True,
        uniform_mixture: bool = True,
    ) -> None:
        self.estimator = estimator
        self.inner_folds = inner_folds
        self.calibration_folds = calibration_folds
        self.seed = seed
        self.group_split = group_split
        self.uniform_mixture = uniform_mixture

    def fit(self, X: Any, y: Any = None) -> TemperatureScaledClassifier:
        from sklearn.base import clone
        from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

        if y is None and _is_table(X) and LABEL_COLUMN in X.columns:
            y = X[LABEL_COLUMN].to_numpy()
        if y is None:
            raise ValueError(
                f"{type(self).__name__} requires y to be passed, but the target y is None"
            )
        from sklearn.utils.multiclass import check_classification_targets
        from sklearn.utils.validation import validate_data

        if not _is_table(X):
            X, y = validate_data(self, X, y, ensure_all_finite="allow-nan")
        y = np.asarray(y)
        check_classification_targets(y)
        classes = np.unique(y)
        n = len(y)
        take = (lambda idx: X.iloc[idx]) if _is_table(X) else (lambda idx: X[idx])
        if self.inner_folds < 2:
            raise ValueError(f"inner_folds={self.inner_folds}: must be >= 2")
        if self.calibration_folds is not None and self.calibration_folds < 1:
            raise ValueError(f"calibration_folds={self.calibration_folds}: must be >= 1")
        groups = X[GROUP_COLUMN].to_numpy() if _is_table(X) and GROUP_COLUMN in X.columns else None
        n_groups = 0 if groups is None else len(np.unique(groups))
        if self.group_split and n_groups >= 2:
            splits = StratifiedGroupKFold(
                min(self.inner_folds, n_groups), shuffle=True, random_state=self.seed
            ).split(np.zeros(n), y, groups)
        else:
            # StratifiedKFold refuses more folds than the largest class has windows.
            most = int(np.unique(y, return_counts=True)[1].max())
            splits = StratifiedKFold(
                max(2, min(self.inner_folds, most)), shuffle=True, random_state=self.seed
            ).split(np.zeros(n), y)
        logp = np.full((n, len(classes)), _LOG_FLOOR)
        held = np.zeros(n, dtype=bool)
        for k, (train, test) in enumerate(splits):
            if self.calibration_folds is not None and k >= self.calibration_folds:
                break
            est = clone(self.estimator).fit(take(train), y[train])
            cols = np.searchsorted(classes, est.classes_)
            logp[np.ix_(test, cols)] = np.maximum(est.predict_log_proba(take(test)), _LOG_FLOOR)
            held[test] = True
        logp, y_idx = logp[held], np.searchsorted(classes, y[held])

        self.temperature_, self.epsilon_ = _fit_calibration(
            logp, y_idx, uniform_mixture=self.uniform_mixture
        )
        self.estimator_ = clone(self.estimator).fit(X, y)
        self.classes_ = self.estimator_.classes_
        self.n_features_in_ = self.estimator_.n_features_in_
        if hasattr(self.estimator_, "feature_names_in_"):
            self.feature_names_in_ = self.estimator_.feature_names_in_
        return self

    def __sklearn_tags__(self) -> Any:
        from sklearn.utils import get_tags

        tags = super().__sklearn_tags__()
        tags.input_tags.allow_nan = get_tags(self.estimator).input_tags.allow_nan
        return tags

    _non_json_params = ("estimator",)

    def feature_names(self) -> list[str]:
        """Feature names of the wrapped fitted model."""
        return self.estimator_.feature_names()

    # -- persistence hooks: the wrapped model's state, namespaced ------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
        from tracksense.classifiers.persistence import _jsonable, _kind_of

        inner = self.estimator_
        state, arrays, texts = inner._state()
        skip = getattr(inner, "_non_json_params", ())
        meta = {
            "temperature": self.temperature_,
            "epsilon": self.epsilon_,
            "inner_kind": _kind_of(inner),
            "inner_params": {
                k: _jsonable(v) for k, v in inner.get_params(deep=False).items() if k not in skip
            },
            "inner_state": state,
            "inner_classes": _jsonable(list(inner.classes_)),
            "inner_n_features_in": int(inner.n_features_in_),
            "inner_feature_names": (
                None
                if getattr(inner, "feature_names_in_", None) is None
                else [str(n) for n in inner.feature_names_in_]
            ),
        }
        return meta, arrays, texts

    def _restore(
        self, state: dict[str, Any], arrays: dict[str, np.ndarray], texts: dict[str, str]
    ) -> None:
        from importlib import import_module

        from tracksense.classifiers.persistence import REGISTRY
        from tracksense.errors import ModelError

        kind = state["inner_kind"]
        if kind not in REGISTRY or kind == "calibrated":
            raise ModelError(f"calibrated model wraps an unknown kind {kind!r}")
        module, name = REGISTRY[kind]
        inner = getattr(import_module(module), name)(**state["inner_params"])
        inner.classes_ = np.asarray(state["inner_classes"])
        inner.n_features_in_ = int(state["inner_n_features_in"])
        if state["inner_feature_names"] is not None:
            inner.feature_names_in_ = np.asarray(state["inner_feature_names"], dtype=object)
        inner._restore(state["inner_state"], arrays, texts)
        self.estimator = inner
        self.estimator_ = inner
        self.temperature_ = float(state["temperature"])
        self.epsilon_ = float(state.get("epsilon", 0.0))  # files before the uniform share

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        """The wrapped model's log-probabilities over the temperature, with the uniform share."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        return calibrated_log_proba(
            self.estimator_.predict_log_proba(X), self.temperature_, self.epsilon_
        )
