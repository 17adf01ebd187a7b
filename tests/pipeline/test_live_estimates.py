"""The physics bank's physical estimates in the live loop's output (``live`` / ``replay``
JSON lines), as the offline ``estimate`` gives them; the Foxglove features channel's are
tested in test_live_foxglove.py, on this module's ``physics_case``."""

from __future__ import annotations

import json

import numpy as np
import pytest

W, H = 4.0, 2.0  # short windows keep the runs short


@pytest.fixture(scope="module")
def physics_case(tmp_path_factory, vehicle):
    """A zero-shot physics bank (literature priors, running gear on asphalt) fitted on a
    small campaign, and a gravel -> sand recording it has not seen."""
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign, simulate_recording

    folder = tmp_path_factory.mktemp("physics_live")
    runs = simulate_campaign(
        folder, runs_per_terrain=1, duration_s=56, seed=5, workers=2, progress=False
    )
    table = extract_files([r.path for r in runs], window_s=W, hop_s=H, workers=2, progress=False)
    train = table.table[table.table["valid"]].reset_index(drop=True)
    model = PhysicsHypothesisClassifier(vehicle=vehicle, calibrate=False)
    model.fit(train, train["label"])
    path = simulate_recording(
        vehicle, [("gravel", 28.0), ("sand", 28.0)], 56.0, folder / "gs.mcap", seed=9
    )
    return model, path


def test_replay_decisions_carry_the_estimates_of_the_offline_recursion(physics_case, vehicle):
    from tracksense.classifiers.physics_estimates import ESTIMATE_COLUMNS
    from tracksense.classifiers.temporal import PhysicsRecursionFilter
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.replay import replay_recording

    model, path = physics_case
    decisions = replay_recording(path, model, config=vehicle, window_s=W, hop_s=H)
    windows = [d for d in decisions if np.isfinite(d.t_end)]
    table = extract_recording(path, config=vehicle, window_s=W, hop_s=H).sort_values("t_start")
    assert len(windows) == len(table) > 10
    # offline: the same recursion window by window, estimate under its hypothesis posterior
    f = PhysicsRecursionFilter(model)
    for d, (_, row) in zip(windows, table.iterrows(), strict=True):
        X = table.loc[[row.name]]
        if not bool(row["valid"]):
            f.update(None, False)
            assert d.estimates == {}  # nothing is estimated on invalid data
            continue
        f.update(None, True, row=X)
        want = model.estimate(X, proba=np.exp(f.log_x_post)[None, :]).iloc[0]
        for q in (*ESTIMATE_COLUMNS, *(f"{c}_sigma" for c in ESTIMATE_COLUMNS), "p_rigid"):
            got, ref = d.estimates[q], float(want[q])
            if np.isnan(ref):
                assert got is None, q  # NaN travels as JSON null
            else:
                assert got == pytest.approx(ref, rel=1e-9, abs=1e-12), q
        assert d.estimates["hypothesis"] == str(want["hypothesis"])
        # mu_r measured in a straight window, else the hypotheses' prediction, said so
        source = "measured" if np.isfinite(row["mu_r"]) else "model"
        assert d.estimates["mu_r_source"] == source
        assert json.loads(d.to_json())["estimates"]["mu_r"] == pytest.approx(
            d.estimates["mu_r"], abs=1e-6
        )
    # physics, not plumbing: sand costs the motors more than gravel (simulator truth
    # mu_R 0.52 against 0.24), in the windows wholly inside each segment
    mu = {
        terrain: np.nanmean(
            [
                d.estimates["mu_r"] if d.estimates.get("mu_r") is not None else np.nan
                for d in windows
                if d.valid and lo <= d.t_start and d.t_end <= hi
            ]
        )
        for terrain, lo, hi in (("gravel", 0.0, 28.0), ("sand", 28.0, 56.0))
    }
    assert mu["sand"] > mu["gravel"] + 0.1, mu


def test_estimates_follow_the_decision_under_the_hmm(physics_case, vehicle):
    """With the HMM forced on the bank (``temporal="hmm"``), the hypotheses weigh the
    filtered class posterior: on this (seeded) run every window's most probable hypothesis
    is one of the decided terrain's (when the estimates took the window's own posterior,
    4 of 27 decisions named another terrain's soil)."""
    from tracksense.pipeline.replay import replay_recording

    model, path = physics_case
    decisions = replay_recording(path, model, config=vehicle, window_s=W, hop_s=H, temporal="hmm")
    names = [h.name for h in model.hypotheses_]
    classes = [str(c) for c in model.classes_]
    valid = [d for d in decisions if d.valid]
    assert len(valid) > 10
    for d in valid:
        owner = classes[model.owner_[names.index(d.estimates["hypothesis"])]]
        assert owner == d.label, (d.t, d.label, d.estimates["hypothesis"])
        assert 0.0 <= d.estimates["p_rigid"] <= 1.0 and d.estimates["mu_r"] is not None


def test_estimates_in_json_keep_six_significant_digits():
    from tracksense.pipeline.decision import Decision

    d = Decision(t=1.0, t_ns=1, label="sand", probabilities={"sand": 1.0}, valid=True,
                 reason="ok", class_id=0, confidence=1.0)  # fmt: skip
    assert "estimates" not in d.as_dict()
    d.estimates = {"mu_r": 0.5, "p_rigid": 1.23456789e-9, "c_kpa": None, "hypothesis": "sand"}
    got = json.loads(d.to_json())["estimates"]
    assert got == {"mu_r": 0.5, "p_rigid": 1.23457e-9, "c_kpa": None, "hypothesis": "sand"}
