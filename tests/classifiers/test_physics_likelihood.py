"""A window of an unseen run is scored by the Student t of its class's training runs - 1
degrees of freedom (physics_likelihood.py), checked against scipy's t and the Gaussian.
Mutation check (2026-12-17): ``student_t_log_density`` returning the Gaussian fails
test_student_t_matches_scipy_and_is_the_gaussian_at_infinite_dof."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import LABELS, VEHICLE, physics_table

from tracksense.classifiers import physics_likelihood as pl
from tracksense.classifiers import residual_correlation as rc
from tracksense.classifiers.persistence import load_model, save_model
from tracksense.classifiers.physics import PhysicsHypothesisClassifier


def test_student_t_matches_scipy_and_is_the_gaussian_at_infinite_dof():
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(50, 2, 3)) * 2.0
    S = rng.uniform(0.5, 2.0, size=Z.shape)
    Z[::4, :, 2] = np.nan  # an unobserved channel is marginalised
    R = np.tile(np.eye(3), (rc.N_KINDS, 1, 1))
    R[0, 0, 1] = R[0, 1, 0] = 0.5
    kind = np.zeros(50, int)
    gauss = rc.joint_log_density(Z, S, R, kind)
    np.testing.assert_allclose(
        pl.student_t_log_density(Z, S, R, kind, np.array([np.inf, np.inf])), gauss
    )
    t = pl.student_t_log_density(Z, S, R, kind, np.array([4.0, np.inf]))
    np.testing.assert_allclose(t[:, 1], gauss[:, 1])
    # one channel: scipy's t of scale sqrt(S)
    one = pl.student_t_log_density(
        Z[:, :, :1], S[:, :, :1], R[:, :1, :1], kind, np.array([4.0, 9.0])
    )
    x = Z[:, :, 0] * np.sqrt(S[:, :, 0])
    expected = stats.t.logpdf(x, df=np.array([4.0, 9.0]), scale=np.sqrt(S[:, :, 0]))
    np.testing.assert_allclose(one, expected, rtol=1e-9)
    # several correlated channels: scipy's multivariate t on the full rows
    full = np.isfinite(Z[:, 0]).all(axis=1)
    D = np.sqrt(S[full, 0])
    for i, (z, dd) in enumerate(zip(Z[full, 0], D, strict=True)):
        cov = np.diag(dd) @ R[0] @ np.diag(dd)
        ref = stats.multivariate_t.logpdf(z * dd, loc=np.zeros(3), shape=cov, df=4.0)
        assert t[np.flatnonzero(full)[i], 0] == pytest.approx(ref, rel=1e-9)


def test_degrees_of_freedom_are_the_classes_runs_and_kept_in_the_model(tmp_path):
    """The bank counts its classes' training runs - 1; zero-shot (no labelled window
    fitted) and robust_likelihood=False keep the Gaussian; a model file keeps them."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(12)], seed=1)
    clf = PhysicsHypothesisClassifier(VEHICLE, vibration_bands=False, max_nfev=5).fit(train)
    assert clf.run_dof_.tolist() == [2.0] * 4  # 3 runs per terrain
    back = load_model(save_model(clf, tmp_path / "t.tsm"))
    assert back.run_dof_.tolist() == clf.run_dof_.tolist()
    assert np.allclose(back.predict_proba(train), clf.predict_proba(train))
    for kw in ({"calibrate": False}, {"robust_likelihood": False}):
        other = PhysicsHypothesisClassifier(VEHICLE, vibration_bands=False, max_nfev=5, **kw)
        assert np.isinf(other.fit(train).run_dof_).all()


def test_one_dof_for_the_bank_so_tails_do_not_pick_the_rarest_class():
    """Classes of 7 and 27 runs share the fewest runs - 1; a 1-run class sets no tail, and
    without any class of 2 runs (a table without recordings) the bank stays Gaussian."""
    owner = np.array([0, 0, 1, 2])  # class 0 has two hypotheses
    y = np.repeat([0, 1, 2], [70, 270, 10])
    rec = np.concatenate([np.arange(70) % 7, 100 + np.arange(270) % 27, np.full(10, 500)])
    assert pl.run_degrees_of_freedom(owner, y, rec).tolist() == [6.0] * 4
    assert np.isinf(pl.run_degrees_of_freedom(owner, y, np.zeros(len(y)))).all()
    # equal residuals then score equally under every class: no tail decides
    Z = np.full((1, 2, 4), 4.0)
    S = np.ones_like(Z)
    R = np.tile(np.eye(4), (rc.N_KINDS, 1, 1))
    dof = pl.run_degrees_of_freedom(np.array([0, 1]), y[:340], rec[:340])
    ll = pl.student_t_log_density(Z, S, R, np.zeros(1, int), dof)
    assert ll[0, 0] == pytest.approx(ll[0, 1])
