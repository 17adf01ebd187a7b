"""The fitted state of a ``.tsm`` model file, checked when the file is opened.

The member digests only say a member is the one the manifest names: a file whose digests
were recomputed after an edit passes them. What the kernels then compute with must be in
range, or a replay ends in a traceback (T = 0), decides on uniform probabilities
(T = -1e308), loops on a tree whose node is its own child, or warns per window (a gate
scale of 0). Each component's state is checked here, in numpy only (no scikit-learn, no
pgmpy: ``inspect`` runs the same checks and must stay fast), and the first problem is one
line naming the member, the field and the value.

- calibration (``state.json``): T finite in [e^-LOG_T_BOUND, e^LOG_T_BOUND], the uniform
  share in [0, EPSILON_BOUND], the decision floor in [0, MAX_DECISION_FLOOR], the
  decision fallback in [0, 1]; its ``dwell_s`` parameter None or finite > 0;
- boosting trees (``arrays.npz``): counts non-negative and consistent, values finite,
  thresholds not NaN, features in range, every split's children later nodes of its tree,
  each node the child of one split (a tree, no cycle) and depths consistent;
- gate (``gate.npz``, the manifest's ``gate``): arrays finite, scales > 0, covariances
  symmetric positive definite, threshold finite > 0, quantile in (0, 1];
- Bayesian network: CPDs finite probabilities, bin edges ordered;
- physics: its fitted arrays without infinities, ``kappa`` > 0 and ``switching_eps`` in [0, 1);
- the params predictions read (a calibrated model's wrapped kind: ``state.json``'s
  ``inner_params``, not the wrapper's): the physics pair above, a network's ``inference``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from tracksense.classifiers.kernels import CLASS_NODE, EPSILON_BOUND, LOG_T_BOUND, NODE_FIELDS
from tracksense.classifiers.temporal import MAX_DECISION_FLOOR
from tracksense.errors import ModelError

__all__ = [
    "bayesnet_problem",
    "calibration_problem",
    "check_model_state",
    "forest_problem",
    "gate_problem",
    "params_problem",
    "physics_problem",
]

STATE, ARRAYS, GATE = "state.json", "arrays.npz", "gate.npz"
INNER_KINDS = ("gbm", "bayesnet", "physics")  # what a calibration wraps
_T_RANGE = (math.exp(-LOG_T_BOUND) * (1 - 1e-9), math.exp(LOG_T_BOUND) * (1 + 1e-9))


def check_model_state(
    manifest: Mapping[str, Any],
    state: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    gate: tuple[Mapping[str, Any], Mapping[str, np.ndarray]] | None = None,
) -> None:
    """Refuse a model file whose fitted state the kernels cannot run on.

    Raises
    ------
    ModelError
        One line, ``member: field ... not value`` (the caller prefixes the file).
    """
    problem = _kind_problem(manifest, state, arrays)
    if problem is None and gate is not None:
        problem = gate_problem(*gate)
    if problem is not None:
        raise ModelError(problem)


def _kind_problem(
    manifest: Mapping[str, Any], state: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> str | None:
    kind, params = manifest["kind"], manifest.get("params") or {}
    n_features, n_classes = len(manifest["feature_names"]), len(manifest["classes"])
    where = "manifest.json: params"
    if kind == "calibrated":
        problem = calibration_problem(state, params)
        if problem is not None:
            return problem
        inner = state.get("inner_state")
        if not isinstance(inner, Mapping):
            return f"{STATE}: inner_state must be an object"
        problem = _inner_problem(manifest, state)
        if problem is not None:
            return problem
        # the wrapper's params are its own: the wrapped model's are stored beside its state
        kind, params, state = state["inner_kind"], state.get("inner_params"), inner
        where = f"{STATE}: inner_params"
        if not isinstance(params, Mapping):
            return f"{where} must be an object"
    problem = params_problem(kind, params, where)
    if problem is not None:
        return problem
    if kind == "gbm":
        return forest_problem(arrays, n_classes, n_features)
    if kind == "bayesnet":
        return _missing(state, arrays, _BN_STATE, ()) or bayesnet_problem(state, arrays)
    if kind == "physics":
        return _missing(state, arrays, _PHYSICS_STATE, _PHYSICS_ARRAYS) or physics_problem(
            params, arrays, where
        )
    return None


BN_INFERENCE = ("auto", "exact", "vectorized")


def params_problem(kind: str, params: Mapping[str, Any], where: str) -> str | None:
    """The parameters a kind's predictions read (the rest only steer a fit): a Bayesian
    network's ``inference`` mode (the physics bank's ``kappa`` and ``switching_eps``:
    :func:`physics_problem`, with its arrays)."""
    if kind == "bayesnet":
        mode = params.get("inference", "auto")
        if mode not in BN_INFERENCE:
            return f"{where}.inference must be one of {', '.join(BN_INFERENCE)}, not {mode!r}"
    return None


_BN_STATE = ("node_names", "parents", "support")
_PHYSICS_STATE = ("hypotheses", "physics_columns")
_PHYSICS_ARRAYS = ("owner", "log_prior", "emp_coef", "emp_var")


def _missing(
    state: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    keys: tuple[str, ...],
    names: tuple[str, ...],
) -> str | None:
    """The first entry a kind's state needs that the file lacks (the state of another
    kind, under an edited ``kind``)."""
    for key in keys:
        if key not in state:
            return f"{STATE}: {key} is missing (not the state of this kind of model)"
    for name in names:
        if name not in arrays:
            return f"{ARRAYS}: {name} is missing (not the arrays of this kind of model)"
    return None


def _inner_problem(manifest: Mapping[str, Any], state: Mapping[str, Any]) -> str | None:
    """The wrapped model's kind and classes: what the manifest says the file answers."""
    kind = state.get("inner_kind")
    if kind not in INNER_KINDS:
        return f"{STATE}: inner_kind {kind!r} is not one of {', '.join(INNER_KINDS)}"
    inner = [str(c) for c in state.get("inner_classes") or ()]
    if inner != [str(c) for c in manifest["classes"]]:
        return (
            f"{STATE}: inner_classes {inner} are not manifest.json's classes "
            f"{[str(c) for c in manifest['classes']]}"
        )
    return None


