"""Physics-hypothesis classifier: its terramechanics against independent references, its
fits inside the literature ranges, its estimates, its recursion.

The forward models are checked against the simulator's terramechanics
(pipeline/simulate/terrain.py, written apart from classifiers/terramechanics.py) and against
the simulator itself, not against themselves. Mutation checks (run by replacing the line
in classifiers/terramechanics.py, running this file, restoring it; measured 2026-12-16):
- sinkage: in ``ground_resistance`` return ``p["f_s"]`` without ``2.0 * R_c / W_n`` ->
  test_motion_resistance_is_bekker_compaction_plus_surface_term fails;
- thrust: in ``_steady`` set ``i_o = i_i = np.zeros_like(W_n)`` instead of ``_slip_for`` ->
  the 4 test_pivot_equivalent_track_matches_the_simulator_slip_law cases and
  test_forward_model_predicts_simulated_pivots_and_straights fail;
- turning moment: in ``_steady`` set ``M_r = np.zeros_like(W_n)`` -> the same 5 and
  test_pivot_current_pays_the_turning_moment fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from tracksense.classifiers import soil_priors
from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.config import load_vehicle_config
from tracksense.errors import FeatureError, ModelError
from tracksense.pipeline.simulate import terrain as world

VEHICLE = load_vehicle_config()
BANK = {h.name: h for h in soil_priors.literature_hypotheses()}
LABELS = ("asphalt", "gravel", "mud", "sand")
TRUTH = {label: label for label in LABELS}  # label -> its hypothesis (other tests use it)
NO_GEAR = tm.RunningGear(f0=0.0, f1=0.0)
B = VEHICLE.vehicle.gauge_m
L = VEHICLE.tracks.contact_length_m
b = VEHICLE.tracks.width_m


def inputs(V, w, *, pitch=0.0, f_x=0.0, payload=0.0):
    V = np.atleast_1d(np.asarray(V, dtype=float))
    w = np.broadcast_to(np.asarray(w, dtype=float), V.shape).copy()
    return {
        "speed_mean": V,
        "yaw_rate_abs_mean": w,
        "pitch_mean": np.full(V.shape, pitch),
        "roll_mean": np.zeros(V.shape),
        "acc_x_mean": np.full(V.shape, f_x),
        "payload_kg": np.full(V.shape, payload),
    }


def hypothesis_of(model: world.TerrainModel) -> tm.Hypothesis:
    """The classifier's hypothesis with the simulator terrain's parameters (Wong's units)."""
    if model.rigid:
        p = {"f_r": model.rolling_coeff, "mu": model.mu_peak, "i0": model.i0, "mu_t": model.mu_t}
        return tm.Hypothesis(model.name, model.name, "rigid", p)
    p = {
        "n": model.n,
        "k_c": model.k_c / 1e3,
        "k_phi": model.k_phi / 1e3,
        "c": model.cohesion / 1e3,
        "phi_deg": model.phi_deg,
        "K": model.shear_k,
        "f_s": model.rolling_coeff,
        "mu_t": model.mu_t,
    }
    return tm.Hypothesis(model.name, model.name, "soil", p)


# Wong's US snow: a soil on which a 40 kg robot sinks ~5 cm, so compaction is not negligible
SNOW = world.TerrainModel(
    "snow", rigid=False, n=1.6, k_c=4.37e3, k_phi=196.7e3, cohesion=1.03e3, phi_deg=19.7,
    shear_k=0.05, rolling_coeff=0.05, mu_t=0.3,
)  # fmt: skip


def test_motion_resistance_is_bekker_compaction_plus_surface_term():
    """mu_r of the forward model = the simulator's Bekker compaction + surface term, and it
    grows with payload faster than the load (z ~ p^(1/n)). Fails with sinkage removed
    (checked by mutation: ``forward`` without "sinkage" in ``parts``, or
    ``compaction_resistance`` returning 0, fails the first assertion)."""
    h = hypothesis_of(SNOW)
    for payload in (0.0, 20.0):
        W = (VEHICLE.vehicle.mass_kg + payload) * tm.G
        rc = world.compaction_resistance(W / 2, SNOW, width_m=b, length_m=L)
        expected = 2 * rc / W + SNOW.rolling_coeff
        got = tm.forward(h, inputs(0.5, 0.0, payload=payload), VEHICLE, NO_GEAR)["mu_r"][0]
        # mu_r is per unit nominal weight (as the currents give it): scale back
        assert got[0] * VEHICLE.vehicle.mass_kg / (VEHICLE.vehicle.mass_kg + payload) == (
            pytest.approx(expected, rel=1e-6)
        )
        assert 2 * rc / W > 0.02  # compaction is a real share here
    z = tm.sinkage(
        W / 2 / (b * L), b=b, n=h.params["n"], k_c=h.params["k_c"], k_phi=h.params["k_phi"]
    )
    assert z == pytest.approx(world.sinkage(W / 2, SNOW, width_m=b, length_m=L), rel=1e-9)


@pytest.mark.parametrize("name", ["gravel", "mud", "sand", "asphalt"])
def test_pivot_equivalent_track_matches_the_simulator_slip_law(name):
    """B_s of a steady pivot from the thrust law = the simulator's slip_for_thrust solution
    (skid-steer longitudinal share included). Fails with the thrust (slip) or the turning
    moment removed: B_s would be the gauge, or the slip of the rolling resistance only
    (checked by mutation: ``forward`` without "thrust" or "turning" in ``parts``, the thrust
    laws evaluated at full slip whatever the slip, or mu_t = 0, each fail it)."""
    mdl = world.get_terrain(name)
    h = hypothesis_of(mdl)
    w = np.radians(45.0)
    W = VEHICLE.vehicle.mass_kg * tm.G
    m_r = world.lateral_resistance_moment(W, mdl.mu_t, length_m=L)
    resist = world.motion_resistance(W / 2, mdl, width_m=b, length_m=L)
    u = w * B / 2
    kw = {"width_m": b, "length_m": L, "lateral_speed": w * L / 4, "v_min": 0.05}
    s = []
    for sign in (1.0, -1.0):  # outer track forwards, inner backwards: both drive
        F = resist + m_r / B
        i = world.slip_for_thrust(np.array([F]), W / 2, mdl, track_speed=u, **kw)[0]
        s.append(sign * (u + i * u / (1 - i)))
    expected = (s[0] - s[1]) / w
    got = tm.forward(h, inputs(0.0, w), VEHICLE, NO_GEAR)["equivalent_track"][0][0]
    assert got == pytest.approx(expected, rel=2e-3)
    assert got > B * 1.05  # the slip of a skid turn widens the track by > 5 %


def test_pivot_current_pays_the_turning_moment():
    """Mean |current| in a pivot = I_0 + (R + M_r / B + internal) r / (eta N k_t), the
    moment M_r = mu_t W L / 4 of Wong's skid steering. Fails with the moment removed
    (checked by mutation: ``forward`` without "turning" in ``parts``, or mu_t = 0)."""
    h = BANK["gravel"]
    d = VEHICLE.drivetrain
    w = 0.7
    W = VEHICLE.vehicle.mass_kg * tm.G
    gear = tm.RunningGear(f0=0.1, f1=0.0)
    per_newton = d.sprocket_radius_m / (d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a)
    rho = tm.ground_resistance(h, np.array([W]), VEHICLE)[0]
    side = W / 2 * (rho + 0.1) + h.params["mu_t"] * W * L / 4 / B
    got = tm.forward(h, inputs(0.0, w), VEHICLE, gear)["current_mean"][0][0]
    assert got == pytest.approx(d.no_load_current_a + per_newton * side, rel=0.01)


def test_forward_model_predicts_simulated_pivots_and_straights():
    """End to end against the simulator (paper primitives: 0.75 m/s straights, 45 deg/s
    pivots): with the simulator's soil parameters the forward model predicts the run's
    true equivalent track within 3 % and its true ground resistance within 10 % (the
    run's resistance patches do not average out in 56 s)."""
    from tracksense.pipeline.simulate.dynamics import simulate_run

    for name in ("gravel", "sand"):
        run = simulate_run(VEHICLE, name, 56.0, seed=4)
        mdl = world.get_terrain(name)
        moist = run.params["moisture"][name] - 0.5 * sum(mdl.moisture)
        mdl = dataclasses.replace(
            mdl,
            rolling_coeff=mdl.rolling_coeff * (1 + mdl.moisture_resistance * moist),
            mu_t=mdl.mu_t * (1 + mdl.moisture_mu_t * moist),
        )
        h = hypothesis_of(mdl)
        turn = (run.phase == "turn") & np.isfinite(run.true_equivalent_track)
        steady = turn & (np.abs(np.abs(run.true_yaw_rate) - np.radians(45)) < 0.02)
        U = inputs(0.0, np.radians(45.0), payload=run.params["payload_kg"])
        b_s = tm.forward(h, U, VEHICLE, NO_GEAR)["equivalent_track"][0][0]
        assert b_s == pytest.approx(np.median(run.true_equivalent_track[steady]), rel=0.03)
        W = run.params["mass_kg"] * tm.G
        rho = tm.ground_resistance(h, np.array([W]), VEHICLE)[0]
        assert rho == pytest.approx(run.params["true_mu_ground"][name], rel=0.1)  # patches


def physics_table(segments, *, seed=0, windows=12, noise=0.5, bank=None, payload=(0.0, 5.0)):
    """Rows from the forward models plus noise; segments = [(recording, label), ...]."""
    rng = np.random.default_rng(seed)
    gear = tm.RunningGear(f0=0.12, f1=0.06, current_offset=0.5)
    bank = bank or BANK
    parts = []
    for rec, label in segments:
        n = windows
        U = inputs(rng.uniform(0.3, 0.8, n), 0.0, payload=rng.uniform(*payload))
        U["yaw_rate_abs_mean"] = np.where(rng.random(n) < 0.4, rng.uniform(0.5, 0.8, n), 0.0)
        U["pitch_mean"] = rng.normal(0, 0.02, n)
        U["acc_x_mean"] = tm.G * np.sin(U["pitch_mean"])
        pred = tm.forward(bank[label], U, VEHICLE, gear)
        df = pd.DataFrame(U)
        for c in tm.CHANNELS:
            mean, var = pred[c]
            df[c] = mean + noise * rng.normal(size=n) * np.sqrt(var)
        df["mu_r"] = np.where(U["yaw_rate_abs_mean"] > 0, np.nan, df["mu_r"])
        df["recording"] = rec
        df["label"] = label
        parts.append(df)
    out = pd.concat(parts, ignore_index=True)
    out["t_start"] = out.groupby("recording").cumcount() * 5.0
    return out


def test_fit_stays_in_the_literature_ranges_and_keeps_soils_distinct():
    """Bounded MAP fits: every parameter inside its range; the running gear is calibrated
    once, on asphalt, and recovered there; each soil keeps its own hypothesis."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=1)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    assert clf.gear_.calibrated_on == "asphalt"
    assert clf.gear_.f0 + clf.hypotheses_[0].params["f_r"] == pytest.approx(0.12 + 0.03, abs=0.03)
    assert [h.terrain for h in clf.hypotheses_] == sorted(LABELS)
    for h in clf.hypotheses_:
        for p, v in h.params.items():
            lo, hi = h.range_of(p)
            assert lo <= v <= hi, (h.name, p, v)
    f_s = {h.terrain: h.params.get("f_s") for h in clf.hypotheses_ if h.kind == "soil"}
    assert f_s["sand"] > f_s["mud"] > f_s["gravel"] + 0.05  # distinct, as the priors
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=2)
    assert (clf.predict(test) == test["label"]).mean() > 0.75
    assert np.allclose(clf.predict_proba(test).sum(axis=1), 1.0)


def test_zero_shot_uses_no_label_to_fit():
    """calibrate=False: literature parameters, uniform class prior; the labels only name
    the classes (and the rigid reference that calibrates the vehicle)."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=3)
    clf = PhysicsHypothesisClassifier(VEHICLE, calibrate=False).fit(train)
    for h in clf.hypotheses_:
        assert h.params == BANK[h.name].params
    assert np.allclose(np.exp(clf.log_prior_), 0.25)
    soil = (train["label"] != "asphalt").to_numpy()
    shuffled = train.copy()
    shuffled.loc[soil, "label"] = np.random.default_rng(0).permutation(train["label"][soil])
    other = PhysicsHypothesisClassifier(VEHICLE, calibrate=False).fit(shuffled)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=4)
    np.testing.assert_allclose(other.predict_proba(test), clf.predict_proba(test))


