"""Temperature scaling inside training folds; the out-of-distribution gate."""

from __future__ import annotations

import numpy as np

from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.evaluation import cross_validate_classifier, metrics_dict
from tracksense.classifiers.gate import DistanceGate
from tracksense.classifiers.reference import GradientBoostingReference


def _overfit() -> GradientBoostingReference:
    return GradientBoostingReference(max_iter=60, min_samples_leaf=2, n_threads=1)


def test_temperature_scaling_lowers_ece_and_keeps_accuracy(table):
    raw = metrics_dict(cross_validate_classifier(_overfit, table, folds=4))
    cal = metrics_dict(
        cross_validate_classifier(lambda: TemperatureScaledClassifier(_overfit()), table, folds=4)
    )
    assert cal["accuracy"] == raw["accuracy"]
    assert cal["log_loss"] < raw["log_loss"]
    assert cal["ece"] < raw["ece"]


def test_uniform_share_caps_confident_errors_that_one_temperature_cannot():
    """Most windows right and sharp, a few confidently wrong (a mistaken run): the NLL
    optimum needs a floor, and the mixture keeps the arg-max and sums to one."""
    from tracksense.classifiers.calibration import fit_calibration
    from tracksense.classifiers.kernels import calibrated_log_proba, log_softmax

    rng = np.random.default_rng(0)
    n, k = 2000, 4
    y = rng.integers(0, k, n)
    logits = rng.normal(0.0, 0.3, (n, k))
    wrong = rng.random(n) < 0.08
    target = np.where(wrong, (y + 1) % k, y)
    logits[np.arange(n), target] += rng.uniform(4.0, 16.0, n)  # confidence varies
    t_only, eps0 = fit_calibration(logits, y, uniform_mixture=False)
    t_mix, eps = fit_calibration(logits, y, uniform_mixture=True)
    assert eps0 == 0.0 and 0.0 < eps <= 0.5

    def nll(t: float, e: float) -> float:
        return -calibrated_log_proba(logits, t, e)[np.arange(n), y].mean()

    assert nll(t_mix, eps) < nll(t_only, 0.0) - 0.05
    lp = calibrated_log_proba(logits, t_mix, eps)
    np.testing.assert_allclose(np.exp(lp).sum(axis=1), 1.0, rtol=1e-12)
    assert (lp.argmax(axis=1) == logits.argmax(axis=1)).all()
    np.testing.assert_array_equal(calibrated_log_proba(logits, 2.0, 0.0), log_softmax(logits / 2))


def test_gate_flags_far_windows_and_evaluation_counts_them(table):
    gate = DistanceGate(quantile=0.95).fit(table)
    inside = gate.is_unknown(table).mean()
    assert 0.0 < inside <= 0.1
    far = table.copy()
    far["current_mean"] += 50.0  # 60 standard deviations away
    assert gate.is_unknown(far).all()
    far["label"] = table["label"]
    res = cross_validate_classifier(
        lambda: GradientBoostingReference(max_iter=10, n_threads=1),
        table,
        folds=4,
        make_gate=lambda: DistanceGate(quantile=0.9),
    )
    m = metrics_dict(res)
    assert m["unknown"]["count"] == int(res.unknown.sum()) > 0
    assert np.array(m["confusion"]["counts"]).sum() == len(table) - m["unknown"]["count"]


class _CountingGbm(GradientBoostingReference):
    """GBM that counts its fits (a class attribute: clones are new instances)."""

    fits = 0

    def fit(self, X, y=None):
        type(self).fits += 1
        return super().fit(X, y)


def test_only_calibration_folds_of_the_inner_split_are_fitted(table):
    _CountingGbm.fits = 0
    model = TemperatureScaledClassifier(
        _CountingGbm(max_iter=10, n_threads=1), inner_folds=10, calibration_folds=3
    ).fit(table)
    assert _CountingGbm.fits == 3 + 1  # three inner folds, then the final model
    assert model.temperature_ > 0


def test_the_decision_floor_holds_out_every_training_run_once(table):
    """T and the share from the calibration folds alone; the filter's floor, a rate over
    runs, from every inner fold: each training run held out once."""
    seen: list[set[str]] = []

    class Spy(GradientBoostingReference):
        def fit(self, X, y=None):
            seen.append(set(X["recording"]))
            return super().fit(X, y)

    def fitted(dwell_s):
        seen.clear()
        return TemperatureScaledClassifier(
            Spy(max_iter=10, n_threads=1), inner_folds=10, calibration_folds=3, dwell_s=dwell_s
        ).fit(table)

    plain = fitted(None)
    assert len(seen) == 3 + 1 and plain.decision_floor_ == 0.0
    model = fitted(60.0)
    runs = set(table["recording"])
    inner = seen[:-1]
    assert len(inner) == 10 and seen[-1] == runs
    held = [runs - s for s in inner]
    assert set().union(*held) == runs and sum(map(len, held)) == len(runs)  # once each
    assert model.calibration_["inner_folds_fitted"] == 3
    assert model.calibration_["decision_floor_folds_fitted"] == 10
    assert model.temperature_ == plain.temperature_ and model.epsilon_ == plain.epsilon_
    assert 0.0 <= model.decision_floor_ <= 0.5
    assert plain.decision_fallback_ == 0.0 and 0.0 <= model.decision_fallback_ <= 1.0
    assert model.calibration_["decision_fallback"] == model.decision_fallback_


