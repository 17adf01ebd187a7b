"""The decisions of a calibrated physics bank, live and offline: one recursion, fed the
calibrated evidence (the calibration's temperature and uniform share) in both."""

from __future__ import annotations

import numpy as np
import pytest
from evaluate_filter import evaluate_filter

W, H = 4.0, 2.0  # short windows keep the runs short


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, vehicle):
    """A campaign of 2 runs per terrain (valid windows) and a gravel -> sand recording the
    banks have not seen."""
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign, simulate_recording

    folder = tmp_path_factory.mktemp("physics_decision")
    runs = simulate_campaign(
        folder, runs_per_terrain=2, duration_s=40, seed=6, workers=2, progress=False
    )
    table = extract_files([r.path for r in runs], window_s=W, hop_s=H, workers=2, progress=False)
    train = table.table[table.table["valid"]].reset_index(drop=True)
    path = simulate_recording(
        vehicle, [("gravel", 20.0), ("sand", 20.0)], 40.0, folder / "gs.mcap", seed=9
    )
    return train, path


@pytest.fixture(scope="module", params=["zero-shot", "calibrated"])
def calibrated_case(request, campaign, vehicle):
    """A temperature-calibrated bank fitted on the campaign: zero-shot, and calibrated on its
    labels as make_classifier builds it (PHYSICS_FEATURES: fitted hypotheses, discrepancy,
    residual correlation)."""
    from tracksense.classifiers.calibration import TemperatureScaledClassifier
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.pipeline.train import PHYSICS_FEATURES

    train, path = campaign
    if request.param == "zero-shot":
        bank = PhysicsHypothesisClassifier(vehicle=vehicle, calibrate=False)
    else:
        bank = PhysicsHypothesisClassifier(vehicle=vehicle, features=list(PHYSICS_FEATURES))
    model = TemperatureScaledClassifier(
        bank, inner_folds=2, dwell_s=vehicle.classification.terrain_dwell_s
    ).fit(train, train["label"].to_numpy())
    # whatever the small campaign fitted, the recursion must read these
    # (floor + fallback < 1, as the filter requires; a fit sets the floor to 0 beside a
    # fallback, here both are set so that each must reach the recursion)
    model.temperature_, model.epsilon_, model.decision_floor_ = 2.5, 0.05, 0.1
    model.decision_fallback_ = 0.3
    return model, path


def test_replayed_physics_decisions_equal_the_evaluate_filter(calibrated_case, vehicle, tmp_path):
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.temporal import PhysicsRecursionFilter, filter_runs, make_filter
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.live import load_model_file
    from tracksense.pipeline.replay import replay_recording

    model, path = calibrated_case
    live_model, _ = load_model_file(save_model(model, tmp_path / "p.tsm"))
    filt = make_filter(live_model)
    assert isinstance(filt, PhysicsRecursionFilter)
    assert (filt.temperature, filt.epsilon, filt.floor) == (2.5, 0.05, 0.1)  # from the file
    decisions = [
        d for d in replay_recording(path, live_model, window_s=W, hop_s=H)
        if np.isfinite(d.t_end)
    ]  # fmt: skip
    table = extract_recording(path, window_s=W, hop_s=H)
    table["label"] = "gravel"
    valid = table["valid"].to_numpy(bool)
    assert valid.sum() > 0
    rows = table[valid]
    classes = np.asarray(model.classes_)
    dwell_s = vehicle.classification.terrain_dwell_s
    offline = evaluate_filter(
        model, table, valid, window_s=W, hop_s=H, dwell_s=dwell_s, classifier="calibrated"
    )
    live = np.array([[d.probabilities[str(c)] for c in classes] for d in decisions])
    assert len(live) == len(table)
    np.testing.assert_allclose(live[valid], offline.proba, rtol=1e-9, atol=1e-12)
    assert (live[valid].argmax(axis=1) == offline.proba.argmax(axis=1)).all()
    # the bank's raw likelihoods (T = 1, no share) decide otherwise: the calibration counts
    raw = PhysicsRecursionFilter(model.estimator_, floor=0.1)
    E = raw.batch_evidence(None, rows)
    t = rows["t_start"].to_numpy(float)
    unc = filter_runs(raw, E, np.ones(len(rows), bool), rows["recording"].to_numpy(), t)
    assert not np.allclose(unc, offline.proba, atol=1e-3)