def test_payload_is_an_operating_point_not_a_terrain():
    """Fitted on light runs, the model explains heavy ones through the load: the heavy
    windows keep their class (the Bekker and running-gear terms scale with W)."""
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=5, payload=(0, 2))
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=6, payload=(15, 20))
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    assert (clf.predict(test) == test["label"]).mean() > 0.75
    blind = (clf.predict(test.drop(columns="payload_kg")) == test["label"]).mean()
    assert blind < (clf.predict(test) == test["label"]).mean()


def test_estimates_carry_sigma_and_follow_the_load():
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=7)
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    test = physics_table([(f"t{i}", LABELS[i % 4]) for i in range(8)], seed=8)
    est = clf.estimate(test)
    for q in ("mu_r", "mu_ground", "c_kpa", "phi_deg", "k_phi", "dp_w"):
        assert q in est.columns and f"{q}_sigma" in est.columns
    assert (est["mu_r_sigma"] > 0).all() and (est["dp_w_sigma"] > 0).all()
    soil = test["label"].isin(["gravel", "mud", "sand"]).to_numpy()
    assert est.loc[soil, "phi_deg"].notna().mean() > 0.8
    assert est.loc[~soil, "p_rigid"].mean() > 0.5
    # sand costs more than asphalt, per window and per run
    by = est.groupby(test["label"])["mu_ground"].mean()
    assert by["sand"] > by["mud"] > by["asphalt"]
    runs = clf.estimate_runs(test)
    assert set(runs["recording"]) == set(test["recording"])
    assert (
        runs["label"].to_numpy()
        == test.groupby("recording")["label"].first()[runs["recording"]].to_numpy()
    ).mean() > 0.8
    sand = runs[runs["label"] == "sand"]
    lo, hi = BANK["sand"].range_of("phi_deg")
    assert ((sand["phi_deg"] >= lo) & (sand["phi_deg"] <= hi)).all()
    assert (sand["phi_deg_sigma"] > 0).all()


