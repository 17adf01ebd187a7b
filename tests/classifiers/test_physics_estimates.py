"""The physics bank's estimates say what they are: mu_r measured or the model's where the
window has no measurement, per-class summaries with their window counts and spread, soil
parameters only for classes judged soil; the report renders the same."""

from __future__ import annotations

import html
import re
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import LABELS, VEHICLE, physics_table

from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.physics_estimates import summarise_estimates


@pytest.fixture(scope="module")
def case():
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=1)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=2)
    test.loc[test["label"] == "mud", "mu_r"] = np.nan  # a class never measured
    return clf.estimate(test), test


def test_each_window_says_whether_mu_r_was_measured(case) -> None:
    est, test = case
    measured = np.isfinite(test["mu_r"].to_numpy())
    assert 0 < measured.sum() < len(test)
    want = np.where(measured, "measured", "model")
    assert est["mu_r_source"].tolist() == want.tolist()
    assert np.isfinite(est["mu_r"]).all()  # the model's value where none was measured


def test_the_summary_counts_its_windows_and_flags_the_models_values(case) -> None:
    est, test = case
    block = summarise_estimates(est, test["label"])
    for lab in LABELS:
        sel = (test["label"] == lab).to_numpy()
        measured = sel & np.isfinite(test["mu_r"].to_numpy())
        q = block[lab]
        assert q["n_windows"] == sel.sum() and q["mu_r_measured"] == measured.sum()
        use = measured if measured.any() else sel  # the model's only where none measured
        mu = est["mu_r"].to_numpy()[use]
        assert q["mu_r"][0] == pytest.approx(mu.mean())
        assert q["mu_r"][1] == pytest.approx(est["mu_r_sigma"].to_numpy()[use].mean())
        assert q["n"]["mu_r"] == use.sum() and q["sd"]["mu_r"] == pytest.approx(mu.std(ddof=1))
        ground = est["mu_ground"].to_numpy()[measured]
        assert q["mu_ground_negative"] == int((ground < 0).sum())
        soil = int(np.isfinite(est["c_kpa"].to_numpy()[sel]).sum())
        assert q["soil_windows"] == soil
        assert ("phi_deg" in q) == (2 * soil > sel.sum())
    assert block["mud"]["mu_r_measured"] == 0
    assert "c_kpa" not in block["asphalt"] and "c_kpa" in block["sand"]


def test_the_report_says_what_the_estimates_are(case, tmp_path) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "pipeline"))
    from test_report import metrics as metrics_fixture

    from tracksense.pipeline.report import write_report

    est, test = case
    block = summarise_estimates(est, test["label"])
    metrics = metrics_fixture.__wrapped__()
    page = write_report({**metrics, "physics_estimates": block}, tmp_path / "r").read_text()
    text = " ".join(html.unescape(re.sub(r"<[^>]+>", " ", page)).split())
    assert "the mean of the per-window sigmas" in text and "a residual" in text
    a = block["asphalt"]
    assert f"asphalt ({a['n_windows']} windows)" in text
    assert f"- ({a['soil_windows']} of {a['n_windows']} windows judged soil)" in text
    assert "model : no window measured" in text  # mud
    s = block["sand"]
    mu, sigma = s["mu_ground"]
    assert f"{mu:.3f} ± {sigma:.3f} sd {s['sd']['mu_ground']:.3f}, n {s['n']['mu_ground']}" in text
