"""Discrete Bayesian-network terrain classifier (Galati & Reina 2019), on pgmpy.

Structure: ``Terrain -> every feature node`` (naive Bayes), plus a tree among the features
(TAN, pgmpy ``TreeSearch``) or extra edges found by hill climbing (pgmpy
``HillClimbSearch`` with the naive edges required and no edge into ``Terrain``).
Continuous features are discretised into quantile bins (sklearn ``KBinsDiscretizer``)
fitted in :meth:`fit` only, so in cross-validation on training folds only. CPDs come from
pgmpy's Bayesian estimator with a BDeu prior (or maximum likelihood).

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
from typing import Any, Literal

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers.kernels import CLASS_NODE, BayesNetTables, discretise
from tracksense.classifiers.reference import (
    FeatureTableMixin,
    JointLogLikelihoodMixin,
)
from tracksense.errors import ModelError

__all__ = ["CLASS_NODE", "BayesNetClassifier"]

STRUCTURES = ("naive", "tan", "hill_climb")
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
        Quantile bins per feature (fewer when a feature has few distinct values).
    estimator : {"bayes", "mle"}
        CPD estimation: pgmpy Bayesian estimator (BDeu prior) or maximum likelihood.
    equivalent_sample_size : float
        BDeu prior strength.
    max_indegree : int
        Maximum number of parents per node in hill climbing (Terrain included).
    scoring_method : str
        pgmpy structure score for hill climbing.
    inference : {"auto", "exact", "vectorized"}
        "auto": vectorised log-CPD sums, with missing parents summed out by einsum;
        "exact": pgmpy VariableElimination; "vectorized": log-CPD sums only (exact for
        naive Bayes, approximate otherwise: families with a missing parent are dropped).
    max_features : int or None
        Keep only the ``max_features`` inputs with the highest mutual information with the
        terrain, chosen in ``fit`` (so on training folds only). Many correlated features
        make a naive or tree-augmented network overconfident; None keeps every input.

    Attributes
    ----------
    support_ : ndarray of bool (n_features_in_,)
        Inputs that are nodes of the network.
    """

    def __init__(
        self,
        features: str | Sequence[str] = "paper",
        *,
        structure: Literal["naive", "tan", "hill_climb"] = "naive",
        n_bins: int = 5,
        estimator: Literal["bayes", "mle"] = "bayes",
        equivalent_sample_size: float = 5.0,
        max_indegree: int = 2,
        scoring_method: str = "bic-d",
        inference: Literal["auto", "exact", "vectorized"] = "auto",
        max_features: int | None = None,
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

    # -- fitting ---------------------------------------------------------------------
    def fit(self, X: Any, y: Any = None) -> BayesNetClassifier:
        """Discretise, learn the structure and the CPDs from a labelled table."""
        import pandas as pd
        from sklearn.preprocessing import KBinsDiscretizer

        if self.structure not in STRUCTURES:
            raise ValueError(f"structure={self.structure!r}: use one of {', '.join(STRUCTURES)}")
        if self.n_bins < 2:
            raise ValueError(f"n_bins={self.n_bins}: need at least 2")
        Xa, y_idx = self._fit_matrix(X, y)
        self.support_ = self._select(Xa, y_idx)
        Xa = Xa[:, self.support_]
        names = [n for n, keep in zip(self.feature_names(), self.support_, strict=True) if keep]
        self.node_names_ = [
            n if _IDENT.fullmatch(n) and n != CLASS_NODE else f"f{j}" for j, n in enumerate(names)
        ]
        edges: list[np.ndarray] = []
        for j in range(Xa.shape[1]):
            col = Xa[:, j]
            finite = col[np.isfinite(col)]
            if len(np.unique(finite)) < 2:
                edges.append(np.array([-np.inf, np.inf]))
                continue
            kb = KBinsDiscretizer(
                n_bins=self.n_bins,
                encode="ordinal",
                strategy="quantile",
                quantile_method="averaged_inverted_cdf",
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # bins merged on ties
                kb.fit(finite.reshape(-1, 1))
            e = np.asarray(kb.bin_edges_[0], dtype=float).copy()
            e[0], e[-1] = -np.inf, np.inf
            edges.append(e)
        self.bin_edges_ = edges
        codes = self._discretise(Xa)
        K = len(self.classes_)
        data = pd.DataFrame(codes, columns=self.node_names_)
        data[CLASS_NODE] = y_idx
        dag_edges = self._learn_structure(data)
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
                equivalent_sample_size=self.equivalent_sample_size,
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
            if self.structure == "tan":
                from pgmpy.estimators import TreeSearch

                dag = TreeSearch(filled, root_node=self.node_names_[0], n_jobs=1).estimate(
                    estimator_type="tan", class_node=CLASS_NODE, show_progress=False
                )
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
        self.cpds_ = {
            k.removeprefix("cpd::"): v for k, v in arrays.items() if k.startswith("cpd::")
        }
        self.bin_edges_ = [arrays[f"edges::{j}"] for j in range(len(self.node_names_))]
        missing = [n for n in [CLASS_NODE, *self.node_names_] if n not in self.cpds_]
        if missing:
            raise ModelError(f"Bayesian-network model lacks CPD(s) for {', '.join(missing)}")
        self._network_cache = None