def test_bekker_removed_is_the_rigid_ablation():
    h = tm.as_rigid(BANK["sand"])
    assert h.kind == "rigid" and h.terrain == "sand"
    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=9)
    clf = PhysicsHypothesisClassifier(VEHICLE, soil_model="rigid").fit(train)
    assert {h.kind for h in clf.hypotheses_} == {"rigid"}
    with pytest.raises(ValueError, match="soil_model"):
        PhysicsHypothesisClassifier(VEHICLE, soil_model="magic").fit(train)


def test_recursive_posterior_follows_a_terrain_switch():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(LABELS * 3)], seed=3)
    clf = PhysicsHypothesisClassifier(VEHICLE, switching_eps=0.05).fit(train)
    a = physics_table([("s", "gravel")], seed=4, windows=15)
    m = physics_table([("s", "mud")], seed=5, windows=15)
    m["t_start"] += a["t_start"].max() + 5.0
    seq = pd.concat([a, m], ignore_index=True).sample(frac=1.0, random_state=0)  # shuffled rows
    labels = pd.Series(clf.predict_sequence(seq), index=seq.index).sort_index()
    assert (labels.iloc[3:15] == "gravel").mean() > 0.9
    assert (labels.iloc[19:] == "mud").mean() > 0.9


def test_unknown_label_gets_a_generic_soil_and_missing_inputs_are_refused():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(["asphalt", "mud"] * 2)])
    train.loc[train["label"] == "mud", "label"] = "peat"
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(train)
    assert {h.terrain for h in clf.hypotheses_} == {"asphalt", "peat"}
    with pytest.raises(FeatureError, match="speed_mean"):
        clf.predict(train.drop(columns="speed_mean"))


