"""Discrete Bayesian-network terrain classifier (Galati & Reina 2019), on pgmpy.

Structure: ``Terrain -> every feature node`` (naive Bayes), plus a tree among the features
(TAN, pgmpy ``TreeSearch``) or extra edges found by hill climbing (pgmpy
``HillClimbSearch`` with the naive edges required and no edge into ``Terrain``).
Continuous features are discretised into quantile bins fitted in :meth:`fit` only, so in
cross-validation on training folds only. CPDs come from pgmpy's Bayesian estimator with a
BDeu prior (or maximum likelihood).

What it learns must hold on runs it has not seen. Windows of one run share its payload,
moisture and track tension, so a window-level score rewards what names a run: fine bins, an
input that separates the training runs, a weak prior, a tree edge fitted on a tenth of the
counts. With ``selection="grouped"`` (the default) these are chosen on inner folds grouped
by run, inside the training data (:mod:`~tracksense.classifiers.bayesnet_selection`): the
inputs and the bins of each by forward selection on the naive network's held-out log-loss,
the BDeu strength of each node by the held-out likelihood of its own values, and a TAN
tree's edges kept only where they lower that log-loss.

A NaN feature is missing evidence. Exact inference runs through pgmpy's
``VariableElimination`` with the missing nodes left out of the evidence. The vectorised
path sums log CPD lookups; it is exact whenever every observed node has all its parents
observed (missing nodes are then barren and sum out), which always holds for naive Bayes.
Rows where it does not hold get the left-out CPD terms with the relevant missing nodes
summed out by numpy einsum (one contraction per missingness pattern); the tests check it
against VariableElimination.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers.bayesnet_selection import (
    MIN_GAIN,
    InnerFolds,
    forward_select,
    inner_splits,
    quantile_edges,
    tempered_nll,
)
from tracksense.classifiers.kernels import CLASS_NODE, BayesNetTables, discretise
from tracksense.classifiers.reference import (
    FeatureTableMixin,
    JointLogLikelihoodMixin,
)
from tracksense.errors import ModelError

__all__ = ["CLASS_NODE", "BayesNetClassifier"]

STRUCTURES = ("naive", "tan", "hill_climb")
GROUP_COLUMN = "recording"
# Bin counts tried per feature (those up to ``n_bins``) by the grouped selection.
BIN_CHOICES = (2, 3, 4, 6, 8, 12, 16)
_SHORTLIST = 60  # features entering the forward search, ranked by their own held-out score
_BIN_SHORTLIST = len(BIN_CHOICES)  # and the bin counts of each (all: 3 lost 1-2 points)
# BDeu strengths tried per node ("auto"): from the counts of a handful of windows to a prior
# that outweighs a short run.
ESS_CHOICES = (1.0, 5.0, 25.0, 125.0, 625.0)
# Feature names usable as BIF/XMLBIF node names as they are.
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _pgmpy() -> Any:
    """Import pgmpy lazily (about 3 s), silencing its own deprecation notices."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import pgmpy.inference
        import pgmpy.models
        import pgmpy.parameter_estimator
        import pgmpy.readwrite
    return pgmpy


def _state(b: int) -> str:
    return f"b{b}"


def _groups_of(X: Any) -> np.ndarray | None:
    """Each window's recording, when the table says (what the inner folds are grouped by)."""
    from tracksense.classifiers.reference import is_table

    if is_table(X) and GROUP_COLUMN in X.columns:
        return X[GROUP_COLUMN].to_numpy()
    return None


class _Inner(NamedTuple):
    """What the node selection leaves for the edge pruning, during one ``fit``."""

    folds: InnerFolds
    y_te: np.ndarray  # classes of the scored held-out windows
    S: np.ndarray  # log prior + naive terms of the chosen nodes
    t: float  # temperature at which the log-loss was last minimised
    best: float  # that log-loss
    node_terms: list[np.ndarray]  # each chosen node's naive term, in node order


