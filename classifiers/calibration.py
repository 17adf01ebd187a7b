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

from collections.abc import Callable
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers.kernels import (
    EPSILON_BOUND,
    LOG_T_BOUND,
    calibrated_log_proba,
    calibration_bounds_hit,
)
from tracksense.classifiers.reference import (
    LABEL_COLUMN,
    JointLogLikelihoodMixin,
    is_table,
)
from tracksense.errors import FeatureError

__all__ = ["TemperatureScaledClassifier", "class_share_weights", "fit_calibration"]

GROUP_COLUMN = "recording"
_LOG_FLOOR = np.log(1e-12)  # smallest held-out log-probability scored


def class_share_weights(y_idx: np.ndarray, train_idx: np.ndarray) -> np.ndarray:
    """Weight of each held-out window (class ``y_idx``) so that every class weighs in the
    fit as it does in the training table (class ``train_idx``), mean 1.

    Which runs the inner folds hold out sets the classes' shares among the held-out windows:
    a class of 2 runs has one held out on purpose, and one long run can be a fifth of the
    scored windows, so its errors would set T and epsilon for every class. The weights
    correct that share (importance weights for the classes' proportions), not the windows
    within a class: those stay what new runs of it look like.
    """
    y_idx = np.asarray(y_idx, dtype=int)
    if not len(y_idx):
        return np.ones(0)
    K = int(max(y_idx.max(), np.max(train_idx, initial=0))) + 1
    scored = np.bincount(y_idx, minlength=K).astype(float)
    share = np.bincount(np.asarray(train_idx, dtype=int), minlength=K).astype(float)
    share = np.where(scored > 0, share, 0.0)  # classes never scored do not count
    share /= share.sum()
    w = share[y_idx] / (scored[y_idx] / len(y_idx))
    return w / w.mean()


def _mixture_nll(
    logp: np.ndarray, y_idx: np.ndarray, log_t: float, epsilon: float, w: np.ndarray
) -> float:
    lp = calibrated_log_proba(logp, float(np.exp(log_t)), epsilon)
    return float(-(w * lp[np.arange(len(y_idx)), y_idx]).mean())


def fit_calibration(
    logp: np.ndarray,
    y_idx: np.ndarray,
    *,
    uniform_mixture: bool,
    weights: np.ndarray | None = None,
) -> tuple[float, float]:
    """(T, epsilon) minimising the (``weights``-weighted) negative log-likelihood of
    held-out log-probabilities ``logp`` (n, K) of classes ``y_idx``; epsilon = 0 without
    ``uniform_mixture``."""
    from scipy.optimize import minimize, minimize_scalar
    from scipy.special import expit  # 1 / (1 + e^-u) without overflow

    w = np.ones(len(y_idx)) if weights is None else np.asarray(weights, dtype=float)
    best = minimize_scalar(
        lambda log_t: _mixture_nll(logp, y_idx, log_t, 0.0, w),
        bounds=(-LOG_T_BOUND, LOG_T_BOUND),
        method="bounded",
    )
    if not uniform_mixture:
        return float(np.exp(best.x)), 0.0
    # epsilon = 0.5 sigmoid(u) stays in (0, 0.5); start from the temperature-only optimum
    res = minimize(
        lambda v: _mixture_nll(
            logp,
            y_idx,
            float(np.clip(v[0], -LOG_T_BOUND, LOG_T_BOUND)),
            EPSILON_BOUND * float(expit(v[1])),
            w,
        ),
        x0=np.array([best.x, -6.0]),
        method="Nelder-Mead",
        options={"xatol": 1e-4, "fatol": 1e-7},
    )
    if res.fun >= best.fun:
        return float(np.exp(best.x)), 0.0
    log_t = float(np.clip(res.x[0], -LOG_T_BOUND, LOG_T_BOUND))
    return float(np.exp(log_t)), EPSILON_BOUND * float(expit(res.x[1]))