def test_invalid_windows_only_run_the_prediction_step():
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(LABELS * 2)], seed=8)
    clf = PhysicsHypothesisClassifier(VEHICLE, switching_eps=0.0).fit(train)
    seq = physics_table([("s", "gravel")], seed=9, windows=6)
    seq["valid"] = [True, True, True, False, False, True]
    logpost = np.log(clf.filter_proba(seq))
    assert np.allclose(logpost[3], logpost[2]) and np.allclose(logpost[4], logpost[2])
    assert not np.allclose(logpost[5], logpost[4])


def test_operating_point_uses_track_speed_and_turn_share():
    from tracksense.classifiers.operating_point import V_REF, operating_point

    U = {
        "speed_mean": np.array([V_REF, 0.0, 0.0, 0.3]),
        "yaw_rate_abs_mean": np.array([0.0, 2 * V_REF / B, 0.0, 0.4]),
    }
    s, tau = operating_point(U, VEHICLE)
    assert np.allclose(s[:2], 0.0) and tau[0] == 0.0 and tau[1] == 1.0
    assert s[2] < -10.0  # standstill: floored at the stop speed, far below V_REF
    assert 0.0 < tau[3] < 1.0


def test_sprocket_speed_follows_each_tracks_direction():
    # Driving forwards and backwards (pivot inner track): the track outruns the ground;
    # braking: it lags, r w = V (1 - i).
    s = tm.sprocket_speed(np.array([0.5, -0.5, 0.5]), np.array([10.0, -10.0, -10.0]), 0.2)
    assert np.allclose(s, [0.625, -0.625, 0.4])


