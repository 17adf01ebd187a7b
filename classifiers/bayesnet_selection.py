"""Held-out scores of a discrete network's nodes on inner folds grouped by run.

What :class:`~tracksense.classifiers.bayesnet.BayesNetClassifier` chooses from data (which
inputs, how many quantile bins each, the BDeu strength of each node, which tree edges) is
scored here by numpy counts, as pgmpy's Bayesian estimator would fit them, on inner training
rows, and evaluated on runs those rows do not contain.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tracksense.classifiers.kernels import discretise

__all__ = [
    "MIN_GAIN",
    "InnerFolds",
    "bdeu_log_cpd",
    "family_counts",
    "forward_select",
    "held_out_terms",
    "inner_splits",
    "observed_codes",
    "quantile_edges",
    "tempered_nll",
]

MIN_GAIN = 1e-3  # nats per held-out window a new node or edge must save


def quantile_edges(col: np.ndarray, n_bins: int) -> np.ndarray:
    """Edges of ``n_bins`` quantile bins of the finite values of ``col`` (ties merged, as
    sklearn's KBinsDiscretizer does); the outer edges are infinite. A column with fewer than
    two distinct values gets one bin."""
    finite = col[np.isfinite(col)]
    if len(finite) == 0 or finite.min() == finite.max():
        return np.array([-np.inf, np.inf])
    q = np.quantile(finite, np.linspace(0.0, 1.0, n_bins + 1), method="averaged_inverted_cdf")
    e = np.unique(q)
    e[0], e[-1] = -np.inf, np.inf
    return e


def inner_splits(
    y_idx: np.ndarray, groups: np.ndarray | None, folds: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Inner (train, held-out) folds: grouped by run with 3 runs or more, else by window."""
    from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

    z = np.zeros(len(y_idx))
    n_groups = 0 if groups is None else len(np.unique(groups))
    # both splitters refuse more folds than the largest class has windows (a few short
    # runs, e.g. the bundled samples: 2 windows a class): fewer folds then
    most = int(np.bincount(y_idx).max())
    if most < 2:
        return []
    if n_groups >= 3:
        split = StratifiedGroupKFold(min(folds, n_groups, most), shuffle=True, random_state=0)
        return list(split.split(z, y_idx, groups))
    return list(StratifiedKFold(min(folds, most), shuffle=True, random_state=0).split(z, y_idx))


def observed_codes(
    cols: np.ndarray, edges: Sequence[np.ndarray]
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Rows where every column of a family is observed, and their bin codes per column."""
    codes = discretise(cols, edges)
    rows = np.flatnonzero(np.isfinite(codes).all(axis=1))
    return rows, tuple(codes[rows, k].astype(int) for k in range(codes.shape[1]))


def family_counts(
    cols: np.ndarray, y: np.ndarray, edges: Sequence[np.ndarray], K: int
) -> np.ndarray:
    """Counts (child bins, *parent bins, K) of a family over its fully observed rows (what
    pgmpy counts: a row with a missing member is left out)."""
    rows, codes = observed_codes(cols, edges)
    shape = (*(len(e) - 1 for e in edges), K)
    flat = np.ravel_multi_index((*codes, y[rows]), shape)
    return np.bincount(flat, minlength=int(np.prod(shape))).reshape(shape)


def bdeu_log_cpd(counts: np.ndarray, ess: float) -> np.ndarray:
    """log CPD of a node from its counts (child state, *parent states), with pgmpy's BDeu
    pseudo-count ``ess / cells`` in every cell."""
    alpha = ess / counts.size
    return np.log(counts + alpha) - np.log(counts.sum(axis=0) + alpha * counts.shape[0])


def held_out_terms(
    counts: list[np.ndarray],
    cells: list[tuple[np.ndarray, ...]],
    y: list[np.ndarray],
    n: int,
    K: int,
    grid: Sequence[float],
) -> tuple[np.ndarray, float]:
    """(n, K) held-out log CPD terms of one node over the inner folds, and the BDeu
    strength of ``grid`` under which the held-out runs' own values are likeliest.

    ``counts[f]`` are the node's counts on the training rows of inner fold f, ``cells[f]``
    the (child, *parent) codes of its scored rows where the family is observed (index
    arrays into the held-out block) and ``y[f]`` their classes. Windows of one run share
    its conditions, so the counts overstate how sure a new run's CPD can be; the prior
    strength is the one that predicts unseen runs best (empirical Bayes on held-out runs).
    """

    a = np.asarray(grid, dtype=float)[:, None]
    gen = np.zeros(len(grid))
    for c, cell, yy in zip(counts, cells, y, strict=True):
        own = c[(*cell[1:], yy)]  # counts of each held-out window's own cell
        par = c.sum(axis=0)[(*cell[2:], yy)]  # and of its parents' configuration
        alpha = a / c.size
        gen += (np.log(own + alpha) - np.log(par + alpha * c.shape[0])).sum(axis=1)
    ess = grid[int(np.argmax(gen))]
    out = np.zeros((n, K))
    for c, cell in zip(counts, cells, strict=True):
        out[cell[0]] = bdeu_log_cpd(c, ess)[tuple(cell[1:])]
    return out, float(ess)


def tempered_nll(Z: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
    """Mean held-out negative log-likelihood of softmax(Z / t); Z (..., n, K)."""
    z = Z / t
    m = z.max(axis=-1, keepdims=True)
    lse = m[..., 0] + np.log(np.exp(z - m).sum(axis=-1))
    return (lse - z[..., np.arange(len(y)), y]).mean(axis=-1)


def forward_select(
    L: np.ndarray, base: np.ndarray, y: np.ndarray, feature_of: list[int], cap: int
) -> tuple[dict[int, int], np.ndarray, float, float]:
    """Greedy forward selection over candidate terms ``L`` (c, n, K), one per feature.

    Returns feature -> chosen candidate, the summed terms, and the temperature and held-out
    log-loss reached. A candidate joins while it lowers the log-loss by ``MIN_GAIN``, the
    temperature searched around the previous step's (it grows as evidence piles up).
    """
    S, t = base, 1.0
    best = min(float(tempered_nll(S, y, u)) for u in (1.0, 2.0, 4.0))
    owner = np.asarray(feature_of)
    chosen: dict[int, int] = {}
    live = np.ones(len(L), dtype=bool)
    while len(chosen) < cap and live.any():
        idx = np.flatnonzero(live)
        temps = (t / 1.5, t, t * 1.5)
        table = np.stack([tempered_nll(S[None] + L[idx], y, u) for u in temps])  # (3, c)
        k = int(table.min(axis=0).argmin())
        if table[:, k].min() > best - MIN_GAIN:
            break
        best, t = float(table[:, k].min()), temps[int(table[:, k].argmin())]
        chosen[int(owner[idx[k]])] = int(idx[k])
        S = S + L[idx[k]]
        live &= owner != owner[idx[k]]
    if not chosen:  # nothing beats the prior: keep the best candidate alone
        c = int(np.argmin([tempered_nll(base + x, y, 1.0) for x in L]))
        chosen[int(owner[c])] = c
        S = base + L[c]
    return chosen, S, t, best


class InnerFolds:
    """The inner folds grouped by run: each node's held-out log CPD terms on them."""

    def __init__(
        self,
        splits: list[tuple[np.ndarray, np.ndarray]],
        scored: list[np.ndarray],
        y_idx: np.ndarray,
        K: int,
        grid: Sequence[float],
    ) -> None:
        self.splits, self.scored, self.y_idx, self.K, self.grid = splits, scored, y_idx, K, grid
        self.starts = np.cumsum([0] + [len(te) for te in scored])
        self.n = int(self.starts[-1])

    def family(self, Xa: np.ndarray, cols: list[int], bins: list[int]) -> tuple[np.ndarray, float]:
        """Held-out (n, K) terms of the family ``cols`` (child first) at ``bins``."""
        counts, cells, ys = [], [], []
        for f, ((tr, _), te) in enumerate(zip(self.splits, self.scored, strict=True)):
            e = [quantile_edges(Xa[tr, c], b) for c, b in zip(cols, bins, strict=True)]
            counts.append(family_counts(Xa[np.ix_(tr, cols)], self.y_idx[tr], e, self.K))
            rows, codes = observed_codes(Xa[np.ix_(te, cols)], e)
            cells.append((self.starts[f] + rows, *codes))
            ys.append(self.y_idx[te][rows])
        return held_out_terms(counts, cells, ys, self.n, self.K, self.grid)

    def terms(self, Xa: np.ndarray, j: int, choices: list[int]) -> tuple[np.ndarray, list[float]]:
        """(bin choices, n, K) held-out terms of feature j alone, and each one's strength."""
        made = [self.family(Xa, [j], [b]) for b in choices]
        return np.stack([m[0] for m in made]), [m[1] for m in made]