def test_the_decision_fallback_is_stored_and_read_by_the_live_filter(table, tmp_path):
    """The fallback travels in the model file to the runtime model that live filters
    with; a file written before it loads with 0 and its floor (the filter as it was)."""
    from tracksense.classifiers.persistence import load_model, save_model
    from tracksense.classifiers.runtime import compile_model_data, load_runtime
    from tracksense.classifiers.temporal import filter_runs, make_filter

    model = TemperatureScaledClassifier(
        GradientBoostingReference(max_iter=10, n_threads=1), dwell_s=60.0
    ).fit(table)
    model.decision_fallback_ = 0.25  # whatever was fitted, the file must carry this
    path = save_model(model, tmp_path / "m.tsm")
    runtime = load_runtime(path)
    for back in (load_model(path), runtime):
        assert make_filter(back, kappa=2.0).fallback == 0.25
    # live (the runtime's one-row probabilities, update per window) == evaluate's filter
    run = table[table["recording"] == table["recording"].iloc[0]].sort_values("t_start")
    offline = make_filter(model, kappa=2.0)
    E = offline.batch_evidence(model.predict_proba(run))
    expected = filter_runs(
        offline, E, np.ones(len(run), dtype=bool), run["recording"].to_numpy(), run["t_start"]
    )
    live = make_filter(runtime, kappa=2.0)
    X = run[runtime.feature_names()].to_numpy(dtype=float)
    got = [live.update(np.exp(runtime.log_proba_row(x)), True) for x in X]
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    assert not np.allclose(expected, filter_runs(  # the share is in the report
        make_filter(model.estimator_, kappa=2.0), E, np.ones(len(run), dtype=bool),
        run["recording"].to_numpy(), run["t_start"],
    ))  # fmt: skip
    meta, arrays, _ = model._state()
    del meta["decision_fallback"]
    meta["decision_floor"] = 0.1
    manifest = {
        "kind": "calibrated",
        "params": {},
        "classes": list(model.classes_),
        "feature_names": model.feature_names(),
    }
    old = make_filter(compile_model_data(manifest, meta, arrays))
    assert (old.fallback, old.floor) == (0.0, 0.1)


def test_inner_split_is_grouped_by_recording_even_with_few_recordings(table):
    # 8 recordings < inner_folds: the split is capped, never silently per window.
    few = table[table["recording"].isin(sorted(table["recording"].unique())[:8])]
    seen: list[set[str]] = []

    class Spy(GradientBoostingReference):
        def fit(self, X, y=None):
            seen.append(set(X["recording"]))
            return super().fit(X, y)

    TemperatureScaledClassifier(
        Spy(max_iter=5, n_threads=1), inner_folds=10, calibration_folds=None
    ).fit(few.reset_index(drop=True))
    inner = seen[:-1]
    assert len(inner) == 8  # one fold per recording
    assert all(len(s) == 7 for s in inner)  # each inner model misses exactly one run
    assert seen[-1] == set(few["recording"])


def _runs_table(rng: np.random.Generator, centres: dict[str, np.ndarray], runs: int, tag: str):
    """Windows = class centre + a run effect shared by the run (sd 2) + window noise (sd 1)."""
    import pandas as pd

    rows = []
    for c, centre in centres.items():
        for r in range(runs):
            effect = rng.normal(0.0, 2.0, centre.shape)
            for w in centre + effect + rng.normal(0.0, 1.0, (30, len(centre))):
                rows.append(
                    {
                        "recording": f"{tag}{c}{r}",
                        "label": c,
                        **{f"f{i}": v for i, v in enumerate(w)},
                    }
                )
    return pd.DataFrame(rows)


