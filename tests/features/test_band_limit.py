"""features.band_limit: the kept band does not hinge on timing jitter in the measured rate."""

from __future__ import annotations

import numpy as np
import pytest

from tracksense.features.band_limit import band_terms, band_variance


@pytest.mark.parametrize(
    ("band_hz", "n", "fs", "k_want"), [(20.0, 1000, 100.0, 400), (2.5, 34, 20.0, 8)]
)
def test_k_is_stable_under_rate_jitter(band_hz, n, fs, k_want):
    # 2 B T an exact integer (20 Hz x 10 s) or a half (2.5 Hz x 1.7 s): a rate measured
    # from microsecond timestamps (1e-4 off) keeps the same terms, so the same statistics.
    x = np.random.default_rng(0).normal(size=(3, n))
    rates = fs * np.array([1 - 1e-4, 1.0, 1 + 1e-4])
    terms, k = band_terms(x, rates, band_hz)
    assert list(k) == [k_want] * 3
    var = band_variance(terms, k, n)
    assert np.isfinite(var).all() and (var < x.var(axis=-1)).all()


def test_band_at_nyquist_is_refused():
    x = np.random.default_rng(1).normal(size=(2, 200))
    _, k = band_terms(x, np.array([100.0, 100.05]), 50.0)
    assert list(k) == [-1, -1]