def _fit_inner(
    inner: list[tuple[Any, np.ndarray, np.ndarray]],
    y: np.ndarray,
    classes: np.ndarray,
    *,
    uniform_mixture: bool,
) -> tuple[float, float]:
    """(T, epsilon) on the scored held-out windows of the inner folds; (1, 0) when they hold
    fewer than two classes (nothing to calibrate against)."""
    if not inner:
        return 1.0, 0.0
    rows, y_idx = [], []
    for est, test, lp in inner:
        # columns of classes the inner model never saw: probability 0, not a floor
        full = np.full((len(test), len(classes)), -np.inf)
        full[:, np.searchsorted(classes, est.classes_)] = np.maximum(lp, _LOG_FLOOR)
        rows.append(full)
        y_idx.append(np.searchsorted(classes, y[test]))
    logp, idx = np.concatenate(rows), np.concatenate(y_idx)
    if len(np.unique(idx)) < 2:
        return 1.0, 0.0
    weights = class_share_weights(idx, np.searchsorted(classes, y))
    return fit_calibration(logp, idx, uniform_mixture=uniform_mixture, weights=weights)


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
        How many of the inner folds are fitted at least (None: all). The temperature is one
        number; the windows of 3 folds of 10 (~30 % of the training table) fix it, at the
        cost of 3 fits instead of 10. More folds are fitted until every class recorded in
        two runs or more has had a run held out: a class of few runs is the one whose
        unseen runs the model is most often wrong about.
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

    dwell_s : float or None
        Mean terrain dwell [s] (the vehicle's ``classification.terrain_dwell_s``). Given,
        the temporal filter's decision fallback is fitted too: the filter (the HMM, or the
        physics recursion of a physics model) runs over the held-out runs of every inner
        fold (each training run held out once: the folds past ``calibration_folds`` are
        fitted for the floor alone) with ``p_stay = exp(-hop / dwell_s)``, on the evidence
        the final model's filter reads (calibrated probabilities for the HMM, the bank's
        likelihoods through T and the share for the recursion), and the share of each
        window's own probability in its reported posterior minimises their log loss
        (:func:`~.decision_fit.fit_decision_fallback`). Windows of one
        run share its payload, moisture and track tension: their evidence is not
        independent, and a filter that multiplies it is overconfident on a run it mistakes.

    Attributes
    ----------
    temperature_ : float
    epsilon_ : float
        Uniform share, in [0, 0.5]; 0 without ``uniform_mixture``.
    decision_floor_ : float
        Uniform share of the temporal filter's posterior, in [0, 0.5]: 0 in a new fit
        (files written before the fallback carry one).
    decision_fallback_ : float
        Share of each window's own probability in the temporal filter's posterior, in
        [0, 1] (0 without ``dwell_s``).
    calibration_ : dict
        What was fitted and on how many held-out windows (``scored_windows``; windows of a
        class their inner model never saw are ``unscored_windows``); the inner folds of T
        and the share (``inner_folds_fitted``) and of the floor
        (``decision_floor_folds_fitted``).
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
        dwell_s: float | None = None,
    ) -> None:
        self.estimator = estimator
        self.inner_folds = inner_folds
        self.calibration_folds = calibration_folds
        self.seed = seed
        self.group_split = group_split
        self.uniform_mixture = uniform_mixture
        self.dwell_s = dwell_s

    def fit(
        self, X: Any, y: Any = None, *, on_fold: Callable[[int], None] | None = None
    ) -> TemperatureScaledClassifier:
        """Fit the inner folds, the temperature (and share), then the model on all of X;
        ``on_fold(k)`` is called after inner fold k (progress)."""
        from sklearn.base import clone

        if y is None and is_table(X) and LABEL_COLUMN in X.columns:
            y = X[LABEL_COLUMN].to_numpy()
        if y is None:
            raise ValueError(
                f"{type(self).__name__} requires y to be passed, but the target y is None"
            )
        from sklearn.utils.multiclass import check_classification_targets
        from sklearn.utils.validation import validate_data

        if not is_table(X):
            X, y = validate_data(self, X, y, ensure_all_finite="allow-nan")
        y = np.asarray(y)
        check_classification_targets(y)
        classes = np.unique(y)
        take = (lambda idx: X.iloc[idx]) if is_table(X) else (lambda idx: X[idx])
        if self.inner_folds < 2:
            raise ValueError(f"inner_folds={self.inner_folds}: must be >= 2")
        if self.calibration_folds is not None and self.calibration_folds < 1:
            raise ValueError(f"calibration_folds={self.calibration_folds}: must be >= 1")
        groups = X[GROUP_COLUMN].to_numpy() if is_table(X) and GROUP_COLUMN in X.columns else None
        n_groups = 0 if groups is None else len(np.unique(groups))
        splits = self._inner_splits(y, groups, n_groups)
        inner: list[tuple[Any, np.ndarray, np.ndarray]] = []
        unscored = 0
        # every class that can be held out (>= 2 runs) is, before the fitting stops: the
        # classes with fewest runs are the ones whose generalisation calibration must see
        if groups is not None and self.group_split and n_groups >= 2:
            runs_of = {c: len(np.unique(groups[y == c])) for c in classes}
            needed = {c for c, r in runs_of.items() if r >= 2}
        else:
            needed = set(classes.tolist())
        scored: set[Any] = set()
        # the decision floor, when fitted, reads every inner fold (each run held out once)
        floor_windowing = self._floor_windowing(X, n_groups)
        n_calibration = None  # inner folds the temperature and share are fitted on
        for k, (train, test) in enumerate(splits):
            if (
                n_calibration is None
                and self.calibration_folds is not None
                and k >= self.calibration_folds
                and needed <= scored
            ):
                n_calibration = len(inner)
                if floor_windowing is None:
                    break
            est = clone(self.estimator).fit(take(train), y[train])
            # A class missing from the inner training fold gives no evidence about the
            # others: its windows are not scored (they would all sit at the log floor).
            known = np.isin(y[test], est.classes_)
            if n_calibration is None:
                unscored += int((~known).sum())
            if known.any():
                test = test[known]
                if n_calibration is None:
                    scored.update(np.unique(y[test]).tolist())
                inner.append((est, test, np.asarray(est.predict_log_proba(take(test)))))
            if on_fold is not None:
                on_fold(k)
        floor_inner = inner
        inner = inner if n_calibration is None else inner[:n_calibration]
        self.temperature_, self.epsilon_ = _fit_inner(
            inner, y, classes, uniform_mixture=self.uniform_mixture
        )
        self.calibration_ = {
            "temperature": self.temperature_,
            "epsilon": self.epsilon_,
            "scored_windows": int(sum(len(t) for _, t, _ in inner)),
            "unscored_windows": unscored,
            "inner_folds_fitted": len(inner),
            "held_out_classes": sorted(str(c) for c in scored),
            "at_bound": calibration_bounds_hit(self.temperature_, self.epsilon_),
        }
        self.estimator_ = clone(self.estimator).fit(X, y)
        self.classes_ = self.estimator_.classes_
        # a new fit mixes in the window's own probability; the uniform floor is 0 (the
        # share of files from before the fallback)
        self.decision_floor_ = 0.0
        self.decision_fallback_ = (
            0.0
            if floor_windowing is None
            else self._fit_decision_floor(floor_inner, X, y, floor_windowing)
        )
        self.calibration_["decision_floor"] = self.decision_floor_
        self.calibration_["decision_fallback"] = self.decision_fallback_
        self.calibration_["decision_floor_folds_fitted"] = (
            len(floor_inner) if floor_windowing is not None else 0
        )
        self.n_features_in_ = self.estimator_.n_features_in_
        if hasattr(self.estimator_, "feature_names_in_"):
            self.feature_names_in_ = self.estimator_.feature_names_in_
        return self

    def _inner_splits(self, y: np.ndarray, groups: np.ndarray | None, n_groups: int) -> Any:
        """The inner (train, test) index pairs: grouped by run unless told not to."""
        from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

        n = len(y)
        # both splitters refuse more folds than the largest class has windows (a pilot
        # campaign of a few short runs): fewer folds then
        most = int(np.unique(y, return_counts=True)[1].max())
        if most < 2:
            raise FeatureError(
                f"too few windows to calibrate: {n} sample(s), no class has 2; train with "
                "--no-calibration or on more data"
            )
        if self.group_split and n_groups >= 2:
            return StratifiedGroupKFold(
                max(2, min(self.inner_folds, n_groups, most)), shuffle=True, random_state=self.seed
            ).split(np.zeros(n), y, groups)
        return StratifiedKFold(
            max(2, min(self.inner_folds, most)), shuffle=True, random_state=self.seed
        ).split(np.zeros(n), y)

    def _floor_windowing(self, X: Any, n_groups: int) -> dict[str, Any] | None:
        """The table's windowing when the filter's decision floor can be fitted (a dwell,
        inner folds grouped by run, run times in the table); else None."""
        # window-level inner folds hold scattered windows, not runs to filter
        if self.dwell_s is None or not self.group_split or n_groups < 2 or not is_table(X):
            return None
        from tracksense.features.table import table_windowing

        windowing = table_windowing(X)
        return windowing if windowing is not None and "hop_s" in windowing else None

    def _fit_decision_floor(
        self,
        inner: list[tuple[Any, np.ndarray, np.ndarray]],
        X: Any,
        y: np.ndarray,
        windowing: dict[str, Any],
    ) -> float:
        """The filter's decision fallback on the held-out runs of every inner fold ``inner``.

        The floor is the share of the decision that a run mistaken as a whole needs: its
        unit of evidence is the run, not the window. T and the uniform share are fitted per
        window, and a few folds' windows fix them; the floor is a rate over runs, and the
        runs of a few folds (about 60 % of them with 4 runs per class) leave it to whichever
        runs those folds happened to hold: on BorealTC with 1 asphalt run and 4 of each
        other class, the five outer folds' floors spread over 0.13-0.39 and the decisions
        of right and wrong runs landed in different confidence bins (decision ECE 0.14;
        every training run held out once: floors 0.21-0.36, ECE 0.07). A class with one
        training run still cannot be held out: its new runs' errors stay invisible here.

        The share goes to each window's own calibrated probability, not to the uniform: a
        run whose shared ground or vehicle state misleads its accumulated evidence is still
        described, window by window, by the calibrated probabilities (their ECE is that of
        the per-window figures). Same case: fallbacks 0.49-0.98, decision ECE 0.119 ->
        0.057 (uniform floor 0.18-0.36 before).
        """
        if not inner:
            return 0.0
        from tracksense.classifiers.decision_fit import fit_decision_fallback
        from tracksense.classifiers.temporal import (
            evidence_tempering,
            filter_runs,
            make_filter,
            persistence_probability,
            physics_model_of,
        )
        from tracksense.features.context import PREFIX

        p_stay = persistence_probability(hop_s=windowing["hop_s"], dwell_s=self.dwell_s)
        posts, windows, truth = [], [], []
        for est, test, lp in inner:
            reads_context = any(str(f).startswith(PREFIX) for f in est.feature_names())
            kappa = evidence_tempering(
                window_s=windowing["window_s"],
                hop_s=windowing["hop_s"],
                context_windows=windowing.get("context_windows", 0) if reads_context else 0,
            )
            # the physics recursion reads the bank's likelihoods calibrated as the final
            # model's will be (T, share); the HMM is given the calibrated probabilities
            calibration = (self.temperature_, self.epsilon_)
            filt = make_filter(est, p_stay=p_stay, kappa=kappa, calibration=calibration)
            rows = X.iloc[test]
            if physics_model_of(est) is not None:
                E = filt.batch_evidence(None, rows)
            else:  # the HMM reads what the final model will give: calibrated probabilities
                E = filt.batch_evidence(
                    np.exp(calibrated_log_proba(lp, self.temperature_, self.epsilon_))
                )
            post = filter_runs(
                filt,
                E,
                np.ones(len(test), dtype=bool),
                rows[GROUP_COLUMN].to_numpy(),
                rows["t_start"].to_numpy(dtype=float),
            )
            # in the final model's class order (an inner model may miss a class)
            cols = np.searchsorted(self.classes_, est.classes_)
            for out, values in (
                (posts, post),
                (windows, np.array([filt.window_proba(e) for e in E])),
            ):
                full = np.zeros((len(test), len(self.classes_)))
                full[:, cols] = values
                out.append(full)
            truth.append(np.searchsorted(self.classes_, y[test]))
        truth_idx = np.concatenate(truth)
        weights = class_share_weights(truth_idx, np.searchsorted(self.classes_, y))
        return fit_decision_fallback(
            np.concatenate(posts), np.concatenate(windows), truth_idx, weights=weights
        )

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
        from tracksense.classifiers.persistence import jsonable, kind_of, plain_params

        inner = self.estimator_
        state, arrays, texts = inner._state()
        meta = {
            "temperature": self.temperature_,
            "epsilon": self.epsilon_,
            "decision_floor": self.decision_floor_,
            "decision_fallback": self.decision_fallback_,
            "calibration": self.calibration_,
            "inner_kind": kind_of(inner),
            "inner_params": plain_params(inner),
            "inner_state": state,
            "inner_classes": jsonable(list(inner.classes_)),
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
        self.decision_floor_ = float(state.get("decision_floor", 0.0))  # and before the floor
        self.decision_fallback_ = float(state.get("decision_fallback", 0.0))  # and before it
        self.calibration_ = dict(state.get("calibration") or {})
        from tracksense.classifiers.model_state import calibration_problem

        # ModelFile.open checks it before; a state restored otherwise is checked here too
        problem = calibration_problem(state, {"dwell_s": self.dwell_s})
        if problem is not None:
            raise ModelError(problem)

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        """The wrapped model's log-probabilities over the temperature, with the uniform share."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        return calibrated_log_proba(
            self.estimator_.predict_log_proba(X), self.temperature_, self.epsilon_
        )
