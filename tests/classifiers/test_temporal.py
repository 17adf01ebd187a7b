"""The one temporal filter of evaluate and live; calibration and the gate on unseen data."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from classifier_tables import make_table
from test_physics import TRUTH, VEHICLE, physics_table

from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.decision_fit import fit_decision_fallback, fit_decision_floor
from tracksense.classifiers.evaluation import cross_validate_classifier, filter_decisions
from tracksense.classifiers.gate import DistanceGate
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.classifiers.temporal import (
    HmmForwardFilter,
    PhysicsRecursionFilter,
    filter_runs,
    make_filter,
)


def _gbm() -> GradientBoostingReference:
    return GradientBoostingReference(max_iter=20, n_threads=1)


def _single_run(table: pd.DataFrame, label: str) -> pd.DataFrame:
    runs = sorted(table.loc[table["label"] == label, "recording"].unique())
    return table[(table["label"] != label) | (table["recording"] == runs[0])].reset_index(drop=True)


def test_calibration_does_not_score_a_class_its_inner_model_never_saw(table):
    """One mud run: the inner fold holding it out has no mud. Its windows are not scored (the
    old code gave them the log floor and T, the uniform share, exploded to cover them)."""
    scarce = _single_run(table, "mud")
    n_mud = int((scarce["label"] == "mud").sum())
    model = TemperatureScaledClassifier(_gbm(), calibration_folds=None).fit(scarce)
    assert model.calibration_["unscored_windows"] == n_mud
    assert model.calibration_["scored_windows"] == len(scarce) - n_mud
    assert model.temperature_ < 3.0 and model.epsilon_ < 0.1
    # the arg-max is right most of the time and the probabilities say so
    p = model.predict_proba(scarce)
    assert p.max(axis=1).mean() > 0.6


def test_calibration_holds_out_a_run_of_every_class_before_it_stops(table):
    """calibration_folds=1, but a class of 2 runs must have one held out: more folds run
    (all of them when the split puts both of its runs in one fold)."""
    scarce = table[
        (table["label"] != "mud")
        | table["recording"].isin(
            sorted(table.loc[table["label"] == "mud", "recording"].unique())[:2]
        )
    ].reset_index(drop=True)
    model = TemperatureScaledClassifier(_gbm(), calibration_folds=1).fit(scarce)
    cal = model.calibration_
    if cal["held_out_classes"] != sorted(scarce["label"].unique()):
        assert cal["inner_folds_fitted"] == 10  # it kept looking
    else:
        assert cal["inner_folds_fitted"] >= 1
    one = TemperatureScaledClassifier(_gbm(), calibration_folds=1).fit(table)
    assert one.calibration_["held_out_classes"] == sorted(table["label"].unique())


def test_decision_floor_covers_confident_errors_and_is_zero_without_them():
    rng = np.random.default_rng(0)
    y = rng.integers(0, 3, 500)
    post = np.full((500, 3), 0.005)
    post[np.arange(500), y] = 0.99
    assert fit_decision_floor(post, y) == 0.0
    wrong = rng.random(500) < 0.2  # a fifth of the windows confidently wrong
    post2 = post.copy()
    post2[wrong] = np.roll(post2[wrong], 1, axis=1)
    e = fit_decision_floor(post2, y)
    assert 0.2 < e <= 0.5  # the reported confidence comes down towards the accuracy
    f = HmmForwardFilter(["a", "b", "c"], p_stay=0.9, floor=e)
    out = f.update([0.98, 0.01, 0.01], True)
    assert out.sum() == pytest.approx(1.0) and out.max() <= 1 - e + e / 3 + 1e-12
    assert f.x_post.max() > out.max()  # the belief itself is not floored


def _runs_evidence(run_sd: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two classes, 60 runs of 30 windows: x = +-1 + a run offset (sd ``run_sd``) + noise
    (sd 1), and each window's p(c | x) as if its windows were independent given the class."""
    rng = np.random.default_rng(seed)
    y_run = rng.integers(0, 2, 60)
    y = np.repeat(y_run, 30)
    runs = np.repeat(np.arange(60), 30)
    x = (2 * y - 1) + np.repeat(rng.normal(0, run_sd, 60), 30) + rng.normal(0, 1, len(y))
    p1 = 1 / (1 + np.exp(-2 * x))  # the exact per-window posterior without run offsets
    return np.column_stack([1 - p1, p1]), y, runs


def _fallback_of(run_sd: float) -> float:
    proba, y, runs = _runs_evidence(run_sd)
    filt = HmmForwardFilter(["a", "b"], p_stay=0.97)
    E = filt.batch_evidence(proba)
    post = filter_runs(filt, E, np.ones(len(E), dtype=bool), runs, np.tile(np.arange(30.0), 60))
    window = np.array([filt.window_proba(e) for e in E])
    assert np.allclose(window, proba)  # kappa 1: the window's own probabilities back
    return fit_decision_fallback(post, window, y)