def _number_problem(
    where: str, value: Any, lo: float, hi: float, open_lo: bool = False, open_hi: bool = False
) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{where} must be a number, not {value!r}"
    ok = (
        math.isfinite(value)
        and (value > lo if open_lo else value >= lo)
        and (value < hi if open_hi else value <= hi)
    )
    if ok:
        return ""
    return (
        f"{where} must be finite and in {'(' if open_lo else '['}{lo:.6g}, {hi:.6g}"
        f"{')' if open_hi else ']'}, not {value!r}"
    )


def calibration_problem(state: Mapping[str, Any], params: Mapping[str, Any]) -> str | None:
    """A temperature-scaled model's stored T, uniform share, decision floor and fallback
    (files from before a share, floor or fallback lack it: 0) and its ``dwell_s``."""
    if "temperature" not in state:
        return f"{STATE}: temperature is missing"
    checks = (
        ("temperature", state["temperature"], *_T_RANGE),
        ("epsilon", state.get("epsilon", 0.0), 0.0, EPSILON_BOUND),
        ("decision_floor", state.get("decision_floor", 0.0), 0.0, MAX_DECISION_FLOOR),
        ("decision_fallback", state.get("decision_fallback", 0.0), 0.0, 1.0),
    )
    for name, value, lo, hi in checks:
        problem = _number_problem(f"{STATE}: {name}", value, lo, hi)
        if problem:
            return problem
    dwell = params.get("dwell_s")
    if dwell is not None:
        return _number_problem("manifest.json: params.dwell_s", dwell, 0.0, math.inf, True) or None
    return None


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _count_array(arrays: Mapping[str, np.ndarray], name: str) -> tuple[np.ndarray | None, str]:
    a = arrays.get(name)
    if a is None:
        return None, f"{ARRAYS}: {name} is missing"
    if a.ndim != 1 or a.dtype.kind not in "iu":
        return None, f"{ARRAYS}: {name} must be a 1-D array of integers, not {a.dtype} {a.shape}"
    if (a < 0).any():
        i = _first_bad(a < 0)
        return None, f"{ARRAYS}: {name}[{i}] = {a[i]} is negative"
    return a.astype(np.int64), ""