def test_grade_costs_current_once_and_internal_resistance_makes_no_slip():
    h = BANK["gravel"]
    g = tm.G * np.sin(0.05)
    U = inputs(np.array([0.75, 0.75, 0.0]), np.array([0.0, 0.0, 0.7]))
    U["pitch_mean"] = np.array([0.0, 0.05, 0.0])
    U["acc_x_mean"] = np.array([0.0, g, 0.0])
    out = tm.forward(h, U, VEHICLE)
    d = VEHICLE.drivetrain
    per_newton = d.sprocket_radius_m / (d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a)
    cur = out["current_mean"][0]
    assert cur[1] - cur[0] == pytest.approx(per_newton * VEHICLE.vehicle.mass_kg * g / 2, rel=0.03)
    lossy = tm.forward(h, U, VEHICLE, tm.RunningGear(f0=0.2))
    assert lossy["mu_r"][0][0] - out["mu_r"][0][0] == pytest.approx(0.1)
    assert lossy["equivalent_track"][0][2] == pytest.approx(out["equivalent_track"][0][2])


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


def test_speed_confounded_column_is_separated_at_equal_speed():
    """A level that grows with speed and differs by class only at equal speed."""
    rng = np.random.default_rng(3)
    parts = []
    for label, offset in (("a", 0.0), ("b", 4.0)):
        for r in range(6):
            V = rng.choice((0.3, 0.9), 30)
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
    assert (clf.predict(table) == table["label"]).mean() > 0.9
    blind = table.head(3).assign(speed_mean=np.nan)
    np.testing.assert_allclose(
        clf.hypothesis_log_likelihood(blind),
        clf.hypothesis_log_likelihood(blind.assign(level_db=np.nan)),
    )


def test_models_of_an_older_version_are_refused_in_one_line():
    from tracksense.classifiers.physics_fit import hypothesis_from_dict

    d = dataclasses.asdict(BANK["asphalt"])
    assert hypothesis_from_dict(d) == BANK["asphalt"]
    with pytest.raises(ModelError, match=r"older version.*f_int"):
        hypothesis_from_dict({**d, "f_int": 0.1})
    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(LABELS)], seed=1)
    clf = PhysicsHypothesisClassifier(VEHICLE, max_nfev=5).fit(train)
    state, arrays, texts = clf._state()
    back = PhysicsHypothesisClassifier(VEHICLE)
    with pytest.raises(ModelError, match="older version"):
        back._restore({k: v for k, v in state.items() if k != "gear"}, arrays, texts)
    # a model saved before the forward model changed: no state version, or an older one
    for old in ({k: v for k, v in state.items() if k != "physics_version"},
                {**state, "physics_version": 2}):  # fmt: skip
        with pytest.raises(ModelError, match=r"older version \(forward model\): retrain"):
            back._restore(old, arrays, texts)
    assert state["physics_version"] >= 3


def test_joint_residual_density_is_the_gaussian_of_the_observed_channels():
    """Identity correlation: the sum of independent channel densities; a correlation: the
    multivariate normal of the observed sub-block (scipy), a NaN channel marginalised."""
    from scipy.stats import multivariate_normal

    from tracksense.classifiers import residual_correlation as rc

    rng = np.random.default_rng(3)
    Z = rng.normal(size=(6, 2, 3))
    S = rng.uniform(0.5, 2.0, size=(6, 2, 3))
    Z[1, :, 2] = np.nan  # channel 2 not measured in window 1
    kind = np.array([0, 0, 1, 1, 0, 1])
    eye = np.tile(np.eye(3), (2, 1, 1))
    indep = np.nansum(-0.5 * (Z**2 + np.log(2 * np.pi * S)), axis=2)
    assert np.allclose(rc.joint_log_density(Z, S, eye, kind), indep)
    R = eye.copy()
    R[0, 0, 1] = R[0, 1, 0] = 0.65
    R[1, 1, 2] = R[1, 2, 1] = -0.3
    L = rc.joint_log_density(Z, S, R, kind)
    for i, h in ((0, 0), (1, 1), (2, 0)):
        obs = np.isfinite(Z[i, h])
        D = np.sqrt(S[i, h, obs])
        cov = R[kind[i]][np.ix_(obs, obs)] * np.outer(D, D)
        ref = multivariate_normal(np.zeros(obs.sum()), cov).logpdf(Z[i, h, obs] * D)
        assert L[i, h] == pytest.approx(ref)  # the density of the raw residual z D


