"""The inference math of the classifiers, in numpy only (no scikit-learn, pandas, pgmpy).

One implementation, used twice: by the scikit-learn estimators' own predict path
(:mod:`.reference`, :mod:`.bayesnet`, :mod:`.calibration`) and by the compiled runtime
models of the live loop (:mod:`.runtime`), which must not import scikit-learn: its import
alone is ~170 MB of RSS, most of the live loop's 200 MB budget.

- :func:`log_softmax`: log class probabilities from joint log-likelihoods (rows).
- :class:`Forest`: every tree of a gradient boosting, traversed for all trees at once.
- :class:`BayesNetTables`: discretisation and the vectorised posterior of a discrete
  Bayesian network with a ``Terrain`` root (log-CPD sums, missing parents summed out).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from tracksense.errors import ModelError

__all__ = [
    "CLASS_NODE",
    "EPSILON_BOUND",
    "LOG_T_BOUND",
    "BayesNetTables",
    "ClassGaussianNovelty",
    "Forest",
    "JointLogLikelihoodMixin",
    "as_float_rows",
    "boosting_scores",
    "calibrated_log_proba",
    "calibration_bounds_hit",
    "calibration_bounds_note",
    "decision_fallback_hit",
    "discretise",
    "log_softmax",
]

CLASS_NODE = "Terrain"
MAX_CACHED_PATTERNS = 32  # NaN patterns whose marginal precisions the novelty score keeps
# Fields of a boosting tree node the traversal reads (scikit-learn's predictor record).
NODE_FIELDS = (
    "value",
    "feature_idx",
    "num_threshold",
    "missing_go_to_left",
    "left",
    "right",
    "depth",
    "is_leaf",
)


def log_softmax(z: np.ndarray) -> np.ndarray:
    """Row-wise ``z - log(sum(exp(z)))``, shape (n_rows, n_classes), stable for large z.

    A row whose maximum is not finite (every class -inf) is shifted by 0, so it stays
    -inf / NaN as with scipy's ``logsumexp`` rather than raising.
    """
    z = np.asarray(z, dtype=np.float64)
    top = np.max(z, axis=1, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    shifted = z - top
    with np.errstate(divide="ignore"):
        return shifted - np.log(np.sum(np.exp(shifted), axis=1, keepdims=True))


def calibrated_log_proba(logp: np.ndarray, temperature: float, epsilon: float = 0.0) -> np.ndarray:
    """``log((1 - epsilon) softmax(logp / T) + epsilon / K)``: temperature, then a uniform
    share (:class:`~tracksense.classifiers.calibration.TemperatureScaledClassifier`)."""
    lp = log_softmax(np.asarray(logp, dtype=np.float64) / temperature)
    if epsilon <= 0.0:
        return lp
    n_classes = lp.shape[1]
    return np.logaddexp(np.log1p(-epsilon) + lp, np.log(epsilon / n_classes))


class Forest:
    """Every tree of a fitted boosting as flat arrays, traversed for all trees at once.

    scikit-learn's TreePredictor walks one tree per call; a 200-iteration, 5-class model is
    1000 calls per row, which is the live loop's whole latency budget. Here each row walks
    every tree in lock step (one numpy step per tree level), with the same rules: NaN goes
    where ``missing_go_to_left`` says, else ``x <= threshold`` goes left.

    Parameters
    ----------
    nodes : structured ndarray
        The nodes of every tree, concatenated, with child indices global (fields
        :data:`NODE_FIELDS`).
    roots : ndarray of int
        Index of each tree's root in ``nodes``.
    tree_class : ndarray of int
        Class (raw-score column) each tree adds to.
    n_classes : int
        Raw-score columns (1 for a binary boosting).
    depth : int
        Levels of the deepest tree (root = 1).
    """

    _CHUNK = 256  # rows per traversal, bounds the (rows x trees) temporaries

    def __init__(
        self,
        nodes: np.ndarray,
        roots: np.ndarray,
        tree_class: np.ndarray,
        n_classes: int,
        depth: int,
    ) -> None:
        self.feature = nodes["feature_idx"].astype(np.intp)
        self.threshold = nodes["num_threshold"].astype(np.float64)
        self.missing_left = nodes["missing_go_to_left"].astype(bool)
        self.is_leaf = nodes["is_leaf"].astype(bool)
        # a leaf is its own child: a row that reached it stays there for the other levels
        index = np.arange(len(nodes), dtype=np.intp)
        self.left = np.where(self.is_leaf, index, nodes["left"].astype(np.intp))
        self.right = np.where(self.is_leaf, index, nodes["right"].astype(np.intp))
        self.value = nodes["value"].astype(np.float64)
        self.roots = np.asarray(roots, dtype=np.intp)
        self.tree_class = np.asarray(tree_class, dtype=np.intp)
        self.n_classes = int(n_classes)
        self.depth = int(depth)
        # trees of each class, for the per-class sums of the leaf values
        self._class_trees = [np.flatnonzero(self.tree_class == k) for k in range(n_classes)]

    @classmethod
    def from_node_arrays(cls, trees: Sequence[Sequence[np.ndarray]]) -> Forest | None:
        """From the node arrays of each tree of each iteration (local child indices)."""
        flat = [(k, n) for it in trees for k, n in enumerate(it)]
        if not flat:
            return None
        missing = [f for f in NODE_FIELDS if f not in (flat[0][1].dtype.names or ())]
        if missing:
            raise ModelError(f"boosting tree nodes lack field(s): {', '.join(missing)}")
        sizes = np.array([len(n) for _, n in flat])
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        parts = []
        for off, (_, n) in zip(offsets, flat, strict=True):
            n = n.copy()
            inner = n["is_leaf"] == 0
            n["left"][inner] += np.uint32(off)  # child indices become global
            n["right"][inner] += np.uint32(off)
            parts.append(n)
        nodes = np.concatenate(parts)
        depth = int(nodes["depth"].max()) + 1
        return cls(
            nodes, offsets.astype(np.intp), np.array([k for k, _ in flat]), len(trees[0]), depth
        )

    @classmethod
    def from_flat(
        cls, nodes: np.ndarray, tree_sizes: np.ndarray, trees_per_iteration: np.ndarray
    ) -> Forest | None:
        """From the saved layout: all nodes, nodes per tree, trees per iteration."""
        bounds = np.concatenate([[0], np.cumsum(np.asarray(tree_sizes, dtype=np.int64))])
        per_tree = [nodes[a:b] for a, b in itertools.pairwise(bounds)]
        trees, i = [], 0
        for count in np.asarray(trees_per_iteration, dtype=np.int64):
            trees.append(per_tree[i : i + int(count)])
            i += int(count)
        if i != len(per_tree):
            raise ModelError("boosting tree counts do not match the saved nodes")
        return cls.from_node_arrays(trees)

    def raw(self, X: np.ndarray) -> np.ndarray:
        """Sum of the leaf values per class, shape (n_rows, n_classes)."""
        out = np.zeros((X.shape[0], self.n_classes))
        for a in range(0, X.shape[0], self._CHUNK):
            Xc = X[a : a + self._CHUNK]
            rows = np.arange(Xc.shape[0])[:, None]
            node = np.broadcast_to(self.roots, (Xc.shape[0], self.roots.size))
            for _ in range(self.depth - 1):
                x = Xc[rows, self.feature[node]]
                go_left = np.where(np.isnan(x), self.missing_left[node], x <= self.threshold[node])
                node = np.where(go_left, self.left[node], self.right[node])
            vals = self.value[node]
            for k, trees in enumerate(self._class_trees):
                out[a : a + Xc.shape[0], k] = vals[:, trees].sum(axis=1)
        return out


def boosting_scores(
    Xa: np.ndarray, baseline: np.ndarray, forest: Forest | None, n_classes: int
) -> np.ndarray:
    """Raw scores of a gradient boosting (its joint log-likelihood up to a constant).

    Parameters
    ----------
    Xa : ndarray (n_rows, n_features)
        Features in the model's column order.
    baseline : ndarray (1, n_trees_per_iteration)
        Raw score before the first tree.
    forest : Forest or None
        The trees (None: no tree, e.g. one class).
    n_classes : int
        Classes of the model; a binary boosting has one raw column, for the second class.

    Returns
    -------
    ndarray (n_rows, n_classes)
    """
    if n_classes == 1:
        return np.zeros((Xa.shape[0], 1))
    raw = np.zeros((Xa.shape[0], baseline.shape[1])) + baseline
    if forest is not None:
        raw += forest.raw(np.ascontiguousarray(Xa, dtype=np.float64))
    if raw.shape[1] == 1:  # binary: one logit for the second class
        raw = np.hstack([np.zeros_like(raw), raw])
    return raw


def discretise(Xa: np.ndarray, bin_edges: Sequence[np.ndarray]) -> np.ndarray:
    """Bin index per feature (float, NaN kept for missing); ``bin_edges[j]`` of column j."""
    codes = np.full(Xa.shape, np.nan)
    for j, e in enumerate(bin_edges):
        col = Xa[:, j]
        ok = np.isfinite(col)
        codes[ok, j] = np.searchsorted(e[1:-1], col[ok], side="right")
    return codes


@dataclass
class BayesNetTables:
    """A fitted discrete network as plain tables: what its vectorised posterior needs.

    Attributes
    ----------
    node_names : list of str
        Feature nodes, in the column order of the codes.
    parents : dict of str to list of str
        Parents of every node (``CLASS_NODE`` included), pgmpy evidence order.
    cpds : dict of str to ndarray
        CPD of every node, shape (card, *parent cards).
    n_classes : int
        States of ``CLASS_NODE``.
    """

    node_names: list[str]
    parents: dict[str, list[str]]
    cpds: dict[str, np.ndarray]
    n_classes: int

    # Derived once per fitted network (the live loop asks every window).
    @cached_property
    def _col(self) -> dict[str, int]:
        return {name: j for j, name in enumerate(self.node_names)}

    @cached_property
    def _log_terrain_last(self) -> dict[str, np.ndarray]:
        """log CPD of every node with the Terrain axis moved last."""
        out = {}
        for node in self.node_names:
            t_axis = 1 + self.parents[node].index(CLASS_NODE)
            out[node] = np.moveaxis(np.log(self.cpds[node]), t_axis, -1)
        return out

    @cached_property
    def _children(self) -> dict[str, list[str]]:
        return {n: [c for c in self.node_names if n in self.parents[c]] for n in self.node_names}

    def joint_log_proba(self, codes: np.ndarray, mode: str = "auto") -> np.ndarray:
        """log P(Terrain = c, observed codes); ``mode`` "auto" or "vectorized"."""
        jll, exact = self.vectorized(codes)
        if mode == "vectorized":
            return jll
        if mode != "auto":
            # "exact" is pgmpy variable elimination: BayesNetClassifier runs it, not the tables
            raise ValueError(f"inference={mode!r}: the tables compute 'auto' or 'vectorized'")
        if not exact.all():
            jll[~exact] += self.missing_terms(codes[~exact])
        return jll

    def vectorized(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sum of log CPD lookups; also the mask of rows where this is exact."""
        n = codes.shape[0]
        K = self.n_classes
        col = self._col
        jll = np.tile(np.log(self.cpds[CLASS_NODE]), (n, 1))
        exact = np.ones(n, dtype=bool)
        for node in self.node_names:
            x = codes[:, col[node]]
            obs = np.isfinite(x)
            parents = self.parents[node]
            feat_parents = [p for p in parents if p != CLASS_NODE]
            pobs = np.ones(n, dtype=bool)
            for p in feat_parents:
                pobs &= np.isfinite(codes[:, col[p]])
            exact &= ~obs | pobs
            use = obs & pobs
            if not use.any():
                continue
            # Axes: (node, *parents) with Terrain last: index the others per row.
            logp = self._log_terrain_last[node]
            index: list[np.ndarray] = [x[use].astype(int)]
            index += [codes[use, col[p]].astype(int) for p in feat_parents]
            jll[use] += logp[tuple(index)].reshape(-1, K)
        return jll, exact

    def missing_terms(self, codes: np.ndarray) -> np.ndarray:
        """log of the CPD terms :meth:`vectorized` leaves out, summed over missing nodes.

        Per missingness pattern: the observed nodes with a missing parent and the missing
        nodes with an observed descendant ("relevant") form the factors
        prod P(x | parents); the relevant missing nodes are summed out by one einsum per
        pattern (batch axis ``a``, Terrain ``b``). Barren missing nodes sum to 1.
        """
        col, children = self._col, self._children
        order = self.topological_order()
        out = np.zeros((codes.shape[0], self.n_classes))
        obs = np.isfinite(codes)
        patterns, inverse = np.unique(obs, axis=0, return_inverse=True)
        for p_i, pat in enumerate(patterns):
            rows = np.flatnonzero(inverse.ravel() == p_i)
            sub = codes[rows]
            observed = {n for n in self.node_names if pat[col[n]]}
            relevant: set[str] = set()
            for node in reversed(order):  # children before their parents
                if node not in observed and any(
                    c in observed or c in relevant for c in children[node]
                ):
                    relevant.add(node)
            letter = {CLASS_NODE: "b"}
            letter.update(
                {
                    n: chr(ord("c") + i) if i < 24 else chr(ord("A") + i - 24)
                    for i, n in enumerate(sorted(relevant))
                }
            )
            operands: list[np.ndarray] = []
            subs: list[str] = []
            for node in self.node_names:
                family = [node, *self.parents[node]]
                dirty = node in relevant or (
                    node in observed
                    and any(p not in observed and p != CLASS_NODE for p in family[1:])
                )
                if not dirty:
                    continue
                axes_obs = [i for i, v in enumerate(family) if v in observed]
                t = np.moveaxis(self.cpds[node], axes_obs, list(range(len(axes_obs))))
                rest = [v for v in family if v not in observed]
                if axes_obs:
                    t = t[tuple(sub[:, col[family[i]]].astype(int) for i in axes_obs)]
                operands.append(t)
                subs.append(("a" if axes_obs else "") + "".join(letter[v] for v in rest))
            if not operands:
                continue
            operands.append(np.ones((len(rows), self.n_classes)))
            subs.append("ab")
            with np.errstate(divide="ignore"):
                out[rows] = np.log(np.einsum(",".join(subs) + "->ab", *operands, optimize="greedy"))
        return out

    def topological_order(self) -> list[str]:
        """Feature nodes, every parent before its children."""
        order: list[str] = []
        pending = list(self.node_names)
        while pending:
            for n in pending:
                if all(p == CLASS_NODE or p in order for p in self.parents[n]):
                    order.append(n)
                    pending.remove(n)
                    break
            else:
                raise ModelError("Bayesian network has a cycle among its feature nodes")
        return order