def forest_problem(arrays: Mapping[str, np.ndarray], n_classes: int, n_features: int) -> str | None:
    """The boosting's baseline, tree counts and nodes (see the module docstring)."""
    sizes, problem = _count_array(arrays, "tree_sizes")
    if sizes is None:
        return problem
    per_iter, problem = _count_array(arrays, "trees_per_iteration")
    if per_iter is None:
        return problem
    k = 1 if n_classes == 2 else n_classes  # raw-score columns: one logit for two classes
    base = arrays.get("baseline")
    if base is None or base.dtype.kind != "f" or base.shape != (1, k):
        got = "missing" if base is None else f"{base.dtype} {base.shape}"
        return f"{ARRAYS}: baseline must be float (1, {k}) for {n_classes} classes, not {got}"
    if not np.isfinite(base).all():
        i = _first_bad(~np.isfinite(base[0]))
        return f"{ARRAYS}: baseline[0, {i}] is {float(base[0, i])!r}, not finite"
    if per_iter.sum() != len(sizes):
        return (
            f"{ARRAYS}: trees_per_iteration sum to {per_iter.sum()}, tree_sizes lists {len(sizes)}"
        )
    if (per_iter != k).any():
        i = _first_bad(per_iter != k)
        return f"{ARRAYS}: trees_per_iteration[{i}] = {per_iter[i]}, not {k} (one tree a column)"
    if not len(sizes):
        return None
    nodes = arrays.get("nodes")
    names = () if nodes is None else (nodes.dtype.names or ())
    missing = [f for f in NODE_FIELDS if f not in names]
    if nodes is None or nodes.ndim != 1 or missing:
        return f"{ARRAYS}: nodes lack field(s) {', '.join(missing) or '(not a 1-D record array)'}"
    if (sizes == 0).any():
        return f"{ARRAYS}: tree_sizes[{_first_bad(sizes == 0)}] = 0 (a tree has a root)"
    if sizes.sum() != len(nodes):
        return f"{ARRAYS}: tree_sizes sum to {sizes.sum()}, nodes holds {len(nodes)}"
    return _nodes_problem(nodes, sizes, n_features)


def _nodes_problem(nodes: np.ndarray, sizes: np.ndarray, n_features: int) -> str | None:
    n = len(nodes)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    tree = np.repeat(np.arange(len(sizes)), sizes)
    local = np.arange(n) - starts[tree]
    value = nodes["value"].astype(np.float64)
    if not np.isfinite(value).all():
        i = _first_bad(~np.isfinite(value))
        return f"{ARRAYS}: nodes[{i}].value is {float(value[i])!r} (tree {tree[i]}), not finite"
    inner = nodes["is_leaf"] == 0
    if (
        "is_categorical" in (nodes.dtype.names or ())
        and (nodes["is_categorical"][inner] != 0).any()
    ):
        i = _first_bad(inner & (nodes["is_categorical"] != 0))
        return f"{ARRAYS}: nodes[{i}] is a categorical split (tracksense models have none)"
    idx = np.flatnonzero(inner)
    if np.isnan(nodes["num_threshold"][idx].astype(np.float64)).any():
        i = idx[_first_bad(np.isnan(nodes["num_threshold"][idx].astype(np.float64)))]
        return f"{ARRAYS}: nodes[{i}].num_threshold is NaN (tree {tree[i]})"
    feature = nodes["feature_idx"][idx].astype(np.int64)
    bad = (feature < 0) | (feature >= n_features)
    if bad.any():
        i = idx[_first_bad(bad)]
        return (
            f"{ARRAYS}: nodes[{i}].feature_idx = {nodes['feature_idx'][i]} "
            f"(tree {tree[i]}), not in [0, {n_features})"
        )
    children = []
    for side in ("left", "right"):
        child = nodes[side][idx].astype(np.int64)  # local to the tree
        bad = (child <= local[idx]) | (child >= sizes[tree[idx]])
        if bad.any():
            i = idx[_first_bad(bad)]
            return (
                f"{ARRAYS}: nodes[{i}].{side} = {nodes[side][i]} (tree {tree[i]}, node "
                f"{local[i]} of {sizes[tree[i]]}) must be a later node of its tree"
            )
        children.append(child + starts[tree[idx]])
    parents = np.bincount(np.concatenate(children), minlength=n)
    should = np.ones(n, dtype=np.int64)
    should[starts] = 0  # the roots
    if (parents != should).any():
        i = _first_bad(parents != should)
        return (
            f"{ARRAYS}: nodes[{i}] (tree {tree[i]}) is the child of {parents[i]} splits, "
            f"not {should[i]} (not a tree)"
        )
    # the walk's number of levels is the largest depth: every root at 0, every child one
    # below its (single) parent, so a depth no split gives cannot stretch the walk
    depth = nodes["depth"].astype(np.int64)
    if (depth[starts] != 0).any():
        i = int(starts[_first_bad(depth[starts] != 0)])
        return f"{ARRAYS}: nodes[{i}].depth = {depth[i]} (root of tree {tree[i]}), not 0"
    for child in children:
        bad = depth[child] != depth[idx] + 1
        if bad.any():
            i = int(child[_first_bad(bad)])
            return f"{ARRAYS}: nodes[{i}].depth = {depth[i]} (tree {tree[i]}), not its parent's + 1"
    return None


