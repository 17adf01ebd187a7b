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