def test_gate_accepts_new_runs_of_trained_terrains_and_rejects_a_new_terrain():
    """With 4 runs a class the window spread alone is the within-run spread; a new run
    carries its own run effect. The predictive covariance (within + (1 + 1/R) between,
    pooled over the classes' runs) accepts new runs; a terrain with a property none of
    them shows (a fourth feature high) is explained by none."""
    rng = np.random.default_rng(3)
    d = 8
    centres = {c: rng.normal(0.0, 1.0, d) + 12.0 * np.eye(d)[i] for i, c in enumerate("abc")}
    train = _runs_table(rng, centres, runs=4, tag="train")
    gate = DistanceGate().fit(train)
    assert gate.threshold_source_ == "held-out runs"
    assert gate.between_run_dof_ == 3 * (4 - 1)
    new_runs = _runs_table(rng, centres, runs=10, tag="new")
    assert gate.is_unknown(new_runs).mean() <= 0.05
    novel = _runs_table(rng, {"n": 18.0 * np.eye(d)[3]}, runs=4, tag="nov")
    assert gate.is_unknown(novel).mean() >= 0.95
    # the same windows as one run: no between-run spread, no held-out run to set the
    # threshold on; the gate is left unfitted and gates nothing (test_gate_runs.py)
    within_only = DistanceGate().fit(train.assign(recording="one run"))
    assert within_only.between_run_dof_ == 0 and within_only.unfit_reason_
    assert not within_only.is_unknown(new_runs).any()


def test_held_out_windows_weigh_by_the_training_tables_class_shares():
    """A class of few runs, held out on purpose, can be a large share of the scored
    windows; weighted, each class counts as in the training table, and its confident
    errors no longer set the uniform share for every class."""
    from tracksense.classifiers.calibration import class_share_weights, fit_calibration

    train = np.repeat([0, 1, 2], [900, 900, 100])  # class 2: few runs, 5 % of the windows
    held = np.repeat([0, 1, 2], [300, 300, 150])  # its long run held out: 20 % here
    w = class_share_weights(held, train)
    np.testing.assert_allclose(w.mean(), 1.0)
    np.testing.assert_allclose(
        np.bincount(held, weights=w) / len(held), np.bincount(train) / len(train)
    )
    # a class never scored does not count: the others share its weight
    w2 = class_share_weights(np.repeat([0, 1], [300, 100]), train)
    np.testing.assert_allclose(np.bincount(np.repeat([0, 1], [300, 100]), weights=w2), [200, 200])

    rng = np.random.default_rng(1)
    logits = rng.normal(0.0, 0.3, (len(held), 3))
    target = np.where(held == 2, 0, held)  # the scarce class's run: all called class 0
    logits[np.arange(len(held)), target] += 6.0
    _, eps_plain = fit_calibration(logits, held, uniform_mixture=True)
    _, eps_weighted = fit_calibration(logits, held, uniform_mixture=True, weights=w)
    assert eps_weighted < eps_plain


def test_a_column_never_measured_in_training_is_not_read(table):
    # trained on a 400 Hz IMU (its 200-400 Hz band NaN), a 1 kHz run's finite band power
    # changes nothing: the column is left out of the gate, whose distance is the same
    train = table.assign(acc_bp_200_400_db=np.nan)
    gate = DistanceGate(quantile=0.95).fit(train)
    assert "acc_bp_200_400_db" not in gate.feature_names_in_
    fast = table.assign(acc_bp_200_400_db=-60.0)
    np.testing.assert_array_equal(gate.distance(fast), gate.distance(table))
    assert gate.is_unknown(fast).mean() <= 0.1


def test_a_pilot_campaign_with_fewer_windows_than_inner_folds_calibrates():
    """3 runs of 2 windows per class (QA: 'n_splits=10 cannot be greater than the number of
    members in each class', a traceback): fewer inner folds; none of 2 windows: one line."""
    import pandas as pd
    import pytest

    from tracksense.errors import FeatureError

    rng = np.random.default_rng(5)
    rows = [
        {"recording": f"{c}{r}", "label": c, "f0": rng.normal(k * 3.0), "f1": rng.normal()}
        for k, c in enumerate(("a", "b", "c", "d"))
        for r in range(3)
        for _ in range(2)
    ]
    table = pd.DataFrame(rows)
    model = TemperatureScaledClassifier(_overfit(), inner_folds=10).fit(table, table["label"])
    assert model.calibration_["inner_folds_fitted"] >= 2
    one = table.groupby("label").head(1)  # one window per class: nothing to hold out
    with pytest.raises(FeatureError, match="too few windows to calibrate"):
        TemperatureScaledClassifier(_overfit()).fit(one, one["label"])


def test_parameters_at_their_bounds_are_reported():
    from tracksense.classifiers.kernels import (
        calibration_bounds_hit,
        calibration_bounds_note,
    )

    assert calibration_bounds_hit(1.7, 0.02) == []
    hit = calibration_bounds_hit(float(np.exp(3.0)), 0.49999)
    assert len(hit) == 2 and "e^+3" in hit[0] and "uniform share" in hit[1]
    assert calibration_bounds_note([{"at_bound": []}, None]) is None
    note = calibration_bounds_note([{"at_bound": hit}, {"at_bound": []}])
    assert note is not None and "in 1 of 2 fits" in note and "--no-calibration" in note
