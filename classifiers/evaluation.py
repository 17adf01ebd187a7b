"""Cross-validation of a classifier on a feature table, and the metrics it is judged by.

Two protocols:

- ``cv="run"`` (default, the honest one): StratifiedGroupKFold grouped by ``recording``, so
  no run has windows in both the training and the test fold;
- ``cv="window"``: StratifiedKFold over windows, the literature's optimistic protocol
  (overlapping windows of one run land on both sides).

Out-of-fold predictions and probabilities give accuracy, macro-F1, per-class
precision/recall/F1, the confusion matrix (counts and row-normalised), log loss, Brier score
and the expected calibration error (equal-width confidence bins) with its reliability
diagram. Windows an out-of-distribution gate calls ``unknown`` are counted separately and
left out of the other metrics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from tracksense.errors import FeatureError

__all__ = [
    "EvaluationResult",
    "cross_validate_classifier",
    "expected_calibration_error",
    "filter_decisions",
    "metrics_dict",
    "reliability_bins",
    "run_timelines",
    "subset_result",
]

LABEL_COLUMN = "label"
GROUP_COLUMN = "recording"
UNKNOWN = "unknown"
ECE_BINS = 15


@dataclass
class EvaluationResult:
    """Out-of-fold predictions of one cross-validation.

    Attributes
    ----------
    classes : ndarray
        Class labels, the column order of ``proba``.
    y_true, y_pred : ndarray of shape (n_windows,)
        True and predicted labels (``y_pred`` may hold ``"unknown"`` where gated).
    proba : ndarray of shape (n_windows, n_classes)
        Out-of-fold class probabilities.
    fold : ndarray of int
        Test fold of each window.
    unknown : ndarray of bool
        Windows the gate rejected.
    cv : str
        ``"run"`` or ``"window"``.
    classifier : str
        Name of the estimator class.
    train_groups, test_groups : list of sets
        Recordings in the training and test side of each fold.
    estimators : list
        The fitted estimator of each fold (what filters its test runs).
    """

    classes: np.ndarray
    y_true: np.ndarray
    y_pred: np.ndarray
    proba: np.ndarray
    fold: np.ndarray
    unknown: np.ndarray
    cv: str
    classifier: str
    folds: int
    train_groups: list[set[Any]] = field(default_factory=list)
    test_groups: list[set[Any]] = field(default_factory=list)
    fit_seconds: float = 0.0
    predict_seconds: float = 0.0
    estimators: list[Any] = field(default_factory=list)


def cross_validate_classifier(
    make_estimator: Callable[[], Any],
    table: Any,
    *,
    cv: Literal["run", "window"] = "run",
    folds: int = 5,
    seed: int = 0,
    make_gate: Callable[[], Any] | None = None,
    on_fold: Callable[[int, int], None] | None = None,
) -> EvaluationResult:
    """Cross-validate a classifier on a feature table.

    Parameters
    ----------
    make_estimator : callable
        Returns a fresh unfitted estimator; called once per fold, so that everything the
        estimator learns (discretisation, calibration, scaling) sees training folds only.
    table : DataFrame
        Feature table with a ``label`` column (and ``recording`` for ``cv="run"``); no
        window marked ``label_mixed`` (spanning a terrain change: the caller leaves those out).
    cv : {"run", "window"}
        Grouped by recording (default) or by window.
    folds : int
        Number of folds.
    seed : int
        Shuffling seed of the splitter.
    make_gate : callable, optional
        Returns an unfitted gate (``fit(X)``, ``is_unknown(X) -> bool array``) fitted on
        each training fold; its rejects are counted as unknown.
    on_fold : callable, optional
        Called as ``on_fold(k, folds)`` after fold k (0-based) is fitted and scored.

    Returns
    -------
    EvaluationResult
    """
    import time

    from tracksense.features.labels import drop_label_columns, mixed_mask

    if LABEL_COLUMN not in table.columns:
        raise FeatureError(f"feature table lacks column(s): {LABEL_COLUMN}")
    mixed = int(mixed_mask(table).sum())
    if mixed:  # one label for a window across a terrain change would be a silent guess
        raise FeatureError(
            f"{mixed} windows span a label change (label_mixed): leave them out first"
        )
    table = drop_label_columns(table)  # bookkeeping, never features
    y = table[LABEL_COLUMN].to_numpy()
    classes = np.unique(y)
    n = len(table)
    splits, groups = _splits(table, y, cv, folds, seed)

    proba = np.zeros((n, len(classes)))
    fold_of = np.full(n, -1)
    unknown = np.zeros(n, dtype=bool)
    train_groups: list[set[Any]] = []
    test_groups: list[set[Any]] = []
    estimators: list[Any] = []
    name = ""
    fit_s = predict_s = 0.0
    for k, (train, test) in enumerate(splits):
        est = make_estimator()
        name = type(est).__name__
        t0 = time.perf_counter()
        est.fit(table.iloc[train], y[train])
        t1 = time.perf_counter()
        p = est.predict_proba(table.iloc[test])
        predict_s += time.perf_counter() - t1
        fit_s += t1 - t0
        # A training fold may miss a class: its column stays at probability 0.
        cols = np.searchsorted(classes, est.classes_)
        proba[np.ix_(test, cols)] = p
        if make_gate is not None:
            gate = make_gate().fit(table.iloc[train])
            unknown[test] = gate.is_unknown(table.iloc[test])
        fold_of[test] = k
        estimators.append(est)
        train_groups.append(set(groups[train].tolist()))
        test_groups.append(set(groups[test].tolist()))
        if on_fold is not None:
            on_fold(k, folds)
    y_pred = classes[np.argmax(proba, axis=1)].astype(object)
    y_pred[unknown] = UNKNOWN
    return EvaluationResult(
        classes=classes,
        y_true=y,
        y_pred=y_pred,
        proba=proba,
        fold=fold_of,
        unknown=unknown,
        cv=cv,
        classifier=name,
        folds=folds,
        train_groups=train_groups,
        test_groups=test_groups,
        fit_seconds=fit_s,
        predict_seconds=predict_s,
        estimators=estimators,
    )


def _splits(table: Any, y: np.ndarray, cv: str, folds: int, seed: int) -> tuple[Any, np.ndarray]:
    """The (train, test) index pairs of the protocol, and each window's recording."""
    from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

    n = len(table)
    if cv == "run":
        if GROUP_COLUMN not in table.columns:
            raise FeatureError(
                f"feature table lacks column(s): {GROUP_COLUMN} (needed by cv='run')"
            )
        groups = table[GROUP_COLUMN].to_numpy()
        n_groups = len(np.unique(groups))
        if n_groups < folds:
            raise FeatureError(f"cv='run' needs >= {folds} recordings, the table has {n_groups}")
        splitter: Any = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed)
        return splitter.split(np.zeros(n), y, groups), groups
    if cv == "window":
        groups = (
            table[GROUP_COLUMN].to_numpy()
            if GROUP_COLUMN in table.columns
            else np.zeros(n, dtype=int)
        )
        splitter = StratifiedKFold(n_splits=folds, shuffle=True, random_state=seed)
        return splitter.split(np.zeros(n), y), groups
    raise ValueError(f"cv={cv!r}: use 'run' or 'window'")


