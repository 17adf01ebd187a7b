"""The physics bank's measurement model: the noise floor shared by the terrains, each
hypothesis's model discrepancy, and the IMU band powers of the excitation band."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import BANK, LABELS, VEHICLE, physics_table

from tracksense.classifiers import physics_fit as pf
from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.persistence import load_model, save_model
from tracksense.classifiers.physics import PhysicsHypothesisClassifier, excitation_band_columns
from tracksense.classifiers.residual_correlation import N_KINDS


def test_noise_floor_is_the_quietest_terrains_spread_not_the_references():
    """A noisy reference surface does not floor a repeatable terrain: the floor is the
    smallest spread any terrain shows, and an unmeasured channel takes the broadest."""
    loud = tm.Hypothesis(
        "a", "a", "rigid", dict(BANK["asphalt"].params), sigma=(0.16, 2.0, 0.2, 4.0)
    )
    quiet = tm.Hypothesis(
        "i", "i", "rigid", dict(BANK["asphalt"].params), sigma=(0.04, 0.3, np.nan, 3.0)
    )
    a, i = pf.share_noise_floor([loud, quiet])
    assert a.sigma == loud.sigma  # already above the floor
    assert i.sigma[:2] == (0.04, 0.3) and i.sigma[3] == 3.0  # its own: it is the floor
    assert i.sigma[2] == 0.2  # never measured: the broadest spread measured


def test_a_terrains_few_turn_windows_are_floored_at_the_estimated_spreads():
    """Sand with 3 turn windows: the discrepancy fit (3 coefficients) leaves their residuals
    near 0, so a raw RMS made the turn spread a fifth of any other terrain's and the
    held-out sand turns went to the other terrains. Corrected for the fit's degrees of
    freedom and floored at the smallest spread of the pairs with enough windows and runs,
    it is no smaller than theirs, and the held-out sand turns are decided."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=1)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(16)], seed=9)
    turn = np.flatnonzero((train["label"] == "sand") & (train["yaw_rate_abs_mean"] > 0))
    runs = train["recording"].to_numpy()
    keep = [turn[runs[turn] == r][0] for r in np.unique(runs[turn])[:3]]
    train = train.drop(index=np.setdiff1d(turn, keep)).reset_index(drop=True)
    clf = PhysicsHypothesisClassifier(VEHICLE, vibration_bands=False).fit(train)
    eq = {h.terrain: h.sigma_turn[2] for h in clf.hypotheses_}
    assert eq["sand"] >= min(v for k, v in eq.items() if k != "sand")
    sel = (test["label"] == "sand").to_numpy() & (test["yaw_rate_abs_mean"] > 0).to_numpy()
    assert (clf.predict(test)[sel] == "sand").mean() >= 0.9
    # the floor comes from the supported pairs only
    lo = tm.Hypothesis("a", "a", "rigid", dict(BANK["asphalt"].params), sigma=(0.1,) * 4)
    few = tm.Hypothesis("b", "b", "rigid", dict(BANK["asphalt"].params), sigma=(0.01,) * 4)
    support = np.array([np.ones((N_KINDS, 4), bool), np.zeros((N_KINDS, 4), bool)])
    assert pf.share_noise_floor([lo, few], support)[1].sigma == (0.1,) * 4
    assert pf.share_noise_floor([lo, few])[1].sigma == (0.01,) * 4  # all supported


def test_discrepancy_absorbs_a_biased_drivetrain_and_keeps_the_physics(tmp_path):
    """Straight windows whose current reads 3 A above the forward models, turns not (a
    drivetrain loss the model lacks): no running-gear offset or terrain parameter fits
    both, the discrepancy's turn term does. With it the held-out runs' current residuals
    are centred under their own hypothesis and the bank decides them; the discrepancy is
    ~0 where the physics is exact (mu_r), and a model file keeps it."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=3)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=4)
    for t in (train, test):
        t["current_mean"] += np.where(t["yaw_rate_abs_mean"] > 0, 0.0, 3.0)
    y = test["label"].to_numpy()
    bias = {}
    for flag in (True, False):
        clf = PhysicsHypothesisClassifier(VEHICLE, model_discrepancy=flag).fit(train)
        Z, _, kind = clf.standardised_residuals(test)
        own = Z[np.arange(len(y)), np.searchsorted(clf.classes_, y)]  # one hypothesis each
        bias[flag] = [abs(np.nanmean(own[kind == k, 1])) for k in (0, 1)]
        if flag:
            with_d = clf
    assert max(bias[False]) > 0.6  # the turns' current missed (in-sample spreads widen with it)
    assert max(bias[True]) < 0.5 * max(bias[False])
    assert (with_d.predict(test) == y).mean() > 0.9
    sand = next(h for h in with_d.hypotheses_ if h.name == "sand")
    assert abs(sand.discrepancy[0][0]) < 0.5 * sand.sigma[0]  # mu_r: the physics holds
    back = load_model(save_model(with_d, tmp_path / "d.tsm"))
    assert [h.discrepancy for h in back.hypotheses_] == [h.discrepancy for h in with_d.hypotheses_]
    assert np.allclose(back.predict_proba(test), with_d.predict_proba(test))


def test_band_powers_of_the_excitation_band_join_the_scored_columns():
    """Band powers whose geometric centre lies in the fundamental band are scored (all six
    IMU axes); others, and other columns, are not."""
    cols = ["imu_az_bp_2_5_db", "imu_az_bp_5_10_db", "imu_gx_bp_10_20_db", "imu_ay_bp_20_40_db"]
    cols += ["imu_az_bp_40_80_db", "acc_bp_5_15_db", "imu_az_bp_5_10_db_per_motion"]
    assert excitation_band_columns(cols, (4.0, 30.0)) == cols[1:4]
    assert excitation_band_columns(["imu_ax_bp_0p5_2_db"], (0.5, 2.0)) == ["imu_ax_bp_0p5_2_db"]
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=1)
    rng = np.random.default_rng(0)
    train["imu_az_bp_10_20_db"] = rng.normal(size=len(train))
    train["imu_az_bp_80_160_db"] = rng.normal(size=len(train))
    names = PhysicsHypothesisClassifier(VEHICLE).fit(train).feature_names()
    assert "imu_az_bp_10_20_db" in names and "imu_az_bp_80_160_db" not in names
    off = PhysicsHypothesisClassifier(VEHICLE, vibration_bands=False).fit(train)
    assert off.feature_names() == list(tm.CHANNELS)