class ClassGaussianNovelty:
    """Novelty score of windows: Mahalanobis distance to the nearest class Gaussian.

    Features are standardised (``mean``, ``scale``); class c is a Gaussian with location
    ``locations[c]`` and covariance ``covariances[c]`` (shrinkage estimates). The score is
    ``sqrt(min_c d2_c / p)``, ``d2_c`` the squared Mahalanobis distance over the window's
    ``p`` finite features: a missing feature is marginalised out (the covariance restricted
    to the observed ones), not filled in, and ``d2 / p`` is ~1 in distribution whatever p.

    Parameters
    ----------
    mean, scale : ndarray (d,)
        Standardisation of the raw features.
    locations : ndarray (K, d)
    covariances : ndarray (K, d, d)
    """

    def __init__(
        self,
        mean: np.ndarray,
        scale: np.ndarray,
        locations: np.ndarray,
        covariances: np.ndarray,
    ) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.locations = np.asarray(locations, dtype=np.float64)
        self.covariances = np.asarray(covariances, dtype=np.float64)
        d = self.mean.shape[0]
        if (
            self.scale.shape != (d,)
            or self.locations.ndim != 2
            or self.locations.shape[1] != d
            or self.covariances.shape != (len(self.locations), d, d)
        ):
            raise ValueError("novelty arrays disagree on the number of features or classes")
        # shrinkage + ridge keep every covariance positive definite
        self.precisions = np.linalg.inv(self.covariances)  # (K, d, d)
        # one window (the live loop): per NaN pattern of the raw features, the classes'
        # whitening of its observed ones (see _marginal)
        self._marginals: dict[bytes, tuple[Any, ...]] = {}
        self._y = np.empty(d)  # the window less the mean (no allocation per window)
        self._nan = np.empty(d, dtype=bool)  # its NaN pattern

    def _marginal(self, missing: np.ndarray) -> tuple[Any, ...]:
        """For the NaN pattern ``missing``: (observed index, None when every feature is;
        ``A`` (K p, p); ``b`` (K, p); observed scales; class locations (K, p); p), cached:
        a live run sees a handful of patterns. With ``y = x - mean`` and the standardised
        deviation ``u_k = y_o / scale_o - loc_k``, ``M_k u_k = A_k y_o - b_k``: ``M_k``
        the class's precision marginalised over the missing features (the Schur
        complement), ``A_k = M_k diag(1 / scale_o)`` (the scaling folded in) and
        ``b_k = M_k loc_k``. All classes in one matrix-vector product."""
        key = missing.tobytes()
        hit = self._marginals.get(key)
        if hit is not None:
            return hit
        o, m = np.flatnonzero(~missing), np.flatnonzero(missing)
        if not len(o):
            return (o, None, None, None, None, 0)
        P = self.precisions
        M = P[:, o][:, :, o]
        if len(m):
            P_mo = P[:, m][:, :, o]
            M = M - P_mo.transpose(0, 2, 1) @ np.linalg.solve(P[:, m][:, :, m], P_mo)
        scale, loc = self.scale[o], np.ascontiguousarray(self.locations[:, o])
        A = np.ascontiguousarray((M / scale).reshape(-1, len(o)))
        b = np.einsum("kpq,kq->kp", M, loc)
        hit = (None if not len(m) else o, A, b, scale, loc, len(o))
        if len(self._marginals) >= MAX_CACHED_PATTERNS:
            self._marginals.pop(next(iter(self._marginals)))  # the oldest
        self._marginals[key] = hit
        return hit

    def score_row(self, x: np.ndarray) -> float:
        """Novelty score of one window ``x`` (d,) of raw features; +inf with no finite
        feature. ~10 numpy calls on the pattern's cached arrays: the live loop's path (each
        numpy call costs ~10-20 us on a window after the features' work, cold caches).
        Its buffers are reused: one thread at a time."""
        y = np.subtract(x, self.mean, out=self._y)
        o, A, b, scale, loc, p = self._marginal(np.isnan(y, out=self._nan))
        if p == 0:
            return math.inf
        yo = y if o is None else y.take(o)
        v = (A @ yo).reshape(b.shape)  # M_k u_k, (K, p)
        v -= b
        u = yo / scale - loc  # u_k, (K, p)
        d2 = min(np.vecdot(u, v).tolist())
        return math.sqrt(max(d2, 0.0) / p)

    def score(self, Xa: np.ndarray) -> np.ndarray:
        """Novelty score per row, (n,); +inf for a row with no finite feature."""
        with np.errstate(invalid="ignore", divide="ignore"):
            Z = (np.asarray(Xa, dtype=np.float64) - self.mean) / self.scale
        if len(Z) == 1:  # the live loop: one window
            return np.array([self.score_row(np.asarray(Xa, dtype=np.float64)[0])])
        finite = np.isfinite(Z)
        P = self.precisions
        # deviations with the missing features at 0: D^T P D is then the observed block's
        # quadratic form z_o^T P_oo z_o, for every row in one product
        D = np.where(finite, Z, 0.0)[None, :, :] - np.where(finite, self.locations[:, None, :], 0.0)
        Y = D @ P  # (K, n, d); Y[..., m] = P_mo z_o
        d2 = np.einsum("knd,knd->kn", Y, D)
        patterns, inverse = np.unique(finite, axis=0, return_inverse=True)
        groups = [(o, np.flatnonzero(inverse.ravel() == j)) for j, o in enumerate(patterns)]
        for observed, rows in groups:
            m = np.flatnonzero(~observed)
            if not len(m) or not observed.any():
                continue
            # the marginal precision is the Schur complement P_oo - P_om P_mm^-1 P_mo: only
            # the (small) missing block is inverted
            B = Y[:, rows][:, :, m].transpose(0, 2, 1)  # (K, m, n)
            d2[:, rows] -= np.einsum("kmn,kmn->kn", B, np.linalg.solve(P[:, m][:, :, m], B))
        p_obs = finite.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.sqrt(np.maximum(d2.min(axis=0), 0.0) / p_obs)
        return np.where(p_obs > 0, out, np.inf)


