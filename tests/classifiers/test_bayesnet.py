"""Bayesian-network classifier: exact vs vectorised inference, export, accuracy."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from classifier_tables import make_table
from scipy.special import softmax

from tracksense.classifiers.bayesnet import BayesNetClassifier
from tracksense.errors import FeatureError


@pytest.mark.parametrize("structure", ["naive", "tan", "hill_climb"])
def test_exact_and_vectorised_inference_agree(table, structure):
    clf = BayesNetClassifier("full", structure=structure).fit(table)
    batch = table.iloc[:120]
    exact = softmax(clf.predict_joint_log_proba(batch, inference="exact"), axis=1)
    assert np.allclose(clf.predict_proba(batch), exact, atol=1e-10)
    assert (clf.predict(table) == table["label"]).mean() > 0.8


def test_naive_vectorised_path_alone_is_exact_with_missing_evidence(table):
    clf = BayesNetClassifier("paper").fit(table)
    batch = table.iloc[:60]
    assert batch["equivalent_track"].isna().any()
    fast = softmax(clf.predict_joint_log_proba(batch, inference="vectorized"), axis=1)
    exact = softmax(clf.predict_joint_log_proba(batch, inference="exact"), axis=1)
    assert np.allclose(fast, exact, atol=1e-10)


def test_discretisation_uses_training_rows_only(table):
    a = BayesNetClassifier("paper").fit(table.iloc[:200])
    b = BayesNetClassifier("paper").fit(table)
    assert not all(np.array_equal(x, y) for x, y in zip(a.bin_edges_, b.bin_edges_, strict=True))


def test_bif_and_xmlbif_read_back(tmp_path, table):
    from pgmpy.readwrite import BIFReader, XMLBIFReader

    clf = BayesNetClassifier("paper", structure="tan").fit(table)
    net = clf.network()
    for path, reader in (
        (clf.to_bif(tmp_path / "n.bif"), BIFReader),
        (clf.to_xmlbif(tmp_path / "n.xml"), XMLBIFReader),
    ):
        back = reader(str(path)).get_model()
        assert set(back.edges()) == set(net.edges())
        for node in net.nodes():
            assert np.allclose(
                back.get_cpds(node).get_values(), net.get_cpds(node).get_values(), atol=1e-4
            )


def test_missing_paper_columns_are_named(table):
    with pytest.raises(FeatureError, match="acc_h1_db, current_psd_db"):
        BayesNetClassifier("paper").fit(table.drop(columns=["acc_h1_db", "current_psd_db"]))
    clf = BayesNetClassifier("paper").fit(table)
    with pytest.raises(FeatureError, match="current_mean"):
        clf.predict(table.drop(columns="current_mean"))


def _with_run_code(seed: int = 3):
    """A table of 24 runs (6 per terrain) plus ``run_code``: one random number per run,
    the same in all its windows, which names the run and says nothing about the terrain."""
    t = make_table(480, windows_per_recording=20, seed=seed)
    rng = np.random.default_rng(seed)
    code = {r: rng.uniform() for r in t["recording"].unique()}
    return t.assign(run_code=t["recording"].map(code))


def test_grouped_selection_ignores_a_feature_that_only_names_the_run():
    t = _with_run_code()
    # on windows the run's code gives its terrain exactly: mutual information picks it
    mi = BayesNetClassifier("full", selection="mi", max_features=3).fit(t)
    assert "run_code" in mi.node_names_
    # on runs the inner model has not seen it gives nothing
    grouped = BayesNetClassifier("full", n_bins=8, max_features=3).fit(t)
    assert "run_code" not in grouped.node_names_
    assert {"acc_h1_db", "current_mean"} <= set(grouped.node_names_)
    assert len(grouped.node_names_) <= 3


def test_bins_and_prior_strength_are_chosen_per_node_within_bounds(table):
    clf = BayesNetClassifier("full", n_bins=6).fit(table)
    assert all(2 <= len(e) - 1 <= 6 for e in clf.bin_edges_)
    assert set(clf.equivalent_sample_sizes_) == {"Terrain", *clf.node_names_}
    # per node, from held-out runs: a feature that a run offset moves (new runs fall where
    # no training run did) gets a smoother CPD, fewer bins and a stronger prior, than a
    # feature as informative within runs but stable across them
    for seed in range(3):
        rng = np.random.default_rng(seed)
        parts = []
        for c, lab in enumerate(("a", "b")):
            for r in range(10):
                offset = rng.normal(scale=1.5)
                parts.append(
                    pd.DataFrame(
                        {
                            "S": c + rng.normal(scale=0.7, size=40),
                            "R": 2 * c + offset + rng.normal(scale=0.2, size=40),
                            "label": lab,
                            "recording": f"{lab}{r}",
                        }
                    )
                )
        two = BayesNetClassifier(["S", "R"], n_bins=6).fit(pd.concat(parts, ignore_index=True))
        assert two.node_names_ == ["S", "R"]
        ess, (bins_s, bins_r) = two.equivalent_sample_sizes_, [len(e) - 1 for e in two.bin_edges_]
        assert ess["R"] > ess["S"] and bins_r <= bins_s, (ess, bins_s, bins_r)
    # without run identity (an array) the inner folds are by window; the fit still works
    X = table[["equivalent_track", "current_mean", "acc_h1_db", "current_psd_db"]].to_numpy()
    arr = BayesNetClassifier(n_bins=6).fit(X, table["label"].to_numpy())
    assert (arr.predict(X) == table["label"].to_numpy()).mean() > 0.8


def _twins_table(seed: int, runs: int = 10, n: int = 40) -> pd.DataFrame:
    """Two classes; A and B carry a window nuisance u with opposite signs (dependent given
    the class, and together far more informative than apart: A + B cancels u), C, D, E
    independent of everything given the class."""
    rng = np.random.default_rng(seed)
    parts = []
    for c, lab in enumerate(("a", "b")):
        for r in range(runs):
            u = rng.normal(size=n)
            noise = {k: c + rng.normal(scale=1.5, size=n) for k in "CDE"}
            parts.append(
                pd.DataFrame(
                    {
                        "A": c + u + rng.normal(scale=0.3, size=n),
                        "B": c - u + rng.normal(scale=0.3, size=n),
                        **noise,
                        "label": lab,
                        "recording": f"{lab}{r}",
                    }
                )
            )
    return pd.concat(parts, ignore_index=True)


def test_tan_keeps_only_edges_that_held_out_runs_confirm():
    """The A-B edge (a dependence that every new run shares) is kept; the tree pgmpy
    proposes over the other nodes is pruned (the whole tree, selection="mi", keeps n - 1
    edges). Mutation: keeping every edge, or dropping every edge, fails it."""
    cols = ["A", "B", "C", "D", "E"]
    for seed in range(3):
        t = _twins_table(seed)
        clf = BayesNetClassifier(cols, structure="tan", n_bins=6).fit(t)
        whole = BayesNetClassifier(cols, structure="tan", n_bins=6, selection="mi").fit(t)
        tree = {frozenset(e) for e in clf.edges_ if "Terrain" not in e}
        assert {"A", "B"} <= set(clf.node_names_), clf.node_names_
        assert frozenset(("A", "B")) in tree, tree
        assert len(tree) < len(cols) - 1, tree
        assert sum("Terrain" not in e for e in whole.edges_) == len(cols) - 1
        # the edge pays on new runs: far better classified with it than by the naive net
        test = _twins_table(seed + 100, runs=3)
        naive = BayesNetClassifier(cols, n_bins=6).fit(t)
        assert (clf.predict(test) == test["label"]).mean() > (
            naive.predict(test) == test["label"]
        ).mean()
        exact = clf.predict_joint_log_proba(test.iloc[:50], inference="exact")
        fast = clf.predict_joint_log_proba(test.iloc[:50])
        assert np.allclose(exact - exact.max(1, keepdims=True), fast - fast.max(1, keepdims=True))