def test_joint_residual_density_of_many_channels():
    """70 channels (the band powers of a wide fundamental band): grouped by observed pattern
    without an integer bitmask (it overflowed at 63); identity correlation = independent sum."""
    from tracksense.classifiers import residual_correlation as rc

    rng = np.random.default_rng(4)
    n, H, F = 9, 3, 70
    Z, S = rng.normal(size=(n, H, F)), rng.uniform(0.5, 2.0, size=(n, H, F))
    Z[2, :, 65] = np.nan  # a pattern that differs only above bit 63
    Z[5, :, 3] = np.nan
    kind = np.arange(n) % 2
    eye = np.tile(np.eye(F), (2, 1, 1))
    indep = np.nansum(-0.5 * (Z**2 + np.log(2 * np.pi * S)), axis=2)
    assert np.allclose(rc.joint_log_density(Z, S, eye, kind), indep)


def test_collinear_scored_columns_fit_and_score_without_a_singular_matrix():
    """Two identical band columns (an import mapping two axes to one source): the
    unshrunk correlation is singular, so its shrinkage is never chosen, and a singular
    correlation (a model file's) still scores every window finitely."""
    from tracksense.classifiers import residual_correlation as rc

    t = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(16)], seed=1)
    t["imu_az_bp_5_10_db"] = np.random.default_rng(0).normal(size=len(t))
    t["imu_ay_bp_5_10_db"] = t["imu_az_bp_5_10_db"]
    clf = PhysicsHypothesisClassifier(VEHICLE).fit(t)
    assert all(np.linalg.eigvalsh(R).min() > 0 for R in clf.resid_corr_)
    assert np.isfinite(clf.predict_proba(t)).all()
    C = np.random.default_rng(1).normal(size=(40, 2))
    C = np.column_stack([C, C[:, 0]])
    assert rc.run_grouped_shrinkage(C, np.arange(40) % 4) > 0.0
    Z = np.random.default_rng(2).normal(size=(5, 1, 2))
    R = np.tile(np.ones((2, 2)), (2, 1, 1))  # rank 1
    ll = rc.joint_log_density(Z, np.ones_like(Z), R, np.zeros(5, int))
    assert np.isfinite(ll).all()


def test_correlated_residuals_are_counted_once_and_saved(tmp_path):
    """Windows whose mu_r and current residuals move together (one run-level load error in
    both): the estimated straight-line correlation is positive, the correlated evidence is
    worth less than independent channels say, and the model file keeps it."""
    from tracksense.classifiers.persistence import load_model, save_model

    train = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(12)], seed=5)
    rng = np.random.default_rng(0)
    shared = rng.normal(size=len(train))  # one error seen by both channels
    train["mu_r"] += 0.03 * shared
    train["current_mean"] += 1.5 * shared
    clf = PhysicsHypothesisClassifier(VEHICLE, residual_correlation=True).fit(train)
    straight = clf.resid_corr_[0]
    assert straight[0, 1] > 0.3  # mu_r x current_mean
    independent = PhysicsHypothesisClassifier(VEHICLE, residual_correlation=False)
    assert np.allclose(independent.fit(train).resid_corr_, np.eye(4))
    Z, S, kind = clf.standardised_residuals(train)
    indep = np.nansum(np.where(np.isfinite(Z), -0.5 * Z**2, 0.0), axis=2)
    both = np.isfinite(Z[:, 0, :2]).all(axis=1) & (kind == 0)
    joint = clf.hypothesis_log_likelihood(train)
    # a hypothesis that misses both channels the same way is penalised less than twice
    far = np.abs(Z[:, :, 0]) * np.abs(Z[:, :, 1]) * (np.sign(Z[:, :, 0]) == np.sign(Z[:, :, 1]))
    i, h = np.unravel_index(np.argmax(np.where(both[:, None], far, -1)), far.shape)
    ln_s = -0.5 * np.nansum(np.log(2 * np.pi * S[i, h]))
    assert joint[i, h] - ln_s > indep[i, h]
    back = load_model(save_model(clf, tmp_path / "m.tsm"))
    assert np.array_equal(back.resid_corr_, clf.resid_corr_)
    assert np.allclose(back.predict_proba(train), clf.predict_proba(train))


