"""The report's physical-estimates table: the physics classifier's out-of-fold estimates
(classifiers/physics.py summarise_estimates) rendered per class with their sigma."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "classifiers"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import LABELS, VEHICLE, physics_table
from test_report import metrics  # noqa: F401  (the fixture)

from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.physics_estimates import summarise_estimates
from tracksense.pipeline.report import write_report


def test_report_shows_the_physical_estimates_per_class(tmp_path, metrics):  # noqa: F811
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=1)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(4)], seed=2)
    block = summarise_estimates(clf.estimate(test), test["label"])
    assert set(block) == set(LABELS)
    assert block["sand"]["mu_ground"][0] > block["asphalt"]["mu_ground"][0]
    assert "phi_deg" in block["sand"] and "phi_deg" not in block["asphalt"]  # rigid
    page = write_report({**metrics, "physics_estimates": block}, tmp_path / "rep").read_text()
    assert "Physical estimates" in page
    mu, sigma = block["sand"]["mu_ground"]
    assert f"{mu:.3f} &plusmn; {sigma:.3f}" in page
    plain = write_report(metrics, tmp_path / "plain").read_text()
    assert "Physical estimates" not in plain
