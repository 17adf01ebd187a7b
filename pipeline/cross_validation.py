"""Cross-validated evaluation of a classifier on a feature table (``tracksense evaluate``).

Calibration and the gate are fitted inside each training fold; with ``temporal="hmm"`` the
out-of-fold decisions are those of the live loop's filter, with its settings.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from tracksense.errors import FeatureError, TracksenseError
from tracksense.pipeline.train import (
    PHYSICS_FEATURES,
    labelled_rows,
    mixed_windows_left_out,
    scored_mask,
    training_rows,
)

__all__ = ["evaluate_table", "evaluation_lines", "gated_line", "single_run_classes"]

# metrics_dict keys that describe the run, not the figures (kept once, at the top level)
_BOOKKEEPING = ("classifier", "cv", "folds", "n_windows", "n_scored", "classes", "temporal")
# the figures of ``without_single_run_classes``, per window and of the decisions
WITHOUT_KEYS = ("accuracy", "macro_f1", "ece", "log_loss", "brier")


def _reads_context(classifier: str, features: str | None) -> bool:
    """Whether a classifier's inputs may include causal-context (``ctx_``) columns."""
    from tracksense.features.context import PREFIX

    if classifier == "physics":
        return any(f.startswith(PREFIX) for f in PHYSICS_FEATURES)
    if features is None or features == "full":
        return True
    return not isinstance(features, str) and any(str(f).startswith(PREFIX) for f in features)


def single_run_classes(rows: Any) -> list[str]:
    """Classes recorded in fewer than 2 runs: grouped by run, their one run is in the test
    fold exactly when no training fold holds the class, so their recall cannot be measured."""
    runs = rows.groupby(rows["label"].astype(str))["recording"].nunique()
    return sorted(str(c) for c, n in runs.items() if n < 2)


def _decide_as_live(
    result: Any,
    table: Any,
    windowing: dict[str, float],
    classifier: str,
    features: str | None,
    vehicle: Any,
    p_stay: float | None,
) -> tuple[Any, dict[str, Any]]:
    """Out-of-fold decisions of the live loop's filter, and its settings: the HMM's p_stay
    and kappa, or the physics recursion's switching_eps and kappa (each fold model's own,
    one value when the folds agree, else one per fold)."""
    from tracksense.classifiers.evaluation import filter_decisions
    from tracksense.classifiers.temporal import (
        evidence_tempering,
        persistence_probability,
        physics_model_of,
    )

    # as live: the context length counts only for a model that reads ctx_ features
    kappa = evidence_tempering(
        window_s=windowing["window_s"],
        hop_s=windowing["hop_s"],
        context_windows=windowing["context_windows"] if _reads_context(classifier, features) else 0,
    )
    if p_stay is None:
        from tracksense.config import load_vehicle_config

        dwell = (vehicle or load_vehicle_config()).classification.terrain_dwell_s
        p_stay = persistence_probability(hop_s=windowing["hop_s"], dwell_s=dwell)
    labelled = labelled_rows(table)
    scored = scored_mask(labelled)
    filtered = filter_decisions(result, labelled, scored, p_stay=p_stay, kappa=kappa)
    banks = [physics_model_of(est) for est in result.estimators]
    if classifier != "physics" or any(b is None for b in banks):
        return filtered, {"filter": "hmm", "p_stay": p_stay, "kappa": kappa}

    def per_fold(values: list[float]) -> float | list[float]:
        return values[0] if len(set(values)) == 1 else values

    eps = per_fold([float(b.switching_eps) for b in banks])
    own = per_fold([float(b.kappa) for b in banks])
    return filtered, {"filter": "physics recursion", "switching_eps": eps, "kappa": own}


