"""Compiled runtime models: a saved classifier's prediction without scikit-learn or pandas.

The live loop classifies one window at a time. Through the estimators, each decision pays
for a 1-row DataFrame, scikit-learn's validation and the calibration wrapper (~1 ms around
the ~0.5 ms of the trees), and the process pays ~170 MB of RSS for importing scikit-learn
and pandas. A runtime model is built straight from the plain data of a ``.tsm`` file
(:func:`~tracksense.classifiers.persistence.read_model_data`, JSON + NPZ) and runs the very
kernels the estimators predict with (:mod:`.kernels`), so its output equals
``estimator.predict_proba`` to round-off (tests/classifiers/test_runtime.py checks every
supported kind).

Supported kinds: ``gbm``, ``bayesnet`` (inference ``"auto"`` or ``"vectorized"``) and
``calibrated`` wrapping one of them. Not supported, so :func:`load_live_model` falls back to
the full estimator (and the live loop to its DataFrame path): ``physics`` (its scoring and
recursion read a feature table and belong to :mod:`.physics`) and a Bayesian network with
``inference="exact"`` (pgmpy variable elimination). The out-of-distribution gate stored in
a model file runs as :class:`RuntimeGate`.

Input: float64 features in the model's column order (:meth:`RuntimeModel.feature_names`),
NaN for a missing feature; one row as a 1-D vector or many as a 2-D array.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.classifiers.kernels import (
    BayesNetTables,
    ClassGaussianNovelty,
    Forest,
    JointLogLikelihoodMixin,
    as_float_rows,
    boosting_scores,
    calibrated_log_proba,
    discretise,
    log_softmax,
)
from tracksense.errors import ModelError

__all__ = [
    "BayesNetRuntime",
    "CalibratedRuntime",
    "GradientBoostingRuntime",
    "RowWalk",
    "RuntimeGate",
    "RuntimeModel",
    "calibrated_row",
    "compile_estimator",
    "compile_model_data",
    "load_live_model",
    "load_runtime",
    "load_runtime_gate",
    "log_softmax_row",
]


class RuntimeModel(JointLogLikelihoodMixin):
    """Base of the runtime models: class names, feature order, log-probabilities.

    A subclass implements ``predict_joint_log_proba``; the mixin derives the rest.

    Parameters
    ----------
    classes : sequence
        Class labels, in the order of the probability columns.
    feature_names : sequence of str
        The model's input columns, in order.
    """

    kind = ""

    def __init__(self, classes: Any, feature_names: Any) -> None:
        self.classes_ = np.asarray(classes)
        self._features = [str(n) for n in feature_names]
        self.n_features_in_ = len(self._features)

    def feature_names(self) -> list[str]:
        """Input columns, in the order :meth:`predict_log_proba` expects them."""
        return list(self._features)

    def _rows(self, X: Any) -> np.ndarray:
        return as_float_rows(X, self.n_features_in_, f"{self.kind} runtime model")

    def predict_log_proba(self, X: Any) -> np.ndarray:
        jll = self.predict_joint_log_proba(X)
        if jll.shape[0] == 1:  # one window (live): a few floats, not numpy calls
            row = log_softmax_row(jll[0])
            if row is not None:
                return row[None, :]
        return log_softmax(jll)


def log_softmax_row(z: np.ndarray) -> np.ndarray | None:
    """:func:`~tracksense.classifiers.kernels.log_softmax` of one finite row in float
    arithmetic (equal to round-off); None for a row with a non-finite value (the kernel
    decides those). A handful of classes costs ~2 us here, ~20 us through numpy calls."""
    v = z.tolist()
    if not all(map(math.isfinite, v)):
        return None
    top = max(v)
    shifted = [a - top for a in v]
    lse = math.log(sum(math.exp(a) for a in shifted))
    return np.array([a - lse for a in shifted])


def _logaddexp(x: float, y: float) -> float:
    """numpy's ``logaddexp`` of two finite floats (its branches, in float arithmetic)."""
    if x == y:
        return x + math.log(2.0)
    d = x - y
    return x + math.log1p(math.exp(-d)) if d > 0 else y + math.log1p(math.exp(d))


def calibrated_row(logp: np.ndarray, temperature: float, epsilon: float) -> np.ndarray | None:
    """:func:`~tracksense.classifiers.kernels.calibrated_log_proba` of one finite row in
    float arithmetic (equal to round-off); None where the kernel must decide."""
    lp = log_softmax_row(np.asarray(logp, dtype=np.float64) / temperature)
    if lp is None or epsilon <= 0.0:
        return lp
    a, b = math.log1p(-epsilon), math.log(epsilon / lp.size)
    return np.array([_logaddexp(a + v, b) for v in lp.tolist()])