def test_turn_correlation_is_estimated_with_more_columns_than_half_its_windows():
    """A wide fundamental band: 42 IMU band powers sharing one error and fewer turn windows
    than twice the columns. The turns' correlation is still estimated (the run-grouped
    shrinkage decides how far to trust it) rather than left independent, which counted
    the shared error 42 times; the held-out turns are scored better for it."""
    from tracksense.features.table import IMU_BANDS_HZ, band_column

    feats = dataclasses.replace(VEHICLE.features, fundamental_band_hz=(0.5, 200.0))
    wide = dataclasses.replace(VEHICLE, features=feats)

    def table(n, seed):
        t = physics_table([(f"r{seed}_{i}", LABELS[i % 4]) for i in range(n)], seed=seed)
        rng = np.random.default_rng(seed)
        offset = t["label"].map({lab: i for i, lab in enumerate(LABELS)}).to_numpy()
        common = rng.normal(size=len(t))
        for axis in ("ax", "ay", "az", "gx", "gy", "gz"):
            for band in IMU_BANDS_HZ:
                noise = 0.5 * rng.normal(size=len(t))
                t[band_column(f"imu_{axis}", band)] = 0.3 * offset + common + noise
        return t

    train, test = table(16, 1), table(24, 9)
    clf = PhysicsHypothesisClassifier(wide).fit(train)
    _, _, kind = clf.standardised_residuals(train)
    assert (kind == 1).sum() < 2 * len(clf.feature_names())
    turn_r = clf.resid_corr_[1]
    assert np.abs(turn_r - np.eye(len(turn_r))).max() > 0.3
    assert np.linalg.eigvalsh(turn_r).min() > 0
    y = test["label"].to_numpy()
    _, _, k = clf.standardised_residuals(test)
    indep = PhysicsHypothesisClassifier(wide, residual_correlation=False).fit(train)
    nll = {}
    for name, m in (("joint", clf), ("independent", indep)):
        p = m.predict_proba(test)[k == 1]
        nll[name] = -np.log(
            np.maximum(p[np.arange(len(p)), np.searchsorted(m.classes_, y[k == 1])], 1e-300)
        ).mean()
    assert nll["joint"] < nll["independent"]


def test_evaluate_fills_the_reports_physical_estimates(tmp_path):
    """`evaluate` of the physics bank adds the out-of-fold estimates per class to the
    metrics, and the report renders them."""
    from tracksense.pipeline.cross_validation import evaluate_table
    from tracksense.pipeline.report import write_report
    from tracksense.pipeline.train import PHYSICS_FEATURES

    table = physics_table([(f"r{i}", LABELS[i % 4]) for i in range(8)], seed=4)
    table["valid"] = True
    table["t_end"] = table["t_start"] + 5.0
    rng = np.random.default_rng(4)
    for c in set(PHYSICS_FEATURES) - set(table.columns):  # columns without a forward model
        table[c] = rng.normal(size=len(table))
    # the estimates, not the calibration: the bank alone (a tenth of the fits)
    kw = {"vehicle": VEHICLE, "gate": False, "calibrated": False}
    m = evaluate_table(table, "physics", cv="run", folds=2, **kw)
    block = m["physics_estimates"]
    assert set(block) == set(LABELS)
    assert block["sand"]["mu_ground"][0] > block["asphalt"]["mu_ground"][0]
    page = write_report(m, tmp_path / "rep").read_text()
    mu, sigma = block["sand"]["mu_ground"]
    assert "Physical estimates" in page and f"{mu:.3f} &plusmn; {sigma:.3f}" in page


