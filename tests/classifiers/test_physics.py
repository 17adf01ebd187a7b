"""Physics-hypothesis classifier on tables generated from its own forward models."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.config import load_vehicle_config
from tracksense.errors import FeatureError

VEHICLE = load_vehicle_config()
BANK = {h.name: h for h in tm.literature_hypotheses()}
TRUTH = {
    "asphalt": "asphalt",
    "gravel": "gravel",
    "mud": "mud/clayey_soil",
    "sand": "sand/dry_sand",
}


def physics_table(segments, *, seed=0, windows=12, noise=0.3):
    """Rows from the forward models plus noise; segments = [(recording, label), ...]."""
    rng = np.random.default_rng(seed)
    parts = []
    for rec, label in segments:
        n = windows
        U = {
            "speed_mean": rng.uniform(0.5, 1.0, n),
            "yaw_rate_abs_mean": np.where(rng.random(n) < 0.5, rng.uniform(0.6, 0.8, n), 0.0),
            "pitch_mean": rng.normal(0, 0.02, n),
            "roll_mean": rng.normal(0, 0.02, n),
            "acc_x_mean": rng.normal(0, 0.02, n),
        }
        pred = tm.forward(BANK[TRUTH[label]], U, VEHICLE)
        df = pd.DataFrame(U)
        for _k, c in enumerate(tm.CHANNELS):
            mean, var = pred[c]
            df[c] = mean + noise * rng.normal(size=n) * np.sqrt(var)
        df["recording"] = rec
        df["label"] = label
        parts.append(df)
    out = pd.concat(parts, ignore_index=True)
    out["t_start"] = out.groupby("recording").cumcount() * 5.0
    return out


def test_forward_models_are_physical():
    U = {
        "speed_mean": np.array([0.75, 0.75]),
        "yaw_rate_abs_mean": np.array([0.0, 0.785]),
        "pitch_mean": np.zeros(2),
        "roll_mean": np.zeros(2),
        "acc_x_mean": np.zeros(2),
    }
    rigid = tm.forward(BANK["asphalt"], U, VEHICLE)
    clay = tm.forward(BANK["mud/heavy_clay"], U, VEHICLE)
    assert np.isnan(rigid["equivalent_track"][0][0])  # no turn, no equivalent track
    assert rigid["equivalent_track"][0][1] > VEHICLE.vehicle.gauge_m  # slip widens B_s
    assert (clay["mu_r"][0] >= 0).all()
    sand = BANK["sand/dry_sand"]
    z = tm.sinkage(2000.0, b=0.18, n=sand.n, k_c=sand.k_c, k_phi=sand.k_phi)
    assert 0 < z < 0.05  # millimetres of sinkage under a light tracked robot
    assert rigid["current_mean"][0][1] > rigid["current_mean"][0][0]  # turning costs current


def test_classifier_separates_its_own_forward_models():
    labels = list(TRUTH)
    train = physics_table([(f"r{i}", labels[i % 4]) for i in range(16)], seed=1)
    test = physics_table([(f"t{i}", labels[i % 4]) for i in range(8)], seed=2)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    pred = clf.predict(test)
    # Under a 40 kg robot the literature dry sand sinks ~2 mm: its mu_r is 0.01 from
    # asphalt's and its vibration prior 0.3 dB, so only turns (slip curves) tell the two
    # apart window by window; gravel and mud differ in every channel.
    assert (pred == test["label"]).mean() > 0.75
    for label in ("gravel", "mud"):
        assert (pred[test["label"] == label] == label).mean() > 0.95
    proba = clf.predict_proba(test)
    assert np.allclose(proba.sum(axis=1), 1.0)
    est = clf.estimate_physics(test)
    assert {"mu_r", "c_kpa", "phi_deg", "dp_w", "dp_w_std"} <= set(est.columns)
    assert (est["dp_w_std"] > 0).all()
    # Literature priors without calibration still beat chance on their own models.
    raw = PhysicsHypothesisClassifier(VEHICLE, calibrate=False).fit(train)
    assert (raw.predict(test) == test["label"]).mean() > 0.5


def test_recursive_posterior_follows_a_terrain_switch():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 3)], seed=3)
    clf = PhysicsHypothesisClassifier(VEHICLE, switching_eps=0.05).fit(train)
    a = physics_table([("s", "gravel")], seed=4, windows=15)
    m = physics_table([("s", "mud")], seed=5, windows=15)
    m["t_start"] += a["t_start"].max() + 5.0
    seq = pd.concat([a, m], ignore_index=True).sample(frac=1.0, random_state=0)  # shuffled rows
    labels = pd.Series(clf.predict_sequence(seq), index=seq.index).sort_index()
    assert (labels.iloc[3:15] == "gravel").all()
    assert (labels.iloc[19:] == "mud").all()


def test_unknown_label_gets_generic_hypotheses_and_missing_inputs_are_refused():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(["asphalt", "mud"] * 2)])
    train.loc[train["label"] == "mud", "label"] = "peat"
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    assert {h.terrain for h in clf.hypotheses_} == {"asphalt", "peat"}
    with pytest.raises(FeatureError, match="speed_mean"):
        clf.predict(train.drop(columns="speed_mean"))


def test_invalid_windows_only_run_the_prediction_step():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 2)], seed=8)
    clf = PhysicsHypothesisClassifier(VEHICLE, switching_eps=0.0).fit(train)
    seq = physics_table([("s", "gravel")], seed=9, windows=6)
    seq["valid"] = [True, True, True, False, False, True]
    logpost = np.log(clf.filter_proba(seq))
    assert np.allclose(logpost[3], logpost[2]) and np.allclose(logpost[4], logpost[2])
    assert not np.allclose(logpost[5], logpost[4])


def test_operating_point_uses_track_speed_and_turn_share():
    from tracksense.classifiers.operating_point import V_REF, operating_point

    B = VEHICLE.vehicle.gauge_m
    U = {
        "speed_mean": np.array([V_REF, 0.0, 0.0, 0.3]),
        "yaw_rate_abs_mean": np.array([0.0, 2 * V_REF / B, 0.0, 0.4]),
    }
    s, tau = operating_point(U, VEHICLE)
    # Straight at the reference speed, and a pivot whose tracks run at that speed.
    assert np.allclose(s[:2], 0.0) and tau[0] == 0.0 and tau[1] == 1.0
    assert s[2] < -10.0  # standstill: floored at the stop speed, far below V_REF
    assert 0.0 < tau[3] < 1.0


def test_sprocket_speed_follows_each_tracks_direction():
    # Driving forwards and driving backwards (pivot inner track): the track outruns the
    # ground; braking: it lags.
    s = tm.sprocket_speed(np.array([0.5, -0.5, 0.5]), np.array([10.0, -10.0, -10.0]), 0.2)
    assert np.allclose(s, [0.625, -0.625, 0.4])


def test_turn_and_current_models_split_ground_and_internal_resistance():
    h = BANK["gravel"]
    U = {
        "speed_mean": np.array([0.0, 0.3, 0.0, 0.75, 0.75]),
        "yaw_rate_abs_mean": np.array([0.7, 0.4, 0.7, 0.0, 0.0]),
        "pitch_mean": np.array([0.0, 0.0, 0.05, 0.0, 0.05]),
        "roll_mean": np.zeros(5),
        "acc_x_mean": np.array([0.0, 0.0, G_SIN_005, 0.0, G_SIN_005]),
    }
    out = tm.forward(h, U, VEHICLE)
    B_s = out["equivalent_track"][0]
    # B_s: one constant of the terrain (reference pivot), whatever the radius or grade.
    assert np.allclose(B_s[:3], B_s[0]) and B_s[0] > VEHICLE.vehicle.gauge_m
    # The grade costs current (once: acc_x_mean already holds g sin(pitch)).
    cur = out["current_mean"][0]
    d = VEHICLE.drivetrain
    per_newton = d.sprocket_radius_m / (d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a)
    grade_force = VEHICLE.vehicle.mass_kg * G_SIN_005
    assert np.isclose(cur[4] - cur[3], per_newton * grade_force / 2, rtol=0.02)
    # Internal resistance shows in mu_r and current, not in the slip (B_s).
    lossy = tm.forward(tm.with_params(h, f_int=h.f_int + 0.1), U, VEHICLE)
    assert np.allclose(lossy["mu_r"][0] - out["mu_r"][0], 0.1)
    assert (lossy["current_mean"][0] > cur).all()
    assert np.allclose(lossy["equivalent_track"][0][:3], B_s[:3])


G_SIN_005 = 9.80665 * np.sin(0.05)


def test_conditional_gaussian_recovers_speed_law_and_turn_variance():
    from tracksense.classifiers.operating_point import ConditionalGaussian

    rng = np.random.default_rng(0)
    n = 4000
    s = rng.uniform(-6, 3, n)
    tau = (rng.random(n) < 0.3).astype(float)
    x = 2.0 + 1.5 * s - 8.0 * tau + rng.normal(size=n) * np.where(tau > 0, 3.0, 1.0)
    cg = ConditionalGaussian.fit(
        x[:, None], np.zeros(n, dtype=int), 1, (s, tau), var_floor=np.zeros(1)
    )
    assert np.allclose(cg.coef[0, 0], [2.0, 1.5, -8.0], atol=0.15)
    assert np.allclose(np.sqrt(cg.var[0, 0]), [1.0, 3.0], atol=0.1)
    # Without an operating point it is one Gaussian per column.
    flat = ConditionalGaussian.fit(
        x[:, None], np.zeros(n, dtype=int), 1, None, var_floor=np.zeros(1)
    )
    assert np.allclose(flat.coef[0, 0], [x.mean(), 0.0, 0.0])


def test_speed_confounded_column_is_separated_at_equal_speed():
    """A level that grows with speed and differs by class only at equal speed."""
    rng = np.random.default_rng(3)
    parts = []
    for label, offset, speeds in (("a", 0.0, (0.3, 0.9)), ("b", 4.0, (0.3, 0.9))):
        for r in range(6):
            V = rng.choice(speeds, 30)
            parts.append(
                pd.DataFrame(
                    {
                        "speed_mean": V,
                        "yaw_rate_abs_mean": np.zeros(30),
                        "level_db": offset + 30 * np.log10(V) + rng.normal(0, 1.0, 30),
                        "recording": f"{label}{r}",
                        "label": label,
                    }
                )
            )
    table = pd.concat(parts, ignore_index=True)
    clf = PhysicsHypothesisClassifier(VEHICLE, features=["level_db"]).fit(table)
    assert clf.conditioned_
    # The class means over both speeds are 4 dB apart against a 14 dB speed spread; the
    # model conditioned on speed sees 4 dB against 1 dB of noise.
    assert (clf.predict(table) == table["label"]).mean() > 0.9
    # no speed, no operating point: the conditioned column is skipped, not scored at V_REF
    blind = table.head(3).assign(speed_mean=np.nan)
    np.testing.assert_allclose(
        clf.hypothesis_log_likelihood(blind),
        clf.hypothesis_log_likelihood(blind.assign(level_db=np.nan)),
    )
    with pytest.raises(FeatureError, match="yaw_rate_abs_mean"):
        clf.predict(table.drop(columns="yaw_rate_abs_mean"))


def test_files_from_before_the_operating_point_model_still_load():
    """Old state (constant Gaussians: emp_mean, emp_var) restores to the same scores."""
    rng = np.random.default_rng(5)
    X = np.r_[rng.normal(0, 1, (40, 3)), rng.normal(2, 1, (40, 3))]
    y = np.repeat(["a", "b"], 40)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(X, y)  # an array: unconditioned
    state, arrays, texts = clf._state()
    old = {k: v for k, v in arrays.items() if k not in ("emp_coef", "emp_var")}
    old["emp_mean"], old["emp_var"] = arrays["emp_coef"][..., 0], arrays["emp_var"][..., 0]
    state = {k: v for k, v in state.items() if k != "conditioned"}
    back = PhysicsHypothesisClassifier(VEHICLE)
    back.classes_, back.n_features_in_ = clf.classes_, clf.n_features_in_
    back._restore(state, old, texts)
    assert np.allclose(back.predict_proba(X), clf.predict_proba(X))


def test_hypothesis_of_an_older_model_version_is_refused_in_one_line():
    import dataclasses

    from tracksense.classifiers.physics import _hyp_from_dict
    from tracksense.errors import ModelError

    d = dataclasses.asdict(BANK["asphalt"])
    assert _hyp_from_dict(d) == BANK["asphalt"]
    d["vib_slope"] = 1.0
    with pytest.raises(ModelError, match=r"older version.*vib_slope"):
        _hyp_from_dict(d)