def test_the_fallback_is_small_for_independent_windows_and_large_when_runs_mislead():
    """Windows independent given the class: the filter's product is right, little of the
    window is mixed in. A run offset shared by a run's windows misleads whole runs: their
    accumulated evidence is confidently wrong, the window's own probability is not."""
    independent, misled = _fallback_of(0.0), _fallback_of(1.5)
    assert independent <= 0.1 and misled >= 0.3 and misled <= 1.0


def test_the_fallback_mixes_the_windows_probability_into_the_report():
    plain = HmmForwardFilter(["a", "b", "c"], p_stay=0.9, kappa=2.0)
    mixed = HmmForwardFilter(["a", "b", "c"], p_stay=0.9, kappa=2.0, fallback=0.4)
    for p in ([0.7, 0.2, 0.1], [0.6, 0.3, 0.1], None):
        x = plain.update(p, p is not None)
        out = mixed.update(p, p is not None)
        window = np.full(3, 1 / 3) if p is None else np.asarray(p)
        assert out == pytest.approx(0.6 * x + 0.4 * window)
        assert list(mixed.x_post) == list(plain.x_post)  # the belief itself is not mixed
    with pytest.raises(ValueError, match="fallback"):
        HmmForwardFilter(["a", "b"], floor=0.3, fallback=0.8)


def test_filter_runs_steps_over_invalid_windows_as_update_does():
    f = HmmForwardFilter(["a", "b"], p_stay=0.8, kappa=2.0)
    proba = np.array([[0.9, 0.1], [0.2, 0.8], [0.5, 0.5], [0.3, 0.7], [0.6, 0.4]])
    valid = np.array([True, False, True, False, True])
    runs = np.array(["r1", "r1", "r1", "r2", "r2"])
    t = np.array([0.0, 1.0, 2.0, 1.0, 0.0])  # r2 out of time order
    post = filter_runs(f, f.batch_evidence(proba), valid, runs, t)
    g = HmmForwardFilter(["a", "b"], p_stay=0.8, kappa=2.0)
    expect = [g.update(proba[i], bool(valid[i])) for i in (0, 1, 2)]
    g.reset()
    expect += [None, g.update(proba[4], True)]
    expect[3] = g.update(proba[3], False)
    np.testing.assert_allclose(post, np.array(expect), rtol=1e-12)
    # offline (batch) and live (one window) evidence are the same bits, not round-off apart
    p = np.random.default_rng(4).dirichlet(np.ones(2), 2000)
    batch = f.batch_evidence(p)
    assert batch.shape == (2000, 2) and f.batch_evidence(p[:0]).shape == (0, 2)
    assert all(list(batch[i]) == f.evidence(p[i]) for i in range(len(p)))


@pytest.fixture(scope="module")
def calibrated_bank() -> tuple[pd.DataFrame, TemperatureScaledClassifier]:
    """A physics bank calibrated on 12 runs (3 of each terrain) and its training table."""
    segments = [(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 3)]
    train = physics_table(segments, seed=3)
    train["t_end"] = train["t_start"] + 10.0
    calibrated = TemperatureScaledClassifier(
        PhysicsHypothesisClassifier(VEHICLE), inner_folds=3, dwell_s=60.0
    ).fit(train)
    return train, calibrated


def test_a_calibrated_physics_bank_is_filtered_by_its_own_recursion_in_evaluate(calibrated_bank):
    train, calibrated = calibrated_bank
    assert isinstance(make_filter(calibrated), PhysicsRecursionFilter)
    assert 0.0 <= calibrated.decision_floor_ <= 0.5
    # evaluate's filter over the fold models equals each fold model's batch recursion
    res = cross_validate_classifier(lambda: PhysicsHypothesisClassifier(VEHICLE), train, folds=3)
    valid = np.ones(len(train), dtype=bool)
    got = filter_decisions(res, train, valid, p_stay=0.9, kappa=1.0)
    for k, est in enumerate(res.estimators):
        rows = np.flatnonzero(res.fold == k)
        np.testing.assert_allclose(got.proba[rows], est.filter_proba(train.iloc[rows]), rtol=1e-9)


def test_gate_threshold_from_held_out_runs_accepts_new_runs_and_rejects_a_new_terrain():
    train = make_table(600, seed=0)
    known = train[train["label"] != "mud"].reset_index(drop=True)
    gate = DistanceGate().fit(known)
    assert gate.threshold_source_ == "held-out runs"
    # scored on windows of runs it has not seen, the threshold is above the in-sample one
    in_sample = np.quantile(gate.distance(known), gate.quantile)
    assert gate.threshold_ > in_sample
    new = make_table(600, seed=1)
    unknown = gate.is_unknown(new)
    is_mud = (new["label"] == "mud").to_numpy()
    assert unknown[~is_mud].mean() <= 0.05
    assert unknown[is_mud].mean() >= 0.8
    far = new.copy()
    far[gate.feature_names_in_] = np.nan
    assert gate.is_unknown(far).all()  # no finite feature: nothing to judge it by


