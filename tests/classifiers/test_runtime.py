"""Compiled runtime models equal the estimators they come from, and need no scikit-learn."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from classifier_tables import make_table

from tracksense.classifiers.bayesnet import BayesNetClassifier
from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.persistence import load_model, save_model
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.classifiers.runtime import (
    CalibratedRuntime,
    RuntimeModel,
    compile_estimator,
    load_live_model,
    load_runtime,
)
from tracksense.errors import FeatureError


def _gbm(**kw):
    return GradientBoostingReference(max_iter=25, min_samples_leaf=10, n_threads=1, **kw)


MODELS = {
    "gbm": _gbm,
    "gbm_paper": lambda: _gbm(features="paper"),
    "bayesnet_naive": lambda: BayesNetClassifier("full", structure="naive"),
    # TAN with NaN evidence: rows with a missing parent take the einsum path
    "bayesnet_tan": lambda: BayesNetClassifier("full", structure="tan", max_features=6),
    "bayesnet_vectorized": lambda: BayesNetClassifier(
        "full", structure="tan", inference="vectorized"
    ),
    "calibrated_gbm": lambda: TemperatureScaledClassifier(_gbm()),
    "calibrated_bayesnet": lambda: TemperatureScaledClassifier(BayesNetClassifier("paper")),
}


@pytest.fixture(scope="module")
def train_test():
    return make_table(400, seed=1), make_table(200, seed=2, nan_fraction=0.4)


@pytest.fixture(scope="module")
def fitted(train_test):
    train, _ = train_test
    return {name: make().fit(train) for name, make in MODELS.items()}


def _matrix(model, table):
    return table[model.feature_names()].to_numpy(dtype=float)


@pytest.mark.parametrize("name", list(MODELS))
def test_runtime_equals_the_estimator(fitted, train_test, name):
    model = fitted[name]
    _, test = train_test
    runtime = compile_estimator(model)
    assert isinstance(runtime, RuntimeModel)
    assert runtime.feature_names() == model.feature_names()
    assert list(runtime.classes_) == list(model.classes_)
    X = _matrix(model, test)
    assert np.isnan(X).any()  # missing features are part of the check
    expected = model.predict_proba(test)
    np.testing.assert_allclose(runtime.predict_proba(X), expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        runtime.predict_log_proba(X), model.predict_log_proba(test), rtol=1e-12, atol=1e-12
    )
    assert list(runtime.predict(X)) == list(model.predict(test))
    # one window at a time (the live loop) gives the rows of the batch
    # (its float-arithmetic row path: the tree walk of one row, softmax and calibration)
    for i in range(0, len(X), 7):
        np.testing.assert_allclose(runtime.predict_proba(X[i]), expected[i : i + 1], rtol=1e-12)
        np.testing.assert_allclose(
            runtime.predict_log_proba(X[i]), runtime.predict_log_proba(X)[i : i + 1], rtol=1e-12
        )


@pytest.mark.parametrize("name", ["gbm", "bayesnet_tan", "calibrated_gbm"])
def test_runtime_from_the_model_file_equals_the_estimator(fitted, train_test, tmp_path, name):
    _, test = train_test
    path = save_model(fitted[name], tmp_path / name)
    runtime = load_runtime(path)
    assert runtime is not None and load_live_model(path).__class__ is runtime.__class__
    back = load_model(path)
    np.testing.assert_allclose(
        runtime.predict_proba(_matrix(back, test)), back.predict_proba(test), rtol=1e-12, atol=1e-14
    )
    if name.startswith("calibrated"):
        assert isinstance(runtime, CalibratedRuntime)
        assert runtime.temperature == back.temperature_
        assert runtime.epsilon == back.epsilon_


def test_binary_and_single_class_boosting():
    table = make_table(200, seed=3)
    for labels in (["asphalt", "gravel"], ["mud"]):
        sub = table[table["label"].isin(labels)]
        model = _gbm().fit(sub)
        runtime = compile_estimator(model)
        np.testing.assert_allclose(
            runtime.predict_proba(_matrix(model, sub)), model.predict_proba(sub), rtol=1e-12
        )


def test_unsupported_kinds_fall_back_to_the_estimator(tmp_path):
    from test_physics import TRUTH, physics_table

    ptable = physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH))], seed=7)
    physics = PhysicsHypothesisClassifier(max_nfev=5).fit(ptable)
    assert compile_estimator(physics) is None
    path = save_model(physics, tmp_path / "physics")
    assert load_runtime(path) is None
    assert isinstance(load_live_model(path), PhysicsHypothesisClassifier)
    exact = BayesNetClassifier("paper", inference="exact").fit(make_table(120, seed=4))
    assert compile_estimator(exact) is None
    assert compile_estimator(object()) is None


def test_bad_input_is_one_line_feature_error(fitted):
    runtime = compile_estimator(fitted["gbm"])
    n = runtime.n_features_in_
    with pytest.raises(FeatureError, match=f"expected {n} feature values"):
        runtime.predict_proba(np.zeros(n + 1))
    x = np.zeros(n)
    x[0] = np.inf
    with pytest.raises(FeatureError, match="infinite"):
        runtime.predict_proba(x)


def test_runtime_loads_and_predicts_without_sklearn_or_pandas(fitted, tmp_path):
    path = save_model(fitted["calibrated_gbm"], tmp_path / "m")
    code = (
        "import sys, numpy as np\n"
        "from tracksense.classifiers.runtime import load_live_model\n"
        f"m = load_live_model({str(path)!r})\n"
        "p = m.predict_proba(np.full(m.n_features_in_, np.nan))\n"
        "assert p.shape == (1, len(m.classes_)) and abs(p.sum() - 1) < 1e-12\n"
        "print(sorted(k for k in ('pandas', 'sklearn', 'pgmpy', 'scipy') if k in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_row_softmax_and_calibration_equal_the_kernels_and_leave_non_finite_rows_to_them():
    from tracksense.classifiers.kernels import calibrated_log_proba, log_softmax
    from tracksense.classifiers.runtime import calibrated_row, log_softmax_row

    rng = np.random.default_rng(2)
    for _ in range(50):
        z = rng.normal(scale=20, size=5)
        np.testing.assert_allclose(log_softmax_row(z), log_softmax(z[None])[0], rtol=1e-13)
        for eps in (0.0, 0.01, 0.3):
            np.testing.assert_allclose(
                calibrated_row(z, 1.7, eps), calibrated_log_proba(z[None], 1.7, eps)[0], rtol=1e-13
            )
    z = np.array([0.0, -np.inf, 1.0])
    assert log_softmax_row(z) is None and calibrated_row(z, 1.0, 0.1) is None


@pytest.mark.parametrize("max_depth", [1, 3, 4, 6])
def test_one_row_walks_equal_the_batch_forest_exactly_in_their_order(train_test, max_depth):
    from tracksense.classifiers.runtime import BitTableWalk, RowWalk, row_walk

    train, test = train_test
    model = _gbm(max_depth=max_depth).fit(train)
    forest = compile_estimator(model).forest
    walk = row_walk(forest)
    # shallow trees (the default depth 3) take the bit table, deeper ones the level walk
    assert isinstance(walk, BitTableWalk if max_depth <= 4 else RowWalk)
    X = _matrix(model, test)
    X[::5, :3] = np.nan  # missing values on both sides of the splits
    batch = forest.raw(X)
    reference = RowWalk(forest)
    for x, expected in zip(X, batch, strict=True):
        got = walk.raw(x)
        np.testing.assert_array_equal(got, reference.raw(x))  # same sum order
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)


def test_a_split_on_nan_sends_nan_right_and_every_value_left():
    """scikit-learn's split "non-missing left, missing right" has an infinite threshold."""
    from tracksense.classifiers.kernels import NODE_FIELDS, Forest
    from tracksense.classifiers.runtime import row_walk

    dtype = [
        ("value", "f8"), ("feature_idx", "u4"), ("num_threshold", "f8"),
        ("missing_go_to_left", "u1"), ("left", "u4"), ("right", "u4"), ("depth", "u4"),
        ("is_leaf", "u1"),
    ]  # fmt: skip
    assert {n for n, _ in dtype} == set(NODE_FIELDS)
    nodes = np.array(
        [(0, 1, np.inf, 0, 1, 2, 0, 0), (-1.0, 0, 0, 0, 0, 0, 1, 1), (2.0, 0, 0, 0, 0, 0, 1, 1)],
        dtype=dtype,
    )
    forest = Forest.from_node_arrays([[nodes]])
    walk = row_walk(forest)
    for x, leaf in (([0.0, 5.0], -1.0), ([0.0, -1e300], -1.0), ([0.0, np.nan], 2.0)):
        x = np.array(x)
        assert walk.raw(x).tolist() == forest.raw(x[None])[0].tolist() == [leaf]


def test_the_gate_row_path_equals_its_batch_and_refuses_an_infinite_feature(
    fitted, train_test, tmp_path
):
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.runtime import load_runtime_gate

    train, test = train_test
    gate = DistanceGate(quantile=0.5).fit(train)  # rejects about half: both verdicts
    runtime = load_runtime_gate(save_model(fitted["gbm"], tmp_path / "g", gate=gate))
    np.testing.assert_allclose(
        runtime.distance(test[runtime.feature_names]), gate.distance(test), rtol=1e-10
    )
    X = test[runtime.feature_names].to_numpy(dtype=float)
    assert np.isnan(X).any()
    expected = runtime.is_unknown(X)
    assert expected.any() and not expected.all()  # both verdicts are part of the check
    assert [runtime.row_is_unknown(x) for x in X] == expected.tolist()
    x = X[0].copy()
    x[1] = np.inf
    with pytest.raises(FeatureError, match="infinite"):
        runtime.row_is_unknown(x)