class GradientBoostingRuntime(RuntimeModel):
    """The trees of a :class:`~tracksense.classifiers.reference.GradientBoostingReference`.

    Parameters
    ----------
    classes, feature_names
        See :class:`RuntimeModel`.
    baseline : ndarray (1, n_trees_per_iteration)
        Raw score before the first tree.
    forest : Forest or None
        The trees (None when the model has none).
    """

    kind = "gbm"

    def __init__(
        self, classes: Any, feature_names: Any, baseline: np.ndarray, forest: Forest | None
    ) -> None:
        super().__init__(classes, feature_names)
        self.baseline = np.asarray(baseline, dtype=np.float64).reshape(1, -1)
        self.forest = forest
        self._walk = RowWalk(forest) if forest is not None else None

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        Xa = self._rows(X)
        n_classes = len(self.classes_)
        if Xa.shape[0] != 1 or n_classes == 1 or self._walk is None or not self._walk.usable:
            return boosting_scores(Xa, self.baseline, self.forest, n_classes)
        raw = self.baseline + self._walk.raw(Xa[0])[None, :]
        if raw.shape[1] == 1:  # binary: one logit for the second class (boosting_scores)
            raw = np.hstack([np.zeros_like(raw), raw])
        return raw


class RowWalk:
    """:meth:`~tracksense.classifiers.kernels.Forest.raw` of one row (a live window): the
    same lock-step walk on 1-D arrays, without the (rows x trees) fancy indexing, the
    children in one array and the per-class sums in one ``reduceat`` over the trees sorted
    by class (70 -> 37 us for 800 trees; equal to round-off in the sum order).
    NaN goes where ``missing_go_to_left`` says (``NaN <= t`` is False), else ``x <= t`` left.
    """

    def __init__(self, forest: Forest) -> None:
        self.forest = forest
        order = np.argsort(forest.tree_class, kind="stable")
        self.roots = forest.roots[order]
        self.starts = np.searchsorted(forest.tree_class[order], np.arange(forest.n_classes))
        # reduceat needs every class to own a tree (an empty class would get a neighbour's)
        self.usable = bool(
            forest.roots.size
            and np.array_equal(np.unique(forest.tree_class), np.arange(forest.n_classes))
        )
        self.children = np.stack([forest.right, forest.left], axis=1).ravel()  # [2 node + left]

    def raw(self, x: np.ndarray) -> np.ndarray:
        """Sum of the leaf values per class of the row ``x`` (n_features,)."""
        f = self.forest
        node = self.roots
        for _ in range(f.depth - 1):
            xv = x[f.feature[node]]
            left = (xv <= f.threshold[node]) | (np.isnan(xv) & f.missing_left[node])
            node = self.children[2 * node + left]
        return np.add.reduceat(f.value[node], self.starts)


class BayesNetRuntime(RuntimeModel):
    """The tables of a :class:`~tracksense.classifiers.bayesnet.BayesNetClassifier`.

    Parameters
    ----------
    classes, feature_names
        See :class:`RuntimeModel`.
    support : ndarray of bool (n_features,)
        Inputs that are nodes of the network.
    bin_edges : list of ndarray
        Bin edges of each node (outer edges at -inf / inf).
    tables : BayesNetTables
        Structure and CPDs.
    inference : {"auto", "vectorized"}
        As the estimator's parameter ("exact" needs pgmpy and is not compiled).
    """

    kind = "bayesnet"

    def __init__(
        self,
        classes: Any,
        feature_names: Any,
        support: np.ndarray,
        bin_edges: list[np.ndarray],
        tables: BayesNetTables,
        inference: str = "auto",
    ) -> None:
        super().__init__(classes, feature_names)
        self.support = np.asarray(support, dtype=bool)
        self.bin_edges = bin_edges
        self.tables = tables
        self.inference = inference

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        codes = discretise(self._rows(X)[:, self.support], self.bin_edges)
        return self.tables.joint_log_proba(codes, self.inference)


class CalibratedRuntime(RuntimeModel):
    """Calibration of a runtime model: temperature, then a uniform share epsilon.

    Parameters
    ----------
    inner : RuntimeModel
        The wrapped model.
    temperature : float
        T > 0 of :class:`~tracksense.classifiers.calibration.TemperatureScaledClassifier`.
    epsilon : float
        Its uniform share, in [0, 0.5].
    decision_floor : float
        Its temporal filter's decision floor (``decision_floor_``, in [0, 0.5]).
    """

    kind = "calibrated"

    def __init__(
        self,
        inner: RuntimeModel,
        temperature: float,
        epsilon: float = 0.0,
        decision_floor: float = 0.0,
    ) -> None:
        super().__init__(inner.classes_, inner.feature_names())
        self.inner = inner
        self.temperature = float(temperature)
        self.epsilon = float(epsilon)
        self.decision_floor_ = float(decision_floor)  # read by temporal.make_filter

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        # the kernel of TemperatureScaledClassifier.predict_joint_log_proba
        lp = self.inner.predict_log_proba(X)
        if lp.shape[0] == 1:
            row = calibrated_row(lp[0], self.temperature, self.epsilon)
            if row is not None:
                return row[None, :]
        return calibrated_log_proba(lp, self.temperature, self.epsilon)


