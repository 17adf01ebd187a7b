"""scikit-learn estimator contract of the three classifiers."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from tracksense.classifiers.bayesnet import BayesNetClassifier
from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.errors import FeatureError

# Checks a discretising or generative classifier cannot pass, with the reason.
_BN_EXPECTED: dict[str, str] = {}
_PHYS_EXPECTED = {
    "check_classifier_data_not_an_array": "fed a DataFrame without the physics columns "
    "(mu_r, current_mean, ...): refused with "
    "FeatureError by design; plain arrays are scored with per-hypothesis Gaussians",
}


def _expected(est):
    if isinstance(est, BayesNetClassifier):
        return _BN_EXPECTED
    if isinstance(est, PhysicsHypothesisClassifier):
        return _PHYS_EXPECTED
    return {}


@parametrize_with_checks(
    [
        GradientBoostingReference(max_iter=10, n_threads=1),
        BayesNetClassifier("full"),
        PhysicsHypothesisClassifier(),
        TemperatureScaledClassifier(GradientBoostingReference(max_iter=5, n_threads=1)),
    ],
    expected_failed_checks=_expected,
)
def test_sklearn_contract(estimator, check):
    check(estimator)


@pytest.mark.parametrize("make", [GradientBoostingReference, PhysicsHypothesisClassifier])
def test_missing_columns_raise_one_line_feature_error(table, make):
    est = make(features=["current_mean", "acc_h1_db", "nope_a", "nope_b"])
    with pytest.raises(FeatureError, match="nope_a, nope_b") as info:
        est.fit(table)
    assert "\n" not in str(info.value)


def test_arrays_and_tables_give_the_same_model(table):
    cols = ["current_mean", "acc_h1_db", "current_psd_db"]
    a = GradientBoostingReference(features=cols, max_iter=10, n_threads=1).fit(table)
    b = GradientBoostingReference(max_iter=10, n_threads=1)
    b.fit(table[cols].to_numpy(), table["label"])
    assert np.allclose(a.predict_proba(table), b.predict_proba(table[cols].to_numpy()))


@pytest.mark.parametrize("make", [GradientBoostingReference, BayesNetClassifier])
def test_label_bookkeeping_is_never_a_feature(table, make):
    # An extracted table carries label_fraction and label_mixed (features.labels): numbers
    # set from the labels, which a classifier must not learn (live rows do not have them).
    t = table.assign(label_fraction=1.0, label_mixed=False, n_imu=170, n_motor=170)
    est = make().fit(t)
    used = set(map(str, est.feature_names_in_))
    assert used and not used & {"label_fraction", "label_mixed", "n_imu", "n_motor"}