def _hmm_windowing(rows: Any) -> dict[str, Any]:
    """Window length, hop and context of the table (its settings, else inferred): what the
    HMM needs, or a one-line error."""
    from tracksense.features.table import table_windowing

    windowing = table_windowing(rows)
    if windowing is None or "hop_s" not in windowing:
        raise FeatureError(
            "--temporal hmm needs t_start, t_end and recordings of >= 2 windows "
            "(the hop between consecutive windows)"
        )
    if "context_windows" not in windowing:
        raise FeatureError(
            "--temporal hmm: the table's ctx_ columns are not the causal mean of its "
            "last k windows for any k (re-extract the table)"
        )
    return windowing


def _without_classes(result: Any, filtered: Any, left_out: list[str]) -> dict[str, Any]:
    """The figures without the windows of ``left_out`` (classes no training fold could
    have learnt): per window, and of the decisions (``filtered``; None: the same)."""
    import numpy as np

    from tracksense.classifiers.evaluation import metrics_dict, subset_result

    keep = ~np.isin(result.y_true, left_out)

    def figures(res: Any) -> dict[str, Any]:
        m = metrics_dict(subset_result(res, keep))
        # macro-F1 over the classes kept (a left-out class has no window left: F1 0)
        f1 = [v["f1"] for c, v in (m.get("per_class") or {}).items() if c not in left_out]
        m["macro_f1"] = float(np.mean(f1)) if f1 else None
        return {k: m[k] for k in WITHOUT_KEYS}

    pw = figures(result)
    seen = {
        "classes_left_out": left_out,
        "n_windows": int(keep.sum()),
        # the figures count these: the gate's unknowns are counted apart, as at the top level
        "n_scored": int((keep & ~np.asarray(result.unknown, dtype=bool)).sum()),
        "per_window": pw,
    }
    return seen | (pw if filtered is None else figures(filtered))


def evaluate_table(
    table: Any,
    classifier: str,
    *,
    cv: str = "run",
    folds: int = 5,
    seed: int = 0,
    vehicle: Any = None,
    features: str | None = None,
    calibrated: bool = True,
    gate: bool = True,
    temporal: str = "none",
    p_stay: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    notes: list[str] | None = None,
) -> dict[str, Any]:
    """Cross-validate one classifier; the metrics dict of the report.

    Calibration (temperature scaling) and the out-of-distribution gate are fitted inside
    each training fold. With ``temporal="hmm"`` the decisions are those of the live loop
    (HMM forward pass over each run, ``p_stay`` by default from the table's hop and the
    vehicle's ``classification.terrain_dwell_s``, as live; for the physics classifier its
    own recursion, the model's ``switching_eps`` and ``kappa``); the per-window figures stay
    under ``per_window`` (``headline`` says which the top-level figures are), and
    ``timeline`` holds each run's truth, decisions and per-window probabilities.
    ``progress(k, folds)`` is called after each fold. A note (the calibration at its
    bounds) goes to ``notes`` when given (a caller with a progress bar says it after
    closing the bar), else to stderr.
    """

    from tracksense.classifiers.evaluation import (
        cross_validate_classifier,
        metrics_dict,
        run_timelines,
    )

    # looked up when called, not bound at import (a benchmark swaps the bayesnet it builds)
    from tracksense.pipeline.train import make_classifier

    rows = training_rows(table)
    # checked before the cross-validation, not after it
    windowing = _hmm_windowing(rows) if temporal == "hmm" else None
    if temporal not in ("hmm", "none"):
        raise TracksenseError(f"unknown temporal filter {temporal!r} (use hmm or none)")
    make_gate = None
    gates: list[Any] = []  # each fold's, to say once where none could be fitted
    if gate:
        from tracksense.classifiers.gate import DistanceGate

        def make_gate() -> Any:
            gates.append(DistanceGate())
            return gates[-1]

    result = cross_validate_classifier(
        lambda: make_classifier(
            classifier,
            vehicle=vehicle,
            features=features,
            calibrated=calibrated,
            calibrate_for=cv,
        ),
        rows,
        cv=cv,  # type: ignore[arg-type]
        folds=folds,
        seed=seed,
        make_gate=make_gate,
        on_fold=progress,
    )
    metrics = metrics_dict(result)
    filtered = None
    if windowing is not None:  # temporal == "hmm"
        filtered, metrics["temporal"] = _decide_as_live(
            result, table, windowing, classifier, features, vehicle, p_stay
        )
        per_window = {k: v for k, v in metrics.items() if k not in _BOOKKEEPING}
        temporal_info = metrics["temporal"]
        metrics = metrics_dict(filtered)
        metrics["per_window"] = per_window
        metrics["temporal"] = temporal_info
    metrics["headline"] = "per_window" if filtered is None else "decision"
    metrics["timeline"] = run_timelines(result, rows, filtered)
    single = single_run_classes(rows) if cv == "run" else []
    if single:
        metrics["without_single_run_classes"] = _without_classes(result, filtered, single)
    metrics["calibration"] = [getattr(est, "calibration_", None) for est in result.estimators]
    from tracksense.classifiers.kernels import calibration_bounds_note

    if note := calibration_bounds_note(metrics["calibration"]):
        if notes is None:
            print(f"tracksense evaluate: note: {note}", file=sys.stderr)
        else:
            notes.append(note)
    unfitted = [g.unfit_reason_ for g in gates if g.unfit_reason_]
    metrics["gate_unfitted_folds"] = len(unfitted)
    if unfitted:
        note = (
            f"the out-of-distribution gate could not be fitted in {len(unfitted)} of "
            f"{len(gates)} training folds ({'; '.join(sorted(set(unfitted)))}): their test "
            "windows are not gated"
        )
        if notes is None:
            print(f"tracksense evaluate: note: {note}", file=sys.stderr)
        else:
            notes.append(note)
    if classifier == "physics":  # the report's physical-estimates table, out of fold
        from tracksense.classifiers import physics_estimates as pe

        estimates, labels = pe.out_of_fold_estimates(result, rows)
        metrics["physics_estimates"] = pe.summarise_estimates(estimates, labels)
    if cv == "run":
        metrics["unmeasurable_recall"] = single
    metrics["mixed_windows_left_out"] = mixed_windows_left_out(table)
    metrics["classifier"] = classifier
    metrics["calibrated"] = calibrated
    metrics["fit_seconds"] = result.fit_seconds
    metrics["predict_seconds"] = result.predict_seconds
    return metrics