def gate_problem(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> str | None:
    """The out-of-distribution gate's entry and arrays (see the module docstring)."""
    for name, value, lo, hi, open_lo in (
        ("threshold", meta.get("threshold"), 0.0, math.inf, True),
        ("quantile", meta.get("quantile"), 0.0, 1.0, True),
    ):
        problem = _number_problem(f"manifest.json: gate.{name}", value, lo, hi, open_lo)
        if problem:
            return problem
    for name, a in arrays.items():
        if a.dtype.kind != "f":
            return f"{GATE}: {name} must be floats, not {a.dtype}"
        if not np.isfinite(a).all():
            flat = a.ravel()
            i = _first_bad(~np.isfinite(flat))
            at = tuple(int(j) for j in np.unravel_index(i, a.shape))
            return f"{GATE}: {name}{list(at)} is {float(flat[i])!r}, not finite"
    mean, scale = arrays["mean"], arrays["scale"]
    locs, covs = arrays["locations"], arrays["covariances"]
    d = len(meta.get("features") or ())
    if mean.shape != (d,) or scale.shape != (d,) or locs.ndim != 2 or locs.shape[1:] != (d,):
        return (
            f"{GATE}: mean, scale, locations of shapes {mean.shape}, {scale.shape}, "
            f"{locs.shape} for {d} features"
        )
    if covs.shape != (len(locs), d, d):
        return f"{GATE}: covariances of shape {covs.shape}, not {(len(locs), d, d)}"
    if (scale <= 0).any():
        i = _first_bad(scale <= 0)
        return f"{GATE}: scale[{i}] = {float(scale[i])!r}, must be > 0"
    for c, cov in enumerate(covs):
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * float(np.abs(cov).max())):
            return f"{GATE}: covariances[{c}] is not symmetric"
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            return f"{GATE}: covariances[{c}] is not positive definite"
    return None


def bayesnet_problem(state: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> str | None:
    """CPDs finite probabilities (each column summing to 1), bin edges ordered; a CPD
    and bin edges for every node, parents among the nodes."""
    nodes = [str(n) for n in state["node_names"]]
    parents = state["parents"]
    if not isinstance(parents, Mapping):
        return f"{STATE}: parents must be an object"
    for node in [CLASS_NODE, *nodes]:
        if f"cpd::{node}" not in arrays:
            return f"{ARRAYS}: cpd::{node} is missing"
        unknown = [str(p) for p in parents.get(node, ()) if str(p) not in (CLASS_NODE, *nodes)]
        if unknown:
            return f"{STATE}: parents of {node!r} name unknown node(s) {', '.join(unknown)}"
    for j in range(len(nodes)):
        if f"edges::{j}" not in arrays:
            return f"{ARRAYS}: edges::{j} is missing"
    for name, a in arrays.items():
        if name.startswith("cpd::"):
            if a.dtype.kind != "f" or not a.ndim:
                return f"{ARRAYS}: {name} must be a float table, not {a.dtype} {a.shape}"
            if not (np.isfinite(a).all() and (a >= 0).all() and (a <= 1).all()):
                return f"{ARRAYS}: {name} holds values that are not probabilities"
            if not np.allclose(a.sum(axis=0), 1.0, atol=1e-6):
                return f"{ARRAYS}: {name}'s columns do not sum to 1"
        elif name.startswith("edges::") and (
            a.dtype.kind != "f" or a.ndim != 1 or np.isnan(a).any() or (np.diff(a) < 0).any()
        ):
            return f"{ARRAYS}: {name} must be ordered bin edges, not {a.tolist()[:6]}"
    return None


def physics_problem(
    params: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    where: str = "manifest.json: params",
) -> str | None:
    """The physics bank's fitted arrays without infinities (NaN: an empirical term never
    fitted; ``log_prior`` without NaN, -inf a hypothesis never seen), ``kappa`` > 0 and
    ``switching_eps`` in [0, 1) (``where``: the params' member, the wrapper's state for a
    calibrated bank)."""
    for name, value, lo, hi, open_lo, open_hi in (
        ("kappa", params.get("kappa", 2.0), 0.0, math.inf, True, False),
        ("switching_eps", params.get("switching_eps", 0.02), 0.0, 1.0, False, True),
    ):
        problem = _number_problem(f"{where}.{name}", value, lo, hi, open_lo, open_hi)
        if problem:
            return problem
    for name in ("emp_coef", "emp_var", "resid_corr", "log_prior"):
        a = arrays.get(name)
        if a is None or a.dtype.kind != "f":
            continue
        # NaN in the empirical terms is a coefficient never fitted (the physics alone)
        bad = np.isnan(a) | (a == np.inf) if name == "log_prior" else np.isinf(a)
        if bad.any():
            return (
                f"{ARRAYS}: {name} holds {float(a.ravel()[_first_bad(bad.ravel())])!r}, not finite"
            )
    return None
