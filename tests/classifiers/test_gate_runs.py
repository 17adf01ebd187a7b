"""The gate needs runs: with no class of >= 2 runs it is left unfitted (it gates nothing and
cannot be saved), and its held-out-run threshold counts only runs whose class stays in
the fold's training. Where every class has >= 2 runs the threshold is the one the gate
had before (recomputed here from the same grouped folds)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tracksense.classifiers.gate import MAX_THRESHOLD_FOLDS, DistanceGate

D = 6


def _runs_table(rng: np.random.Generator, runs: dict[str, int], tag: str = "r") -> pd.DataFrame:
    """Per class ``c`` (a centre 10 apart from the others), ``runs[c]`` runs of 20 windows:
    centre + a run effect shared by the run (sd 2) + window noise (sd 1)."""
    rows = []
    for i, (c, n_runs) in enumerate(runs.items()):
        centre = 10.0 * np.eye(D)[i % D] + (i // D) * 10.0
        for r in range(n_runs):
            effect = rng.normal(0.0, 2.0, D)
            for w in centre + effect + rng.normal(0.0, 1.0, (20, D)):
                rows.append({"recording": f"{tag}{c}{r}", "label": c} | dict(enumerate(w)))
    table = pd.DataFrame(rows)
    return table.rename(columns={k: f"f{k}" for k in range(D)})


def _previous_threshold(table: pd.DataFrame, quantile: float = 0.99) -> float:
    """The threshold as the gate computed it before runs were counted (grouped folds, a
    held-out run scored only when its class stays in the fold's training)."""
    from sklearn.model_selection import GroupKFold

    y = table["label"].to_numpy().astype(str)
    groups = table["recording"].to_numpy().astype(str)
    scores = []
    folds = GroupKFold(min(MAX_THRESHOLD_FOLDS, len(np.unique(groups))))
    for train, test in folds.split(table, y, groups):
        test = test[np.isin(y[test], np.unique(y[train]))]
        fold_gate = DistanceGate().fit(table.iloc[train])
        scores.append(fold_gate.distance(table.iloc[test]))
    return float(np.quantile(np.concatenate(scores), quantile))


@pytest.mark.parametrize(
    "runs",
    [
        {"a": 2, "b": 2, "c": 2},  # each run its own fold
        {"a": 3, "b": 4, "c": 3},
        {c: 2 for c in "abcdefg"},  # 14 runs in 10 folds: folds of two runs
    ],
)
def test_threshold_unchanged_where_every_class_has_two_runs(runs):
    table = _runs_table(np.random.default_rng(5), runs)
    gate = DistanceGate().fit(table)
    assert gate.unfit_reason_ is None and gate.threshold_source_ == "held-out runs"
    assert gate.threshold_ == pytest.approx(_previous_threshold(table), rel=1e-12)


@pytest.mark.parametrize(
    ("shape", "reason"),
    [
        ("one run per class", "(1 run per class)"),
        ("one recording", "(the table has 1 recording)"),
        ("no recording column", "(the table has no recording column)"),
    ],
)
def test_no_class_with_two_runs_leaves_the_gate_unfitted(shape, reason, tmp_path):
    from sklearn.exceptions import NotFittedError
    from sklearn.utils.validation import check_is_fitted

    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.errors import ModelError

    rng = np.random.default_rng(7)
    table = _runs_table(rng, {"a": 1, "b": 1, "c": 1})
    if shape == "one recording":
        table["recording"] = "drive"
    elif shape == "no recording column":
        table = table.drop(columns=["recording"])
    gate = DistanceGate().fit(table)
    assert gate.unfit_reason_ == f"no class has >= 2 runs {reason}"
    assert gate.threshold_source_ == "unfitted" and gate.threshold_ == np.inf
    # new runs of the trained terrains: before, a within-run-only model rejected most of
    # them; unfitted, the gate gates nothing
    new_runs = _runs_table(rng, {"a": 3, "b": 3, "c": 3}, tag="new")
    assert not gate.is_unknown(new_runs).any()
    with pytest.raises(NotFittedError):
        check_is_fitted(gate)
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    with pytest.raises(ModelError, match="unfitted DistanceGate"):
        save_model(model, tmp_path / "m.tsm", gate=gate)


def test_a_single_run_class_gives_no_threshold_evidence():
    """Class c has 1 run: its run, held out, is scored by models without c (novel by
    construction). The threshold comes from the held-out runs of a and b only; c stays a
    class model (with the between-run term pooled over a and b)."""
    rng = np.random.default_rng(11)
    table = _runs_table(rng, {"a": 3, "b": 3, "c": 1})
    gate = DistanceGate().fit(table)
    assert gate.unfit_reason_ is None
    assert gate.between_run_dof_ == 2 * (3 - 1)
    y, groups = table["label"].to_numpy(), table["recording"].to_numpy()
    # the scored windows: each a/b run against the models of the other 6 runs (c's included)
    scores = []
    for run in np.unique(groups[y != "c"]):
        fold_gate = DistanceGate().fit(table[groups != run])
        scores.append(fold_gate.distance(table[groups == run]))
    assert gate.threshold_ == pytest.approx(np.quantile(np.concatenate(scores), 0.99), rel=1e-12)
    # a new run of the single-run class is accepted (its class model carries the pooled
    # between-run spread, 1 + 1/1 times)
    assert gate.is_unknown(_runs_table(rng, {"a": 0, "b": 0, "c": 4}, tag="new")).mean() <= 0.2


def test_one_class_of_two_runs_says_why_no_fold_gives_a_threshold():
    """a has 2 runs, b and c 1: the full model has a between-run term, but holding out
    either run of a leaves no class of 2 runs in the training (and b's or c's run, held
    out, is novel to its fold). Unfitted, with the reason that is true."""
    table = _runs_table(np.random.default_rng(3), {"a": 2, "b": 1, "c": 1})
    gate = DistanceGate().fit(table)
    assert gate.between_run_dof_ == 1
    assert gate.unfit_reason_ is not None and gate.threshold_source_ == "unfitted"
    assert "no fold's training keeps a class of >= 2 runs" in gate.unfit_reason_
    assert "3 runs of one class, or 2 runs of each of two classes" in gate.unfit_reason_
    # 3 runs of a: the same table with a third run of a fits
    table3 = _runs_table(np.random.default_rng(3), {"a": 3, "b": 1, "c": 1})
    assert DistanceGate().fit(table3).unfit_reason_ is None


def test_held_out_scores_all_zero_leave_the_gate_unfitted():
    """Every window of a class the same (a sensor stuck, a synthetic table): each held-out
    run sits at its class's centre, the 99 % quantile is 0 and the gate, saved, made a model
    file no command could open (threshold must be > 0). It is left unfitted, saying why."""
    rows = [
        {"recording": f"{c}{r}", "label": c, "f0": float(i), "f1": 2.0 * i}
        for i, c in enumerate("abc")
        for r in range(3)
        for _ in range(5)
    ]
    gate = DistanceGate().fit(pd.DataFrame(rows))
    assert gate.threshold_ == np.inf and "all 0" in gate.unfit_reason_
    assert not gate.is_unknown(pd.DataFrame(rows)).any()