def test_priors_reproduce_seed002_turns_and_currents():
    """The bank's literature priors predict seed 002's own measurements of its vehicle at
    the paper's operating points: table 1's equivalent track in the 45 deg/s pivot within
    2 cm (its K, c, phi, i0 and mu_t were updated on it, soil_priors) and table 2's mean
    current over asphalt at 0.75 m/s within 0.15 A (f_s: the excess over asphalt on top of
    asphalt's own f_r). Mutation (classifiers/terramechanics.py ``_steady``, 2026-12-16):
    ``i_o = i_i = np.zeros_like(W_n)`` (no thrust law) or ``M_r = np.zeros_like(W_n)`` (no
    turning moment) -> B_s is about the gauge (0.95-1.0 m) and this fails; f_s without
    asphalt's f_r (the bank before) -> every soil's current is 0.5 A short and it fails."""
    V, w = soil_priors.SEED002_TURN
    table2 = {"sand": 26.17, "gravel": 21.77, "mud": 24.01, "asphalt": 21.23}
    gear = tm.RunningGear(f0=0.1, f1=0.05)
    straight = {
        n: tm.forward(BANK[n], inputs(0.75, 0.0), VEHICLE, gear)["current_mean"][0][0]
        for n in table2
    }
    for name, b_s in soil_priors.SEED002_EQUIVALENT_TRACK.items():
        got = tm.forward(BANK[name], inputs(V, w), VEHICLE, gear)["equivalent_track"][0][0]
        assert got == pytest.approx(b_s, abs=0.02), name
        h = BANK[name]
        for p, v in h.params.items():  # the update stays inside the literature ranges
            lo, hi = h.range_of(p)
            assert lo <= v <= hi, (name, p)
        excess = straight[name] - straight["asphalt"]
        assert excess == pytest.approx(table2[name] - table2["asphalt"], abs=0.15), name


def test_vibration_peak_in_the_band_is_a_higher_harmonic_at_low_speed():
    """acc_h1_db is the PSD peak in the fundamental band: below band[0] x pitch the first
    harmonic has left the band and the 3rd (table 4: ~10 dB under the 1st) is the peak, so
    the level at 0.25 m/s is the 3rd harmonic's, a chordal amplitude ~ v through the hull
    mode: not the first harmonic 40 dB/decade further down the mode's skirt. At the paper's
    speed it is table 4's first harmonic. Mutation: the old model (first harmonic only,
    ``VIB_ORDERS = (1,)``) predicts asphalt at 0.25 m/s 14 dB lower and this fails; an
    exponent of 0 (no speed law) fails the 0.5 m/s check."""
    from tracksense.classifiers.operating_point import V_REF

    pitch = VEHICLE.tracks.pitch_m
    lo, hi = VEHICLE.features.fundamental_band_hz
    for name in ("asphalt", "sand", "gravel"):
        h = BANK[name]

        def level(v, h=h):
            return tm.harmonic_level(h, 10 * np.log10(v / V_REF), 0.0, VEHICLE)

        assert level(V_REF) == pytest.approx(h.vib_db, abs=0.3)
        v = 0.25
        assert 3 * v / pitch > lo > v / pitch  # the 3rd in the band, the 1st below it
        gain = tm.mode_gain_db(3 * v / pitch, h.vib_fc, h.vib_zeta) - tm.mode_gain_db(
            3 * V_REF / pitch, h.vib_fc, h.vib_zeta
        )
        third = h.vib_db + h.vib_harmonics_db[0] + 20 * np.log10(v / V_REF) + gain
        assert level(v) == pytest.approx(third, abs=0.5), name
        # in the band, the first harmonic: 2 x 10 log10(v) through the mode
        v = 0.5
        gain = tm.mode_gain_db(v / pitch, h.vib_fc, h.vib_zeta) - tm.mode_gain_db(
            V_REF / pitch, h.vib_fc, h.vib_zeta
        )
        assert level(v) == pytest.approx(h.vib_db + 20 * np.log10(v / V_REF) + gain, abs=0.5)
    assert hi * pitch > V_REF  # the paper's speed keeps its first harmonic in the band


def test_wheeled_bank_keeps_tyre_priors_and_a_single_vibration_line():
    """Seed 002's tables 1 and 4 measured a rubber track (its skid on asphalt, its links'
    harmonics): a wheeled bank keeps Wong's tyre values on asphalt and scores the first
    lug-pass line only, through the hull mode down to any speed."""
    wheeled = {h.name: h for h in soil_priors.literature_hypotheses("wheeled")}
    assert (wheeled["asphalt"].params["i0"], wheeled["asphalt"].params["mu_t"]) == (0.1, 0.7)
    assert BANK["asphalt"].params["mu_t"] != 0.7  # the tracked bank was updated on table 1
    h = wheeled["sand"]
    pitch = VEHICLE.tracks.pitch_m
    v = np.array([0.1, 0.25, 0.5])
    s = 10 * np.log10(v / 0.75)
    gain = tm.mode_gain_db(v / pitch, h.vib_fc, h.vib_zeta) - tm.mode_gain_db(
        0.75 / pitch, h.vib_fc, h.vib_zeta
    )
    got = tm.harmonic_level(h, s, np.zeros_like(s), VEHICLE)
    np.testing.assert_allclose(got, h.vib_db + 2.0 * s + gain, atol=1e-6)
