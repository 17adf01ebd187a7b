"""Evaluate's filter over one recording's windows, for tests that compare it with replay."""

from __future__ import annotations

from typing import Any

import numpy as np


def evaluate_filter(
    model: Any,
    table: Any,
    valid: np.ndarray,
    *,
    window_s: float,
    hop_s: float,
    dwell_s: float,
    unknown: np.ndarray | None = None,
    classifier: str = "",
) -> Any:
    """:func:`~tracksense.classifiers.evaluation.filter_decisions` as ``evaluate --temporal
    hmm`` runs it, with ``model`` as the one fold's estimator and the recording as its test
    run: the persistence from the dwell and the evidence tempering from the windowing.
    ``unknown``: the gated windows among the valid ones (none by default)."""
    from tracksense.classifiers.evaluation import EvaluationResult, filter_decisions
    from tracksense.classifiers.temporal import evidence_tempering, persistence_probability

    rows = table[valid]
    classes = np.asarray(model.classes_)
    proba = model.predict_proba(rows)
    result = EvaluationResult(
        classes=classes,
        y_true=rows["label"].to_numpy(),
        y_pred=classes[np.argmax(proba, axis=1)].astype(object),
        proba=proba,
        fold=np.zeros(len(rows), int),
        unknown=np.zeros(len(rows), bool) if unknown is None else unknown,
        cv="run",
        classifier=classifier,
        folds=1,
        test_groups=[set(table["recording"])],
        estimators=[model],
    )
    p_stay = persistence_probability(hop_s=hop_s, dwell_s=dwell_s)
    kappa = evidence_tempering(window_s=window_s, hop_s=hop_s)
    return filter_decisions(result, table, valid, p_stay=p_stay, kappa=kappa)
