"""Tree-augmented naive Bayes structure (Friedman, Geiger & Goldszmidt 1997), as pgmpy's
``TreeSearch(...).estimate(estimator_type="tan")`` builds it, with its edge weights
computed at once.

pgmpy weighs each feature pair by the class-weighted mutual information
``sum_c P(c) I(X_u; X_v | C = c)``, the same ``sklearn.metrics.mutual_info_score`` of each
class's rows, but it selects each class's rows of the whole frame once per pair and class:
p^2 / 2 x classes row selections of p columns. On the full feature set (~100 columns) that
is ~35 s a fit whatever the number of windows (8 windows of the bundled samples: 54 s for
a ``train``). Here every pair's contingency table of one class comes from one product of
one-hot codes (``O^T O``), and the tree is pgmpy's: networkx's maximum spanning tree of
the nonzero weights, directed away from the root by breadth-first search, and an edge
from the class to every feature. Ties between exactly equal weights may be broken in
another order than pgmpy's (the weights agree to round-off, not bit for bit).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["conditional_mutual_information", "tan_edges"]

_ZERO = 1e-12  # a weight below this is sklearn's exact 0 (one state on either side)


def conditional_mutual_information(states: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``sum_c P(c) I(X_u; X_v | C = c)`` of every pair of columns [nats], (p, p).

    Parameters
    ----------
    states : ndarray of int, shape (n, p)
        Each column's state per row (any integers; missing as a state of its own).
    y : ndarray, shape (n,)
        The class of each row.
    """
    states = np.asarray(states)
    n, p = states.shape
    codes = np.empty_like(states, dtype=np.int64)
    offsets = np.zeros(p + 1, dtype=np.int64)
    for j in range(p):  # states of column j as 0..k_j-1, placed after the earlier columns'
        _, codes[:, j] = np.unique(states[:, j], return_inverse=True)
        offsets[j + 1] = offsets[j] + codes[:, j].max() + 1 if n else offsets[j]
    K = int(offsets[-1])
    weights = np.zeros((p, p))
    classes, y_idx = np.unique(np.asarray(y), return_inverse=True)
    for c in range(len(classes)):
        rows = codes[y_idx == c] + offsets[:-1]
        m = len(rows)
        one_hot = np.zeros((m, K))
        one_hot[np.arange(m)[:, None], rows] = 1.0
        joint = one_hot.T @ one_hot  # n_ab of every pair of states [count]
        marg = np.diag(joint).copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(
                joint > 0,
                joint / m * (np.log(joint) + np.log(m) - np.log(marg)[:, None] - np.log(marg)),
                0.0,
            )
        mi = np.add.reduceat(np.add.reduceat(terms, offsets[:-1], axis=0), offsets[:-1], axis=1)
        weights += m / n * np.clip(mi, 0.0, None)
    weights = np.triu(weights, k=1)  # symmetric to the bit: one sum per pair
    weights = weights + weights.T
    return np.where(weights < _ZERO, 0.0, weights)


def tan_edges(
    states: np.ndarray,
    y: np.ndarray,
    names: Sequence[str],
    *,
    root: str,
    class_node: str,
) -> list[tuple[str, str]]:
    """The TAN's edges, in pgmpy's order: the maximum spanning tree of
    :func:`conditional_mutual_information` directed away from ``root`` (a feature sharing
    no information with any other is a child of the class only), then ``(class_node,
    feature)`` for every feature."""
    import networkx as nx

    weights = conditional_mutual_information(states, y)
    graph = nx.Graph()
    graph.add_nodes_from(names)
    upper = np.triu_indices(len(names), k=1)
    graph.add_weighted_edges_from(
        (names[a], names[b], weights[a, b]) for a, b in zip(*upper, strict=True) if weights[a, b]
    )
    tree = nx.bfs_tree(nx.maximum_spanning_tree(graph), root)
    return [(str(a), str(b)) for a, b in tree.edges()] + [(class_node, n) for n in names]
