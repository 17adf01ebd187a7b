"""The TAN structure (classifiers/tan.py) is pgmpy's TreeSearch's, its edge weights those of
sklearn's mutual_info_score per class; checked against both on data with dependent
features (pgmpy's own estimator run beside it)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tracksense.classifiers.tan import conditional_mutual_information, tan_edges


def _data(seed: int, n: int = 400, p: int = 9) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 3, n)
    X = np.empty((n, p), dtype=int)
    X[:, 0] = (y + rng.integers(0, 2, n)) % 4
    for j in range(1, p):  # a chain of noisy copies, some with a constant column
        parent = X[:, rng.integers(0, j)]
        noise = rng.integers(0, 3 + j % 3, n)
        X[:, j] = np.where(rng.random(n) < 0.6, parent, noise)
    X[:, p - 1] = 2  # one state: no information with anything
    return X, y


def test_weights_are_sklearns_mutual_information_per_class():
    from sklearn.metrics import mutual_info_score

    X, y = _data(0)
    W = conditional_mutual_information(X, y)
    for u, v in [(0, 1), (2, 5), (3, 8), (1, 7)]:
        want = sum(
            (y == c).mean() * mutual_info_score(X[y == c, u], X[y == c, v]) for c in np.unique(y)
        )
        assert W[u, v] == pytest.approx(want, abs=1e-12)
        assert W[v, u] == W[u, v]
    assert (W[:, -1] == 0).all() and (np.diag(W) == 0).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tan_edges_are_pgmpys(seed):
    from pgmpy.estimators import TreeSearch

    X, y = _data(seed)
    names = [f"f{j}" for j in range(X.shape[1])]
    frame = pd.DataFrame(X, columns=names).assign(C=y)
    dag = TreeSearch(frame, root_node="f0", n_jobs=1).estimate(
        estimator_type="tan", class_node="C", show_progress=False
    )
    got = tan_edges(X, y, names, root="f0", class_node="C")
    assert set(got) == {(str(a), str(b)) for a, b in dag.edges()}
    assert len(got) == len(set(got))