def subset_result(result: EvaluationResult, keep: np.ndarray) -> EvaluationResult:
    """The windows ``keep`` (bool mask) of a cross-validation, folds and models unchanged."""
    import dataclasses

    keep = np.asarray(keep, dtype=bool)
    return dataclasses.replace(
        result,
        y_true=result.y_true[keep],
        y_pred=result.y_pred[keep],
        proba=result.proba[keep],
        fold=result.fold[keep],
        unknown=result.unknown[keep],
    )


def _fold_evidence(
    filt: Any, est: Any, result: EvaluationResult, rows: Any, take: np.ndarray
) -> np.ndarray:
    """Tempered log-evidence of the windows ``take`` (indices of ``rows``) for ``filt``."""
    from tracksense.classifiers.temporal import physics_model_of

    if physics_model_of(est) is not None:
        return filt.batch_evidence(None, rows.iloc[take])
    cols = np.searchsorted(result.classes, est.classes_)
    return filt.batch_evidence(result.proba[np.ix_(take, cols)])


def filter_decisions(
    result: EvaluationResult,
    table: Any,
    valid: np.ndarray,
    *,
    p_stay: float,
    kappa: float,
) -> EvaluationResult:
    """Out-of-fold decisions of the live loop's temporal filter, run by run.

    Each recording is filtered on its own, in time order, from the initial belief, by the
    filter of the fold that held it out (:func:`~.temporal.make_filter`: the HMM, or the
    physics recursion; the fold model's evidence scale): exactly what the vehicle would
    have decided with that model. Invalid windows and windows the gate rejected run
    prediction-only steps, as live.

    Parameters
    ----------
    result : EvaluationResult
        Cross-validation of ``table[valid]`` (its rows in that order), with its estimators.
    table : DataFrame
        Every labelled window, valid or not (``recording``, ``t_start``).
    valid : ndarray of bool
        Which windows of ``table`` the cross-validation scored.
    p_stay, kappa : float
        HMM persistence per hop and evidence tempering.

    Returns
    -------
    EvaluationResult
        Filtered probabilities and decisions of the scored windows.
    """
    import dataclasses

    from tracksense.classifiers.temporal import filter_runs, make_filter

    valid = np.asarray(valid, dtype=bool)
    pos = np.flatnonzero(valid)  # table row of each scored window
    rows = table.iloc[pos]
    runs = table[GROUP_COLUMN].to_numpy()
    t = table["t_start"].to_numpy(dtype=float)
    fold_of_row = np.full(len(table), -1)
    fold_of_row[pos] = result.fold
    if result.cv == "run":  # an invalid window belongs to the fold that held out its run
        for k, groups in enumerate(result.test_groups):
            fold_of_row[(fold_of_row < 0) & np.isin(runs, list(groups))] = k
    filters = [make_filter(est, p_stay=p_stay, kappa=kappa) for est in result.estimators]
    # a window-level split spreads a run over folds: one filter, each row's own evidence
    groups = (
        [(k, np.flatnonzero(fold_of_row == k)) for k in range(len(filters))]
        if result.cv == "run"
        else [(0, np.arange(len(table)))]
    )
    proba = result.proba.copy()
    for k, sel in groups:
        filt = filters[k]
        scored = valid[sel].copy()
        scored[scored] = ~result.unknown[np.searchsorted(pos, sel[scored])]
        E: np.ndarray | None = None
        for j in np.unique(fold_of_row[sel[scored]]):
            mine = scored & (fold_of_row[sel] == j)
            Ej = _fold_evidence(
                filters[j], result.estimators[j], result, rows, np.searchsorted(pos, sel[mine])
            )
            if E is None:
                E = np.zeros((len(sel), Ej.shape[1]))
            if Ej.shape[1] != E.shape[1]:
                raise FeatureError("folds disagree on the classes of the temporal filter")
            E[mine] = Ej
        if E is None:
            E = np.zeros((len(sel), 1))
        post = filter_runs(filt, E, scored, runs[sel], t[sel])
        cols = np.searchsorted(result.classes, filt.classes)
        at = valid[sel]
        out = np.zeros((int(at.sum()), len(result.classes)))
        out[:, cols] = post[at]
        proba[np.searchsorted(pos, sel[at])] = out
    y_pred = result.classes[np.argmax(proba, axis=1)].astype(object)
    y_pred[result.unknown] = result.y_pred[result.unknown]
    return dataclasses.replace(result, proba=proba, y_pred=y_pred)