@pytest.mark.usefixtures("small_cli_gbm")  # the command line, not the model
def test_evaluate_warns_of_a_class_with_one_run(table, tmp_path, capsys):
    from tracksense.pipeline.cli import main

    path = tmp_path / "t.parquet"
    _single_run(table, "sand").to_parquet(path)
    code = main(
        ["evaluate", str(path), "--classifier", "gbm", "--report", str(tmp_path / "r"),
         "--folds", "3", "--no-gate"]
    )  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0
    assert "class 'sand' has 1 run: its recall cannot be measured" in err
    import json

    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    seen = metrics["without_single_run_classes"]
    assert seen["classes_left_out"] == ["sand"] and 0.0 <= seen["ece"] <= 1.0
    assert seen["accuracy"] >= metrics["accuracy"]  # sand's windows were all unlearnable
    page = (tmp_path / "r" / "index.html").read_text()
    assert "sand (1 run: recall not measurable)" in page


def test_hmm_step_in_floats_equals_the_matrix_form():
    """The one step evaluate and live run (float arithmetic) is the forward recursion
    x- = F^T x+, x+ = y x- / (y . x-), with the floor mixed into the report only."""
    rng = np.random.default_rng(3)
    f = HmmForwardFilter(["a", "b", "c", "d"], p_stay=0.85, kappa=2.5, floor=0.05)
    x = np.full(4, 0.25)
    for i in range(40):
        proba = rng.dirichlet(np.ones(4))
        valid = i % 7 != 3
        out = f.update(proba if valid else None, valid)
        prior = f.F.T @ x
        if valid:
            y = np.exp(np.log(np.maximum(proba, 1e-6)) / 2.5)
            x = y * prior / (y @ prior)
        else:
            x = prior
        np.testing.assert_allclose(f.x_prior, prior, rtol=1e-13)
        np.testing.assert_allclose(f.x_post, x, rtol=1e-12)
        np.testing.assert_allclose(out, 0.95 * x + 0.05 / 4, rtol=1e-12)
    with pytest.raises(ValueError):
        f.step([0.0, 0.0])  # evidence of another number of classes


def test_calibrated_hypothesis_evidence_has_the_calibrated_probabilities_form():
    """One step from the prior gives (1 - e) r + e pi per hypothesis (r the posterior of the
    tempered likelihoods); e = 0 is l / T; a window no hypothesis explains says nothing."""
    from scipy.special import logsumexp, softmax

    from tracksense.classifiers.temporal import calibrated_hypothesis_evidence

    rng = np.random.default_rng(2)
    ll = rng.normal(0.0, 20.0, (50, 4))
    log_prior = np.log([0.1, 0.2, 0.3, 0.4])
    E = calibrated_hypothesis_evidence(ll, log_prior, 3.0, 0.08)
    post = np.exp(E + log_prior - logsumexp(E + log_prior, axis=1, keepdims=True))
    r = softmax(ll / 3.0 + log_prior, axis=1)
    np.testing.assert_allclose(post, 0.92 * r + 0.08 * np.exp(log_prior), rtol=1e-10)
    np.testing.assert_array_equal(calibrated_hypothesis_evidence(ll, log_prior, 3.0, 0.0), ll / 3)
    dead = calibrated_hypothesis_evidence(np.full((1, 4), -np.inf), log_prior, 2.0, 0.1)
    assert np.array_equal(dead, np.zeros((1, 4)))


def test_a_calibrated_bank_and_its_floor_fit_read_the_calibrated_evidence(calibrated_bank):
    """The recursion of a calibrated physics bank reads its T and uniform share (the HMM
    gets calibrated probabilities; the bank's raw likelihoods were T = 3-4 times too sure
    on BorealTC); an uncalibrated bank keeps its own likelihoods, bit for bit."""
    from tracksense.classifiers.temporal import calibrated_hypothesis_evidence

    train, calibrated = calibrated_bank
    f = make_filter(calibrated)
    assert (f.temperature, f.epsilon) == (calibrated.temperature_, calibrated.epsilon_)
    bank = calibrated.estimator_
    ll = bank.hypothesis_log_likelihood(train)
    expect = calibrated_hypothesis_evidence(
        ll, bank.log_prior_, calibrated.temperature_, calibrated.epsilon_
    )
    np.testing.assert_allclose(f.batch_evidence(None, train), expect / bank.kappa, rtol=1e-12)
    raw = make_filter(bank)
    assert (raw.temperature, raw.epsilon) == (1.0, 0.0)
    np.testing.assert_array_equal(raw.batch_evidence(None, train), ll / bank.kappa)
    # the floor's fit: an inner model's recursion is given the calibration explicitly
    g = make_filter(bank, calibration=(2.0, 0.1))
    assert (g.temperature, g.epsilon) == (2.0, 0.1)
    with pytest.raises(ValueError, match="temperature"):
        make_filter(bank, calibration=(0.0, 0.1))
