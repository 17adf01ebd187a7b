"""The novelty score's one-window path (the live loop: cached marginal precisions per NaN
pattern) against its batch path (Schur complement per pattern group)."""

from __future__ import annotations

import numpy as np


def test_one_window_scores_equal_the_batch_scores_whatever_the_nan_pattern():
    from tracksense.classifiers.kernels import MAX_CACHED_PATTERNS, ClassGaussianNovelty

    rng = np.random.default_rng(0)
    k, d = 4, 30
    a = rng.normal(size=(k, d, d))
    cov = a @ a.transpose(0, 2, 1) / d + np.eye(d)
    nov = ClassGaussianNovelty(
        rng.normal(size=d), rng.uniform(0.5, 2.0, d), rng.normal(size=(k, d)), cov
    )
    X = rng.normal(size=(300, d))
    X[rng.random(X.shape) < 0.05] = np.nan  # many patterns: the cache evicts
    X[7] = np.nan  # no finite feature at all
    batch = nov.score(X)
    one = np.concatenate([nov.score(X[i : i + 1]) for i in range(len(X))])
    assert np.isinf(one[7]) and np.isinf(batch[7])
    finite = np.isfinite(batch)
    np.testing.assert_allclose(one[finite], batch[finite], rtol=1e-10)
    assert len(nov._marginals) <= MAX_CACHED_PATTERNS
    # a pattern seen again scores from the cache, the same
    np.testing.assert_array_equal(nov.score(X[3:4]), one[3:4])