def reliability_bins(
    confidence: np.ndarray, correct: np.ndarray, *, n_bins: int = ECE_BINS
) -> dict[str, list[float]]:
    """Equal-width confidence bins: edges, count, mean confidence and accuracy per bin.

    Bin ``b`` holds confidences in ``(edges[b], edges[b+1]]`` (the first also holds 0).
    Empty bins have NaN mean confidence and accuracy.
    """
    confidence = np.asarray(confidence, dtype=float)
    correct = np.asarray(correct, dtype=float)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, confidence, side="left") - 1, 0, n_bins - 1)
    count = np.bincount(idx, minlength=n_bins).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        conf = np.bincount(idx, weights=confidence, minlength=n_bins) / count
        acc = np.bincount(idx, weights=correct, minlength=n_bins) / count
    return {
        "edges": edges.tolist(),
        "count": count.tolist(),
        "confidence": conf.tolist(),
        "accuracy": acc.tolist(),
    }


def expected_calibration_error(
    proba: np.ndarray, y_true_idx: np.ndarray, *, n_bins: int = ECE_BINS
) -> float:
    """ECE = sum_b |B_b|/n |acc(B_b) - conf(B_b)| over equal-width bins of max probability."""
    proba = np.asarray(proba, dtype=float)
    if len(proba) == 0:
        return float("nan")
    confidence = proba.max(axis=1)
    correct = np.argmax(proba, axis=1) == np.asarray(y_true_idx)
    bins = reliability_bins(confidence, correct, n_bins=n_bins)
    count = np.asarray(bins["count"])
    gap = np.abs(np.asarray(bins["accuracy"]) - np.asarray(bins["confidence"]))
    return float(np.nansum(count * gap) / count.sum())


def _nan_to_none(values: Any) -> Any:
    return [None if (isinstance(v, float) and not np.isfinite(v)) else v for v in values]