def _figures(m: dict[str, Any]) -> str:
    def num(v: Any) -> str:
        return "n/a" if v is None else f"{float(v):.3f}"

    return (
        f"accuracy {num(m.get('accuracy'))}, macro-F1 {num(m.get('macro_f1'))}, "
        f"ECE {num(m.get('ece'))}, log loss {num(m.get('log_loss'))}"
    )


def gated_line(metrics: dict[str, Any]) -> str | None:
    """The console line of the windows the gate called unknown (None: none): the figures
    count only the others, and are n/a when it gated every window."""
    gated = int((metrics.get("unknown") or {}).get("count", 0))
    if not gated:
        return None
    n = metrics.get("n_windows")
    line = f"{gated} of {n} windows gated out as unknown (out of distribution; counted apart"
    if gated == n:
        line += ": none left to score, the figures above are n/a"
    return line + ")"


def evaluation_lines(metrics: dict[str, Any], decision_label: str) -> list[str]:
    """Console lines under the headline figures: those without the single-run classes
    (their windows are tested only by models that never saw the class), when any."""
    from tracksense.pipeline.report import counted_windows

    seen = metrics.get("without_single_run_classes")
    if not isinstance(seen, dict) or not seen.get("classes_left_out"):
        return []
    names = ", ".join(map(repr, seen["classes_left_out"]))
    line = f"without {names} (1 run: no training fold holds it, the figures above include it"
    line += f"; {counted_windows(seen)}): "
    if metrics.get("headline") == "decision":
        line += f"per-window {_figures(seen.get('per_window') or {})} | "
        line += f"{decision_label} {_figures(seen)}"
    else:
        line += f"per-window {_figures(seen)}"
    return [line]
