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
    "BitTableWalk",
    "CalibratedRuntime",
    "GradientBoostingRuntime",
    "RowWalk",
    "RuntimeGate",
    "RuntimeModel",
    "calibrated_list",
    "calibrated_row",
    "compile_estimator",
    "compile_model_data",
    "load_live_model",
    "load_runtime",
    "load_runtime_gate",
    "log_softmax_list",
    "log_softmax_row",
    "row_walk",
    "runtime_of",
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
        Xa = self._rows(X)
        if Xa.shape[0] == 1:  # one window (live): a few floats, not numpy calls
            row = self.log_proba_row(Xa[0])
            return np.array(row)[None, :]
        return log_softmax(self.predict_joint_log_proba(Xa))

    def joint_row(self, x: np.ndarray) -> list[float] | None:
        """Joint log-likelihood of one checked row as floats; None: no fast path (the
        subclass's :meth:`predict_joint_log_proba` computes it)."""
        return None

    def log_proba_row(self, x: np.ndarray) -> list[float]:
        """Log-probabilities of one window ``x`` (n_features,) float64, as floats: the live
        loop's path (equal to a row of :meth:`predict_log_proba` to round-off)."""
        x = self._row(x)
        jll = self.joint_row(x)
        if jll is not None:
            row = log_softmax_list(jll)
            if row is not None:
                return row
        return log_softmax(self.predict_joint_log_proba(x[None, :]))[0].tolist()

    def _row(self, x: Any) -> np.ndarray:
        """One row, checked as :meth:`_rows` checks rows (cheaply for a float64 vector)."""
        if (
            not isinstance(x, np.ndarray)
            or x.dtype != np.float64
            or x.shape != (self.n_features_in_,)
        ):
            return self._rows(x)[0]
        values = x.tolist()  # one numpy call, not two (isinf, any) on a cold window
        if math.inf in values or -math.inf in values:
            return self._rows(x)[0]  # the one-line FeatureError
        return x


def log_softmax_list(v: list[float]) -> list[float] | None:
    """:func:`~tracksense.classifiers.kernels.log_softmax` of one finite row of floats in
    float arithmetic (equal to round-off); None for a row with a non-finite value (the
    kernel decides those). A handful of classes costs ~2 us here, ~20 us through numpy."""
    if not all(map(math.isfinite, v)):
        return None
    top = max(v)
    shifted = [a - top for a in v]
    lse = math.log(sum(math.exp(a) for a in shifted))
    return [a - lse for a in shifted]


def log_softmax_row(z: np.ndarray) -> np.ndarray | None:
    """:func:`log_softmax_list` of an array row, as an array (None: not finite)."""
    row = log_softmax_list(np.asarray(z, dtype=np.float64).tolist())
    return None if row is None else np.array(row)


def _logaddexp(x: float, y: float) -> float:
    """numpy's ``logaddexp`` of two finite floats (its branches, in float arithmetic)."""
    if x == y:
        return x + math.log(2.0)
    d = x - y
    return x + math.log1p(math.exp(-d)) if d > 0 else y + math.log1p(math.exp(d))


def calibrated_list(logp: list[float], temperature: float, epsilon: float) -> list[float] | None:
    """:func:`~tracksense.classifiers.kernels.calibrated_log_proba` of one finite row of
    floats in float arithmetic (equal to round-off); None where the kernel must decide."""
    lp = log_softmax_list([v / temperature for v in logp])
    if lp is None or epsilon <= 0.0:
        return lp
    a, b = math.log1p(-epsilon), math.log(epsilon / len(lp))
    return [_logaddexp(a + v, b) for v in lp]


def calibrated_row(logp: np.ndarray, temperature: float, epsilon: float) -> np.ndarray | None:
    """:func:`calibrated_list` of an array row, as an array (None: the kernel decides)."""
    row = calibrated_list(np.asarray(logp, dtype=np.float64).tolist(), temperature, epsilon)
    return None if row is None else np.array(row)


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
        self._baseline = self.baseline[0].tolist()
        self._walk = row_walk(forest)

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        Xa = self._rows(X)
        if Xa.shape[0] == 1:
            row = self.joint_row(Xa[0])
            if row is not None:
                return np.array(row)[None, :]
        return boosting_scores(Xa, self.baseline, self.forest, len(self.classes_))

    def joint_row(self, x: np.ndarray) -> list[float] | None:
        if len(self.classes_) == 1 or self._walk is None:
            return None
        # the same float additions as boosting_scores' baseline + forest.raw
        raw = [b + r for b, r in zip(self._baseline, self._walk.raw(x).tolist(), strict=True)]
        return [0.0, *raw] if len(raw) == 1 else raw  # binary: a logit for the second class