def metrics_dict(result: EvaluationResult) -> dict[str, Any]:
    """JSON-able metrics of a cross-validation (the input of pipeline.report.write_report).

    Keys: classifier, cv, folds, n_windows (valid windows), n_scored (those the gate
    accepted: what the confusion matrices count), classes, accuracy, macro_f1, log_loss, brier,
    ece, per_class {label: precision, recall, f1, support}, confusion {labels, counts,
    normalized}, reliability {edges, count, confidence, accuracy}, unknown {count, fraction,
    per_class}. Metrics other than ``unknown`` use the windows the gate accepted.
    """
    from sklearn.metrics import (
        accuracy_score,
        confusion_matrix,
        f1_score,
        log_loss,
        precision_recall_fscore_support,
    )

    classes = result.classes
    keep = ~result.unknown
    y_true = result.y_true[keep]
    y_pred = result.y_pred[keep].astype(y_true.dtype) if keep.any() else result.y_pred[keep]
    proba = result.proba[keep]
    labels = list(classes)
    out: dict[str, Any] = {
        "classifier": result.classifier,
        "cv": result.cv,
        "folds": result.folds,
        "n_windows": len(result.y_true),
        "n_scored": int(keep.sum()),  # what the confusion matrices count: gated ones left out
        "classes": [str(c) for c in classes],
        "fit_seconds": result.fit_seconds,
        "predict_seconds": result.predict_seconds,
    }
    n_unknown = int(result.unknown.sum())
    out["unknown"] = {
        "count": n_unknown,
        "fraction": n_unknown / max(len(result.y_true), 1),
        "per_class": {str(c): int((result.unknown & (result.y_true == c)).sum()) for c in classes},
    }
    if len(y_true) == 0:
        out.update(
            accuracy=None,
            macro_f1=None,
            log_loss=None,
            brier=None,
            ece=None,
            per_class={},
            confusion={"labels": out["classes"], "counts": [], "normalized": []},
            reliability={},
        )
        return out
    y_idx = np.searchsorted(classes, y_true)
    p, r, f, s = precision_recall_fscore_support(y_true, y_pred, labels=labels, zero_division=0)
    cm = confusion_matrix(y_true, y_pred, labels=labels)
    with np.errstate(invalid="ignore", divide="ignore"):
        cm_norm = cm / cm.sum(axis=1, keepdims=True)
    onehot = np.eye(len(classes))[y_idx]
    clipped = np.clip(proba, 1e-15, 1.0)
    out.update(
        accuracy=float(accuracy_score(y_true, y_pred)),
        macro_f1=float(f1_score(y_true, y_pred, labels=labels, average="macro", zero_division=0)),
        log_loss=float(
            log_loss(
                y_idx, clipped / clipped.sum(axis=1, keepdims=True), labels=np.arange(len(classes))
            )
        ),
        # Multiclass Brier: mean over windows of sum_k (p_k - 1[y = k])^2.
        brier=float(np.mean(np.sum((proba - onehot) ** 2, axis=1))),
        ece=expected_calibration_error(proba, y_idx),
        per_class={
            str(c): {
                "precision": float(p[i]),
                "recall": float(r[i]),
                "f1": float(f[i]),
                "support": int(s[i]),
            }
            for i, c in enumerate(classes)
        },
        confusion={
            "labels": out["classes"],
            "counts": cm.astype(int).tolist(),
            "normalized": [_nan_to_none(row) for row in cm_norm.tolist()],
        },
    )
    bins = reliability_bins(proba.max(axis=1), np.argmax(proba, axis=1) == y_idx)
    out["reliability"] = {k: _nan_to_none(v) for k, v in bins.items()}
    return out


def run_timelines(
    result: EvaluationResult, table: Any, decisions: EvaluationResult | None = None
) -> dict[str, Any]:
    """Per-run series of a cross-validation, for the report's timeline figures.

    Parameters
    ----------
    result : EvaluationResult
        Out-of-fold per-window results of ``table``'s rows (in that order).
    table : DataFrame
        The scored windows (``recording``, ``t_start``, ``t_end``).
    decisions : EvaluationResult, optional
        The temporal filter's decisions on the same windows.

    Returns
    -------
    dict
        ``classes`` and ``runs``: recording -> ``t`` (window mid-times [s]), ``truth``,
        ``window`` (per-window prediction), ``decision`` (or None), ``proba`` (per-window
        probabilities, one list per class, 4 decimals).
    """
    runs: dict[str, Any] = {}
    rec = table[GROUP_COLUMN].astype(str).to_numpy()
    mid = (table["t_start"].to_numpy(dtype=float) + table["t_end"].to_numpy(dtype=float)) / 2
    for name in dict.fromkeys(rec.tolist()):
        idx = np.flatnonzero(rec == name)
        idx = idx[np.argsort(mid[idx], kind="stable")]
        runs[name] = {
            "t": np.round(mid[idx], 3).tolist(),
            "truth": [str(v) for v in result.y_true[idx]],
            "window": [str(v) for v in result.y_pred[idx]],
            "decision": None if decisions is None else [str(v) for v in decisions.y_pred[idx]],
            "proba": np.round(result.proba[idx].T, 4).tolist(),
        }
    return {"classes": [str(c) for c in result.classes], "runs": runs}