def as_float_rows(X: Any, n_features: int, who: str) -> np.ndarray:
    """``X`` as a C-contiguous (n_rows, n_features) float64 array; a 1-D vector is one row.

    Raises FeatureError (one line) on a wrong width or an infinite value, as the
    estimators' own validation does for tables.
    """
    from tracksense.errors import FeatureError

    Xa = np.ascontiguousarray(X, dtype=np.float64)
    if Xa.ndim == 1:
        Xa = Xa[None, :]
    if Xa.ndim != 2 or Xa.shape[1] != n_features:
        raise FeatureError(
            f"{who}: expected {n_features} feature values per row, got shape {Xa.shape}"
        )
    if np.isinf(Xa).any():
        raise FeatureError(f"{who}: a feature value is infinite")
    return Xa


class JointLogLikelihoodMixin:
    """predict, predict_log_proba and predict_proba from one joint log-likelihood.

    Numpy only: the scikit-learn estimators and the live runtime models share it.

    As scikit-learn's naive Bayes does: a subclass implements ``predict_joint_log_proba``
    (log P(class, x) up to a per-row constant, starting with check_is_fitted) and every
    prediction derives from it.
    """

    classes_: np.ndarray

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        raise NotImplementedError

    def predict_log_proba(self, X: Any) -> np.ndarray:
        return log_softmax(self.predict_joint_log_proba(X))

    def predict_proba(self, X: Any) -> np.ndarray:
        return np.exp(self.predict_log_proba(X))

    def predict(self, X: Any) -> np.ndarray:
        jll = self.predict_joint_log_proba(X)
        return self.classes_[np.argmax(jll, axis=1)]