class BayesNetClassifier(
    FeatureTableMixin, JointLogLikelihoodMixin, ClassifierMixin, BaseEstimator
):
    """Bayesian network with a ``Terrain`` root over discretised features.

    Parameters
    ----------
    features : {"paper", "full"} or list of str, default "paper"
        Feature columns; "paper" is (equivalent_track, current_mean, acc_h1_db,
        current_psd_db).
    structure : {"naive", "tan", "hill_climb"}
        Network structure among the feature nodes.
    n_bins : int
        Quantile bins per feature (fewer when a feature has few distinct values); with
        ``selection="grouped"`` the most bins, each feature's count chosen from
        :data:`BIN_CHOICES` up to it.
    estimator : {"bayes", "mle"}
        CPD estimation: pgmpy Bayesian estimator (BDeu prior) or maximum likelihood.
    equivalent_sample_size : float or "auto"
        BDeu prior strength; "auto" chooses it per node from :data:`ESS_CHOICES` on the
        inner folds (with ``selection="grouped"``; 5 otherwise, and for ``Terrain``).
    max_indegree : int
        Maximum number of parents per node in hill climbing (Terrain included).
    scoring_method : str
        pgmpy structure score for hill climbing.
    inference : {"auto", "exact", "vectorized"}
        "auto": vectorised log-CPD sums, with missing parents summed out by einsum;
        "exact": pgmpy VariableElimination; "vectorized": log-CPD sums only (exact for
        naive Bayes, approximate otherwise: families with a missing parent are dropped).
    max_features : int or None
        At most this many inputs become nodes (None: no cap), chosen in ``fit`` (so on
        training folds only). Many correlated features make a naive or tree-augmented
        network overconfident.
    selection : {"grouped", "mi"}
        "grouped": inputs, bins and strengths chosen on inner folds grouped by the table's
        ``recording`` (by window without one, or with fewer than 3 runs: a split of 2 runs
        holds out a class), TAN edges pruned on them; "mi": the
        ``max_features`` inputs of highest mutual information with the terrain on windows,
        all at ``n_bins``, the whole TAN tree (the behaviour before).
    inner_folds : int
        Folds of that inner split (at most the number of runs).

    Attributes
    ----------
    support_ : ndarray of bool (n_features_in_,)
        Inputs that are nodes of the network.
    equivalent_sample_sizes_ : dict of str to float
        BDeu strength of each node's CPD (``Terrain`` included), as fitted.
    """

    def __init__(
        self,
        features: str | Sequence[str] = "paper",
        *,
        structure: Literal["naive", "tan", "hill_climb"] = "naive",
        n_bins: int = 5,
        estimator: Literal["bayes", "mle"] = "bayes",
        equivalent_sample_size: float | Literal["auto"] = "auto",
        max_indegree: int = 2,
        scoring_method: str = "bic-d",
        inference: Literal["auto", "exact", "vectorized"] = "auto",
        max_features: int | None = None,
        selection: Literal["grouped", "mi"] = "grouped",
        inner_folds: int = 4,
    ) -> None:
        self.features = features
        self.structure = structure
        self.n_bins = n_bins
        self.estimator = estimator
        self.equivalent_sample_size = equivalent_sample_size
        self.max_indegree = max_indegree
        self.scoring_method = scoring_method
        self.inference = inference
        self.max_features = max_features
        self.selection = selection
        self.inner_folds = inner_folds

    # -- fitting ---------------------------------------------------------------------
    def fit(self, X: Any, y: Any = None) -> BayesNetClassifier:
        """Discretise, learn the structure and the CPDs from a labelled table."""
        import pandas as pd

        if self.structure not in STRUCTURES:
            raise ValueError(f"structure={self.structure!r}: use one of {', '.join(STRUCTURES)}")
        if self.n_bins < 2:
            raise ValueError(f"n_bins={self.n_bins}: need at least 2")
        Xa, y_idx = self._fit_matrix(X, y)
        self._inner = None
        if self.selection == "grouped":
            self.support_, bins, node_ess = self._select_grouped(Xa, y_idx, _groups_of(X))
        elif self.selection == "mi":
            self.support_ = self._select(Xa, y_idx)
            bins = np.full(int(self.support_.sum()), self.n_bins)
            node_ess = np.full(len(bins), self._class_ess())
        else:
            raise ValueError(f"selection={self.selection!r}: use 'grouped' or 'mi'")
        Xa = Xa[:, self.support_]
        names = [n for n, keep in zip(self.feature_names(), self.support_, strict=True) if keep]
        self.node_names_ = [
            n if _IDENT.fullmatch(n) and n != CLASS_NODE else f"f{j}" for j, n in enumerate(names)
        ]
        edges = [quantile_edges(Xa[:, j], int(b)) for j, b in enumerate(bins)]
        self.bin_edges_ = edges
        codes = self._discretise(Xa)
        K = len(self.classes_)
        data = pd.DataFrame(codes, columns=self.node_names_)
        data[CLASS_NODE] = y_idx
        ess = {CLASS_NODE: self._class_ess()}
        ess.update(zip(self.node_names_, (float(a) for a in node_ess), strict=True))
        dag_edges = self._learn_structure(data)
        if self.structure == "tan" and self._inner is not None:
            dag_edges = self._prune_edges(dag_edges, Xa, [int(b) for b in bins], ess)
        self._inner = None  # the inner folds' terms are not part of the model
        pg = _pgmpy()
        net = pg.models.DiscreteBayesianNetwork(dag_edges)
        net.add_nodes_from([CLASS_NODE, *self.node_names_])
        states = {CLASS_NODE: list(range(K))}
        states.update(
            {n: list(range(len(e) - 1)) for n, e in zip(self.node_names_, edges, strict=True)}
        )
        if self.estimator == "bayes":
            est = pg.parameter_estimator.DiscreteBayesianEstimator(
                state_names=states,
                prior_type="BDeu",
                equivalent_sample_size=ess,
            )
        elif self.estimator == "mle":
            est = pg.parameter_estimator.DiscreteMLE(state_names=states)
        else:
            raise ValueError(f"estimator={self.estimator!r}: use 'bayes' or 'mle'")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            net.fit(data.astype(float), estimator=est)
        # Keep CPDs as plain arrays: parents (pgmpy evidence order) and a table of shape
        # (card, *parent cards).
        self.parents_: dict[str, list[str]] = {}
        self.cpds_: dict[str, np.ndarray] = {}
        for node in [CLASS_NODE, *self.node_names_]:
            cpd = net.get_cpds(node)
            cards = [int(c) for c in cpd.cardinality]
            values = np.asarray(cpd.get_values(), dtype=float).reshape(cards)
            # MLE leaves unseen parent configurations at NaN/0: make them uniform.
            flat = values.reshape(cards[0], -1)
            bad = ~np.isfinite(flat).all(axis=0) | (flat.sum(axis=0) <= 0)
            flat[:, bad] = 1.0 / cards[0]
            self.parents_[node] = [str(v) for v in cpd.variables[1:]]
            self.cpds_[node] = flat.reshape(cards)
        self.edges_ = [(str(a), str(b)) for a, b in dag_edges]
        self.equivalent_sample_sizes_ = {str(k): float(v) for k, v in ess.items()}
        self._network_cache = None
        return self

    def _discretise(self, Xa: np.ndarray) -> np.ndarray:
        """Bin index per feature (float, NaN kept for missing)."""
        return discretise(Xa, self.bin_edges_)

    def _learn_structure(self, data: Any) -> list[tuple[str, str]]:
        naive = [(CLASS_NODE, n) for n in self.node_names_]
        if self.structure == "naive" or len(self.node_names_) < 2:
            return naive
        # Structure search sees "missing" as one more state (mutual information and
        # BIC need complete data); the CPDs are then fitted with NaN as missing.
        filled = data.copy()
        for n, e in zip(self.node_names_, self.bin_edges_, strict=True):
            filled[n] = filled[n].fillna(len(e) - 1).astype(int)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            if self.structure == "tan":  # pgmpy's TreeSearch tree, its weights at once
                from tracksense.classifiers.tan import tan_edges

                names = list(self.node_names_)
                return tan_edges(
                    filled[names].to_numpy(), filled[CLASS_NODE].to_numpy(), names,
                    root=names[0], class_node=CLASS_NODE,
                )  # fmt: skip
            else:
                from pgmpy.causal_discovery import ExpertKnowledge, HillClimbSearch

                expert = ExpertKnowledge(
                    required_edges=naive,
                    forbidden_edges=[(n, CLASS_NODE) for n in self.node_names_],
                )
                dag = (
                    HillClimbSearch(
                        scoring_method=self.scoring_method,
                        expert_knowledge=expert,
                        max_indegree=max(self.max_indegree, 1) + 1,
                        return_type="dag",
                        show_progress=False,
                    )
                    .fit(filled)
                    .causal_graph_
                )
        return [(str(a), str(b)) for a, b in dag.edges()]

    def _prune_edges(
        self,
        dag_edges: list[tuple[str, str]],
        Xa: np.ndarray,
        bins: list[int],
        ess: dict[str, float],
    ) -> list[tuple[str, str]]:
        """The tree's feature-to-feature edges that lower the held-out log-loss of the inner
        folds grouped by run (greedily, best first); the others are dropped. ``bins`` are
        the bin counts chosen per node (those of its naive terms: the edges on the whole
        table may have merged ties); ``ess`` (the BDeu strength of each node) is updated
        for the children kept.

        A child conditioned on a parent feature has a CPD cell per (child bin, parent bin,
        terrain): a tenth of the counts a naive cell has, so it learns how the features of
        the training runs co-vary, which new runs need not share. An edge stays only where
        runs the inner model did not see confirm it.
        """
        inner = self._inner
        col = {n: j for j, n in enumerate(self.node_names_)}
        tree = [(a, b) for a, b in dag_edges if a != CLASS_NODE]
        kept = [(a, b) for a, b in dag_edges if a == CLASS_NODE]
        changes, strengths = [], []
        for par, child in tree:
            i, p = col[child], col[par]
            term, a = inner.folds.family(Xa, [i, p], [bins[i], bins[p]])
            # a window with the parent missing keeps its naive term
            change = np.where(term != 0, term - inner.node_terms[i], 0.0)
            changes.append(change)
            strengths.append(a)
        S, t, best = inner.S.astype(float), inner.t, inner.best
        live = list(range(len(tree)))
        while live:
            temps = (t / 1.5, t, t * 1.5)
            table = np.array(
                [[tempered_nll(S + changes[k], inner.y_te, u) for u in temps] for k in live]
            )
            k = int(table.min(axis=1).argmin())
            if table[k].min() > best - MIN_GAIN:
                break
            best, t = float(table[k].min()), temps[int(table[k].argmin())]
            edge = live.pop(k)
            S = S + changes[edge]
            kept.append(tree[edge])
            ess[tree[edge][1]] = strengths[edge]
        return kept

    @staticmethod
    def _solo(
        fold: InnerFolds,
        base: np.ndarray,
        y: np.ndarray,
        Xa: np.ndarray,
        j: int,
        choices: list[int],
    ) -> np.ndarray:
        """Held-out log-loss of feature j alone at each bin choice, best temperature."""
        Z = base + fold.terms(Xa, j, choices)[0]
        return np.min([tempered_nll(Z, y, u) for u in (1.0, 2.0, 4.0)], axis=0)

    def _ess_grid(self) -> tuple[float, ...]:
        """BDeu strengths the inner folds choose from (one when it is given)."""
        if self.equivalent_sample_size == "auto":
            return ESS_CHOICES
        return (float(self.equivalent_sample_size),)

    def _class_ess(self) -> float:
        return 5.0 if self.equivalent_sample_size == "auto" else float(self.equivalent_sample_size)

    # -- pgmpy network (rebuilt from the arrays, also after loading) ------------------
    def network(self) -> Any:
        """The fitted network as a pgmpy DiscreteBayesianNetwork (string state names)."""
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        if getattr(self, "_network_cache", None) is not None:
            return self._network_cache
        pg = _pgmpy()
        from pgmpy.factors.discrete import TabularCPD

        net = pg.models.DiscreteBayesianNetwork(self.edges_)
        net.add_nodes_from([CLASS_NODE, *self.node_names_])
        names = {CLASS_NODE: [str(c) for c in self.classes_]}
        for n in self.node_names_:
            names[n] = [_state(b) for b in range(self.cpds_[n].shape[0])]
        for node, values in self.cpds_.items():
            parents = self.parents_[node]
            card = values.shape[0]
            cpd = TabularCPD(
                node,
                card,
                values.reshape(card, -1),
                evidence=parents or None,
                evidence_card=[self.cpds_[p].shape[0] for p in parents] or None,
                state_names={v: names[v] for v in [node, *parents]},
            )
            net.add_cpds(cpd)
        net.check_model()
        self._network_cache = net
        return net

    # -- inference -------------------------------------------------------------------
    def _tables(self) -> BayesNetTables:
        """The fitted network as plain tables (the numpy kernel the live runtime shares)."""
        return BayesNetTables(self.node_names_, self.parents_, self.cpds_, len(self.classes_))

    def _exact(self, codes: np.ndarray) -> np.ndarray:
        """Log posterior by pgmpy VariableElimination, one query per evidence pattern."""
        pg = _pgmpy()
        ve = pg.inference.VariableElimination(self.network())
        out = np.empty((codes.shape[0], len(self.classes_)))
        cache: dict[tuple[float, ...], np.ndarray] = {}
        for i, row in enumerate(codes):
            key = tuple(np.where(np.isfinite(row), row, -1.0))
            if key not in cache:
                evidence = {
                    n: _state(int(v))
                    for n, v in zip(self.node_names_, row, strict=True)
                    if np.isfinite(v)
                }
                q = ve.query([CLASS_NODE], evidence=evidence, show_progress=False)
                order = [q.state_names[CLASS_NODE].index(str(c)) for c in self.classes_]
                with np.errstate(divide="ignore"):
                    cache[key] = np.log(np.asarray(q.values, dtype=float)[order])
            out[i] = cache[key]
        return out

    def _select_grouped(
        self, Xa: np.ndarray, y_idx: np.ndarray, groups: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inputs kept as nodes, the bins and the BDeu strength of each: forward selection
        of (feature, bins) by the naive network's log-loss on inner folds grouped by run.

        Everything is fitted on the inner training rows (bin edges included) and scored on
        runs they do not contain, so a feature or a bin count that only separates windows
        of runs already seen gains nothing. The log-loss is taken at the best temperature,
        as the calibration will: a node is kept when it adds evidence, not confidence (one
        redundant with the chosen ones makes the product of likelihoods overconfident).
        """
        d = Xa.shape[1]
        K = len(self.classes_)
        cap = d if self.max_features is None else self.max_features
        if cap < 1:
            raise ValueError(f"max_features={self.max_features}: need at least 1")
        splits = inner_splits(y_idx, groups, self.inner_folds)
        # held-out windows of classes their inner training rows hold are scored
        scored = [te[np.isin(y_idx[te], y_idx[tr])] for tr, te in splits]
        self._inner = None
        ess = self._class_ess()
        if not splits or not sum(len(te) for te in scored):
            return np.ones(d, dtype=bool), np.full(d, self.n_bins), np.full(d, ess)
        choices = [b for b in BIN_CHOICES if b < self.n_bins] + [self.n_bins]
        y_te = np.concatenate([y_idx[te] for te in scored])
        base = np.concatenate(
            [
                np.tile(np.log(np.bincount(y_idx[tr], minlength=K) + ess / K), (len(te), 1))
                for (tr, _), te in zip(splits, scored, strict=True)
            ]
        )
        fold = InnerFolds(splits, scored, y_idx, K, self._ess_grid())
        # (features, bin choices): each feature alone, at its best temperature
        solo = np.array([self._solo(fold, base, y_te, Xa, j, choices) for j in range(d)])
        cand, parts, cand_ess = [], [], []
        for j in np.argsort(solo.min(axis=1), kind="stable")[: min(_SHORTLIST, d)]:
            out, strength = fold.terms(Xa, int(j), choices)
            for i in np.argsort(solo[j], kind="stable")[:_BIN_SHORTLIST]:
                cand.append((int(j), choices[i]))
                parts.append(out[i])
                cand_ess.append(strength[i])
        L = np.stack(parts).astype(np.float32)
        chosen, S, t, best = forward_select(
            L, base.astype(np.float32), y_te, [c[0] for c in cand], cap
        )
        keep = np.zeros(d, dtype=bool)
        keep[list(chosen)] = True
        picks = [chosen[j] for j in np.flatnonzero(keep)]
        self._inner = _Inner(fold, y_te, S, t, best, [L[c] for c in picks])
        bins = np.array([cand[c][1] for c in picks])
        return keep, bins, np.array([cand_ess[c] for c in picks])

    def _select(self, Xa: np.ndarray, y_idx: np.ndarray) -> np.ndarray:
        """Inputs kept as nodes: the top ``max_features`` by mutual information."""
        keep = np.ones(Xa.shape[1], dtype=bool)
        if self.max_features is None or Xa.shape[1] <= self.max_features:
            return keep
        if self.max_features < 1:
            raise ValueError(f"max_features={self.max_features}: need at least 1")
        from sklearn.feature_selection import mutual_info_classif

        # NaN (feature invalid in that window) becomes the column median for scoring only;
        # a column with no finite value (a band above the IMU's Nyquist) becomes 0, without
        # asking nanmedian (it warns once per such column and fold)
        finite = np.isfinite(Xa)
        some = finite.any(axis=0)
        med = np.zeros(Xa.shape[1])
        med[some] = np.nanmedian(np.where(finite[:, some], Xa[:, some], np.nan), axis=0)
        filled = np.where(finite, Xa, med)
        mi = mutual_info_classif(filled, y_idx, random_state=0)
        keep[:] = False
        keep[np.argsort(-mi, kind="stable")[: self.max_features]] = True
        return keep

    def predict_joint_log_proba(self, X: Any, *, inference: str | None = None) -> np.ndarray:
        """log P(Terrain = c, observed evidence) up to a per-row constant."""
        codes = self._discretise(self._predict_matrix(X)[:, self.support_])
        mode = inference or self.inference
        if mode == "exact":
            return self._exact(codes)
        return self._tables().joint_log_proba(codes, mode)

    # -- export ----------------------------------------------------------------------
    def to_bif(self, path: str | Path) -> Path:
        """Write the network in BIF (pgmpy BIFWriter)."""
        pg = _pgmpy()
        pg.readwrite.BIFWriter(self.network()).write(str(path))
        return Path(path)

    def to_xmlbif(self, path: str | Path) -> Path:
        """Write the network in XMLBIF (pgmpy XMLBIFWriter)."""
        pg = _pgmpy()
        pg.readwrite.XMLBIFWriter(self.network()).write(str(path))
        return Path(path)

    # -- persistence hooks -----------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
        state = {
            "node_names": self.node_names_,
            "parents": self.parents_,
            "edges": [list(e) for e in self.edges_],
            "support": [bool(b) for b in self.support_],
            "equivalent_sample_sizes": self.equivalent_sample_sizes_,
        }
        arrays = {f"cpd::{k}": v for k, v in self.cpds_.items()}
        arrays.update({f"edges::{j}": e for j, e in enumerate(self.bin_edges_)})
        return state, arrays, {}

    def _restore(
        self, state: dict[str, Any], arrays: dict[str, np.ndarray], texts: dict[str, str]
    ) -> None:
        self.node_names_ = [str(n) for n in state["node_names"]]
        self.support_ = np.asarray(state["support"], dtype=bool)
        self.parents_ = {str(k): [str(p) for p in v] for k, v in state["parents"].items()}
        self.edges_ = [(str(a), str(b)) for a, b in state["edges"]]
        # files before the per-node strengths: not stored (the CPDs carry them)
        self.equivalent_sample_sizes_ = {
            str(k): float(v) for k, v in (state.get("equivalent_sample_sizes") or {}).items()
        }
        self.cpds_ = {
            k.removeprefix("cpd::"): v for k, v in arrays.items() if k.startswith("cpd::")
        }
        self.bin_edges_ = [arrays[f"edges::{j}"] for j in range(len(self.node_names_))]
        missing = [n for n in [CLASS_NODE, *self.node_names_] if n not in self.cpds_]
        if missing:
            raise ModelError(f"Bayesian-network model lacks CPD(s) for {', '.join(missing)}")
        self._network_cache = None