def compile_model_data(
    manifest: dict[str, Any],
    state: dict[str, Any],
    arrays: dict[str, np.ndarray],
) -> RuntimeModel | None:
    """A runtime model from a model file's plain content; None for an unsupported kind.

    ``manifest`` needs ``kind``, ``params``, ``classes`` and ``feature_names`` (as
    :func:`~tracksense.classifiers.persistence.save_model` writes them).
    """
    kind = manifest["kind"]
    classes = manifest["classes"]
    names = manifest["feature_names"]
    params = manifest.get("params", {})
    if kind == "gbm":
        forest = None
        if "nodes" in arrays and len(arrays["tree_sizes"]):
            forest = Forest.from_flat(
                arrays["nodes"], arrays["tree_sizes"], arrays["trees_per_iteration"]
            )
        return GradientBoostingRuntime(classes, names, arrays["baseline"], forest)
    if kind == "bayesnet":
        inference = params.get("inference", "auto")
        if inference not in ("auto", "vectorized"):
            return None  # exact inference runs pgmpy
        nodes = [str(n) for n in state["node_names"]]
        parents = {str(k): [str(p) for p in v] for k, v in state["parents"].items()}
        cpds = {k.removeprefix("cpd::"): v for k, v in arrays.items() if k.startswith("cpd::")}
        edges = [arrays[f"edges::{j}"] for j in range(len(nodes))]
        tables = BayesNetTables(nodes, parents, cpds, len(classes))
        return BayesNetRuntime(classes, names, state["support"], edges, tables, inference)
    if kind == "calibrated":
        inner_manifest = {
            "kind": state["inner_kind"],
            "params": state["inner_params"],
            "classes": state["inner_classes"],
            "feature_names": names,
        }
        inner = compile_model_data(inner_manifest, state["inner_state"], arrays)
        if inner is None:
            return None
        return CalibratedRuntime(
            inner,
            state["temperature"],
            state.get("epsilon", 0.0),
            state.get("decision_floor", 0.0),
        )
    return None  # physics: see the module docstring


def load_runtime(path: str | Path) -> RuntimeModel | None:
    """The runtime model of a ``.tsm`` file; None when its kind is not supported.

    A caller needing more of the file (gate, windowing) opens it once with
    :class:`~tracksense.classifiers.persistence.ModelFile` instead.

    Raises
    ------
    ModelError
        As :func:`~tracksense.classifiers.persistence.load_model` (foreign, tampered or
        corrupt file).
    """
    from tracksense.classifiers.persistence import ModelFile

    return ModelFile.open(path).runtime()  # type: ignore[no-any-return]


def load_live_model(path: str | Path) -> Any:
    """What the live loop runs: the runtime model, else the full estimator (physics)."""
    from tracksense.classifiers.persistence import ModelFile

    return ModelFile.open(path).live_model()


def compile_estimator(model: Any) -> RuntimeModel | None:
    """The runtime model of a fitted tracksense estimator (None: kind not supported).

    Built from the same plain state the model file would hold, so it predicts as the
    estimator loaded from that file.
    """
    from tracksense.classifiers.persistence import jsonable, kind_of, plain_params

    try:
        kind = kind_of(model)
    except ModelError:
        return None
    state, arrays, _ = model._state()
    manifest = {
        "kind": kind,
        "params": plain_params(model),
        "classes": list(model.classes_),
        "feature_names": model.feature_names(),
    }
    return compile_model_data(manifest, jsonable(state), arrays)


class RuntimeGate:
    """The out-of-distribution gate of a model file, in numpy only (see ``DistanceGate``).

    A window is unknown when its Mahalanobis distance to the nearest class Gaussian, per
    observed feature, exceeds the threshold, or when it has no finite feature. One window
    costs K small quadratic forms (the precisions of its NaN pattern are cached).
    """

    def __init__(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self.feature_names = [str(n) for n in meta["features"]]
        self.threshold = float(meta["threshold"])
        try:
            self.novelty = ClassGaussianNovelty(
                arrays["mean"], arrays["scale"], arrays["locations"], arrays["covariances"]
            )
        except (KeyError, ValueError) as err:
            raise ModelError(f"gate arrays do not match its feature list: {err}") from err
        if self.novelty.mean.shape != (len(self.feature_names),):
            raise ModelError("gate arrays do not match its feature list")

    def distance(self, X: Any) -> np.ndarray:
        """Novelty score per window, (n,)."""
        return self.novelty.score(as_float_rows(X, len(self.feature_names), "gate"))

    def is_unknown(self, X: Any) -> np.ndarray:
        """True where no trained class explains the window."""
        return ~(self.distance(X) <= self.threshold)


def load_runtime_gate(path: str | Path) -> RuntimeGate | None:
    """The gate stored in a model file, ready for the live loop (None: the file has none)."""
    from tracksense.classifiers.persistence import ModelFile

    return ModelFile.open(path).runtime_gate()  # type: ignore[no-any-return]