# The fit's bounds: log T in [-LOG_T_BOUND, LOG_T_BOUND], the uniform share below 0.5.
LOG_T_BOUND = 3.0
EPSILON_BOUND = 0.5


def calibration_bounds_hit(temperature: float, epsilon: float) -> list[str]:
    """Which fitted calibration parameters sit at their bounds: the held-out windows could
    not pin them (too few runs, or a model whose held-out runs look like no class it saw),
    so the calibrated probabilities are near uniform or near the raw ones, not fitted."""
    hit = []
    if abs(abs(np.log(temperature)) - LOG_T_BOUND) < 1e-3:
        hit.append(f"temperature {temperature:.3g} (e^{np.log(temperature):+.0f})")
    if epsilon > EPSILON_BOUND - 1e-3:
        hit.append(f"uniform share {epsilon:.3g}")
    return hit


def decision_fallback_hit(fallback: Any) -> str | None:
    """The decision fallback (the window's own share in the reported posterior) at its
    upper bound 1, or None: the temporal filter then does nothing (its decisions are the
    per-window ones), because on held-out runs filtering only lost."""
    if isinstance(fallback, (int, float)) and fallback > 1.0 - 1e-3:
        return f"decision fallback {fallback:.3g}"
    return None


def calibration_bounds_note(calibrations: list[dict[str, Any] | None]) -> str | None:
    """One line for the fits (``calibration_`` of each) whose parameters sat at a bound,
    or None: such a calibration was not fitted by the data, and may score worse than
    none (a pilot campaign of a few runs); a decision fallback at 1 means the temporal
    filter does nothing."""
    n = len(calibrations)
    hit = [c["at_bound"] for c in calibrations if c and c.get("at_bound")]
    fallback = [
        f for c in calibrations if c and (f := decision_fallback_hit(c.get("decision_fallback")))
    ]
    parts = []
    if hit:
        fits = f"{len(hit)} of {n} fits" if n > 1 else "the fit"
        parts.append(
            f"calibration at its bounds in {fits} ({', '.join(hit[0])}): too few held-out "
            "runs to fit it, the probabilities may be worse than uncalibrated (compare with "
            "--no-calibration; more runs per class fix it)"
        )
    if fallback:
        fits = f"{len(fallback)} of {n} fits" if n > 1 else "the fit"
        parts.append(
            f"{fallback[0]} (at its bound) in {fits}: on held-out runs the temporal filter "
            "only lost, so its decisions are the per-window ones (the filter does nothing)"
        )
    return "; ".join(parts) or None