MAX_TABLE_LEVELS = 4  # split levels of the bit-table walk: 15 splits, a 2^16-entry (512 KiB) table


def row_walk(forest: Forest | None) -> BitTableWalk | RowWalk | None:
    """The one-row tree walk of ``forest``: :class:`BitTableWalk` when its trees are
    shallow (the default boosting's depth 3), else :class:`RowWalk`; None when neither
    applies (no trees, or a class without a tree)."""
    if forest is None or not forest.roots.size:
        return None
    if not np.array_equal(np.unique(forest.tree_class), np.arange(forest.n_classes)):
        return None  # reduceat needs every class to own a tree
    if forest.depth - 1 <= MAX_TABLE_LEVELS:
        return BitTableWalk(forest)
    return RowWalk(forest)


class BitTableWalk:
    """:meth:`~tracksense.classifiers.kernels.Forest.raw` of one row (a live window) in a
    fixed ~10 numpy calls, whatever the number of trees or levels.

    Each tree is laid out as a complete binary tree of its L split levels (breadth first;
    a leaf above the last level goes on as always-left splits), the trees sorted by class.
    Every split of every tree is compared at once, the 2^L - 1 outcomes of a tree packed
    into one integer (``packbits``), and a table maps that integer to the leaf the
    outcomes lead to. The row is read twice, NaN kept (``NaN <= t`` is False: right) and
    NaN as -inf (``-inf <= t``: left); a split whose missing values go left reads the
    second. The per-class sums are one ``reduceat`` in :class:`RowWalk`'s order (equal).
    On a window after the features' work (cold caches), each numpy call costs ~10-20 us:
    the number of calls, not the arithmetic, is the cost. Its buffers are reused: one
    thread at a time (the live loop's classifier thread).
    """

    def __init__(self, forest: Forest) -> None:
        order = np.argsort(forest.tree_class, kind="stable")
        n, levels = len(order), max(forest.depth - 1, 0)
        inner = ~forest.is_leaf
        d = int(forest.feature[inner].max()) + 1 if inner.any() else 1
        self.n_features = d
        self.starts = np.searchsorted(forest.tree_class[order], np.arange(forest.n_classes))
        nodes = forest.roots[order][:, None]
        feats, thresholds = [], []
        for _ in range(levels):
            leaf = forest.is_leaf[nodes]
            # a leaf goes on as an always-left split of the NaN -> -inf copy (-inf <= inf)
            feats.append(np.where(leaf, d, forest.feature[nodes] + d * forest.missing_left[nodes]))
            thresholds.append(np.where(leaf, np.inf, forest.threshold[nodes]))
            # children: (n, 2^l) -> (n, 2^(l+1)), left then right of each node
            nodes = np.stack([forest.left[nodes], forest.right[nodes]], axis=-1).reshape(n, -1)
        splits = (1 << levels) - 1
        bits = 8 * max(1, -(-splits // 8))  # whole bytes per tree
        pad = bits - splits  # bits no leaf depends on
        self.feature = np.hstack([*feats, np.full((n, pad), d)]).astype(np.intp).ravel()
        self.threshold = np.hstack([*thresholds, np.full((n, pad), np.inf)]).ravel()
        self.leaf_value = np.ascontiguousarray(forest.value[nodes].ravel())
        self._code = np.dtype(f">u{bits // 8}")
        self._table = _leaf_table(levels, bits).astype(np.intp)
        self._base = np.arange(n, dtype=np.intp) << levels  # first leaf of each tree
        self._x2 = np.empty(2 * d)
        self._v = np.empty(self.feature.size)
        self._le = np.empty(n * bits, dtype=bool)
        self._leaf = np.empty(n, dtype=np.intp)
        self._values = np.empty(n)

    def raw(self, x: np.ndarray) -> np.ndarray:
        """Sum of the leaf values per class of the row ``x`` (n_features,)."""
        d, x2 = self.n_features, self._x2
        np.copyto(x2[:d], x[:d])
        np.fmax(x[:d], -np.inf, out=x2[d:])  # NaN -> -inf (fmax ignores a NaN)
        x2.take(self.feature, out=self._v, mode="clip")  # indices < 2 d by construction
        np.less_equal(self._v, self.threshold, out=self._le)
        code = np.packbits(self._le).view(self._code)  # a whole number of bytes per tree
        leaf = self._table.take(code, out=self._leaf, mode="clip")
        leaf += self._base
        values = self.leaf_value.take(leaf, out=self._values, mode="clip")
        return np.add.reduceat(values, self.starts)


def _leaf_table(levels: int, bits: int) -> np.ndarray:
    """Leaf (0 .. 2^levels - 1) each packed outcome code leads to: bit j, from the most
    significant, is True when split j (breadth first, children of j at 2 j + 1 and
    2 j + 2) sends the row left."""
    code = np.arange(1 << bits)
    node = np.zeros_like(code)
    for _ in range(levels):
        left = (code >> (bits - 1 - node)) & 1
        node = 2 * node + 2 - left
    return node - ((1 << levels) - 1)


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
    decision_fallback : float
        Its temporal filter's window share (``decision_fallback_``, in [0, 1]).
    """

    kind = "calibrated"

    def __init__(
        self,
        inner: RuntimeModel,
        temperature: float,
        epsilon: float = 0.0,
        decision_floor: float = 0.0,
        decision_fallback: float = 0.0,
    ) -> None:
        super().__init__(inner.classes_, inner.feature_names())
        self.inner = inner
        self.temperature = float(temperature)
        self.epsilon = float(epsilon)
        self.decision_floor_ = float(decision_floor)  # read by temporal.make_filter
        self.decision_fallback_ = float(decision_fallback)  # likewise

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        # the kernel of TemperatureScaledClassifier.predict_joint_log_proba
        Xa = self._rows(X)
        if Xa.shape[0] == 1:
            return np.array(self.joint_row(Xa[0]))[None, :]
        return calibrated_log_proba(
            self.inner.predict_log_proba(Xa), self.temperature, self.epsilon
        )

    def joint_row(self, x: np.ndarray) -> list[float]:
        lp = self.inner.log_proba_row(x)
        row = calibrated_list(lp, self.temperature, self.epsilon)
        if row is None:
            return calibrated_log_proba(np.array([lp]), self.temperature, self.epsilon)[0].tolist()
        return row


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
            state.get("decision_fallback", 0.0),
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

    def row_is_unknown(self, x: np.ndarray) -> bool:
        """:meth:`is_unknown` of one window ``x`` (n_features,) float64: the live loop's
        path (the score of :meth:`ClassGaussianNovelty.score_row`, no per-window arrays)."""
        d = len(self.feature_names)
        if not isinstance(x, np.ndarray) or x.dtype != np.float64 or x.shape != (d,):
            x = as_float_rows(x, d, "gate")[0]
        values = x.tolist()  # one numpy call, not two (isinf, any) on a cold window
        if math.inf in values or -math.inf in values:
            as_float_rows(x, d, "gate")  # the one-line FeatureError
        return not self.novelty.score_row(x) <= self.threshold

    def is_unknown(self, X: Any) -> np.ndarray:
        """True where no trained class explains the window."""
        return ~(self.distance(X) <= self.threshold)


def load_runtime_gate(path: str | Path) -> RuntimeGate | None:
    """The gate stored in a model file, ready for the live loop (None: the file has none)."""
    from tracksense.classifiers.persistence import ModelFile

    return ModelFile.open(path).runtime_gate()  # type: ignore[no-any-return]


def runtime_of(model: Any) -> Any:
    """The runtime model to classify with: ``model`` itself, its compiled form, or None
    (a kind the runtime does not support: the estimator predicts)."""
    if isinstance(model, RuntimeModel):
        return model
    if not hasattr(model, "_state"):  # not a tracksense estimator (no plain state)
        return None
    return compile_estimator(model)
