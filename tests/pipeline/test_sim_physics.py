"""Physics core of the simulator: calibration against Galati & Reina 2019, determinism,
schedules and sensor conventions.

The estimators here are deliberately simple (phase labels from the ground truth pick the
segments); the real feature extractor is tested elsewhere.
"""

from __future__ import annotations

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.errors import ConfigError
from tracksense.pipeline.simulate import scenario as sc
from tracksense.pipeline.simulate import terrain as tm
from tracksense.pipeline.simulate.dynamics import simulate_run
from tracksense.pipeline.simulate.world import HIDDEN, SimulatedRun

PAPER_TERRAINS = ("sand", "gravel", "mud", "asphalt")  # the column order of the paper's tables
SEEDS = range(8)
RUN_S = 56.0  # paper scenario: stop, 40 s straight, stop, 10 s turn, stop
VIB_SEEDS = range(100, 124)  # vibration levels vary a lot from run to run: more runs
VIB_RUN_S = 32.0  # stop, then 30 s straight: two 10 s windows after the transient

# Reference values: Galati & Reina 2019 (digest, from the repo root:
# ../shared/reference/galati-reina-2019.md)
PAPER_EQ_TRACK_M = {"sand": 1.269, "gravel": 1.252, "mud": 1.329, "asphalt": 1.159}  # Table 1
PAPER_CURRENT_A = {"sand": 26.17, "gravel": 21.77, "mud": 24.01, "asphalt": 21.23}  # Table 2
PAPER_HARMONIC_HZ = {  # Table 4, harmonics 1, 3, 5, 7
    "sand": (10.6, 30.06, 50.05, 70.04),
    "gravel": (9.997, 29.99, 49.98, 69.98),
    "mud": (7.316, 29.89, 49.87, 69.85),
    "asphalt": (10.29, 29.74, 49.72, 70.29),
}
PAPER_HARMONIC_DB = {  # Table 4, PSD [dB/Hz] of harmonics 1, 3, 5, 7
    "sand": (10.37, 2.637, -0.108, -1.179),
    "gravel": (1.797, -7.605, -11.63, -13.68),
    "mud": (-6.794, -18.29, -21.78, -23.61),
    "asphalt": (10.67, -0.778, -1.494, -4.079),
}


@pytest.fixture(scope="module")
def config():
    return load_vehicle_config()


@pytest.fixture(scope="module")
def runs(config) -> dict[str, list[SimulatedRun]]:
    return {t: [simulate_run(config, t, RUN_S, seed=s) for s in SEEDS] for t in PAPER_TERRAINS}


@pytest.fixture(scope="module")
def straight_runs(config) -> dict[str, list[SimulatedRun]]:
    return {
        t: [simulate_run(config, t, VIB_RUN_S, seed=s) for s in VIB_SEEDS] for t in PAPER_TERRAINS
    }


def _segments(run: SimulatedRun, kind: str) -> list[tuple[float, float]]:
    """(start, end) [s] of the scheduled segments of one kind, clipped to the run."""
    out, t0 = [], 0.0
    end = run.motor_t_s[-1]
    for k, d, _, _ in run.params["segments"]:
        if k == kind and t0 < end:
            out.append((t0, min(t0 + d, end)))
        t0 += d
    return out


def straight_current(run: SimulatedRun, *, settle_s: float = 10.0) -> float:
    """Mean of L and R current over the steady part of the straight segments."""
    t = run.motor_t_s
    m = np.zeros(t.size, bool)
    for a, b in _segments(run, sc.STRAIGHT):
        m |= (t > a + settle_s) & (t < b)
    return float(np.mean(0.5 * (run.current_left[m] + run.current_right[m])))


def equivalent_track(run: SimulatedRun, radius_m: float, *, settle_s: float = 2.0) -> float:
    """Median of dV / w_z over the steady part of the turns (gyro z, sprocket speed x r)."""
    t = run.motor_t_s
    m = np.zeros(t.size, bool)
    for a, b in _segments(run, sc.TURN):
        m |= (t > a + settle_s) & (t < b - 0.5)
    dv = (run.sprocket_speed_right[m] - run.sprocket_speed_left[m]) * radius_m
    wz = np.interp(t[m], run.imu_t_s, run.gyro[:, 2])
    return float(np.median(dv / wz))


def harmonic_peaks(run: SimulatedRun, config, *, window_s: float = 10.0):
    """Welch PSD of acc z over 10 s straight windows; peak (Hz, dB/Hz) per odd harmonic."""
    from scipy import signal

    fs = config.sensors.imu_rate_hz
    f0 = sc.PAPER_SPEED_M_S / config.tracks.pitch_m
    bands = [config.features.fundamental_band_hz] + [(k * f0 - 3, k * f0 + 3) for k in (3, 5, 7)]
    t = run.imu_t_s
    out = []
    for a, b in _segments(run, sc.STRAIGHT):
        start = a + 10.0  # skip the speed transient
        while start + window_s <= b:
            m = (t >= start) & (t < start + window_s)
            f, p = signal.welch(run.acc[m, 2], fs=fs, nperseg=int(4 * fs))
            row = []
            for lo, hi in bands:
                band = (f >= lo) & (f <= hi)
                j = int(np.argmax(p[band]))
                row.append((f[band][j], 10 * np.log10(p[band][j])))
            out.append(row)
            start += window_s
    return np.array(out)  # (windows, 4 harmonics, [Hz, dB])


@pytest.mark.parametrize("terrain", PAPER_TERRAINS)
def test_straight_current_matches_table2(runs, terrain):
    mean = np.mean([straight_current(r) for r in runs[terrain]])
    assert mean == pytest.approx(PAPER_CURRENT_A[terrain], rel=0.05)


@pytest.mark.parametrize("terrain", PAPER_TERRAINS)
def test_equivalent_track_matches_table1(runs, config, terrain):
    r = config.drivetrain.sprocket_radius_m
    mean = np.mean([equivalent_track(run, r) for run in runs[terrain]])
    assert mean == pytest.approx(PAPER_EQ_TRACK_M[terrain], rel=0.03)


def test_current_ordering_and_equivalent_track_above_gauge(runs, config):
    current = {t: np.mean([straight_current(r) for r in runs[t]]) for t in PAPER_TERRAINS}
    # Table 2 order; gravel and asphalt differ by only 0.5 A, less than the run-to-run spread
    assert current["sand"] > current["mud"] > max(current["gravel"], current["asphalt"])
    truth = {
        t: np.nanmedian(np.concatenate([r.true_equivalent_track for r in runs[t]]))
        for t in PAPER_TERRAINS
    }
    assert min(truth.values()) > config.vehicle.gauge_m
    assert truth["asphalt"] < truth["gravel"] < truth["sand"] < truth["mud"]


def test_measured_equivalent_track_matches_the_truth(runs, config):
    """dV / w_z from the sensors (speed noise, gyro bias) recovers the simulator's B_s."""
    r = config.drivetrain.sprocket_radius_m
    for terrain in PAPER_TERRAINS:
        for run in runs[terrain][:3]:
            truth = np.nanmedian(run.true_equivalent_track)
            assert equivalent_track(run, r) == pytest.approx(truth, rel=0.02)


@pytest.mark.parametrize("terrain", PAPER_TERRAINS)
def test_vertical_harmonic_frequencies_match_table4(straight_runs, config, terrain):
    peaks = np.concatenate([harmonic_peaks(r, config) for r in straight_runs[terrain]])
    freqs = np.median(peaks[:, :, 0], axis=0)
    np.testing.assert_allclose(freqs, PAPER_HARMONIC_HZ[terrain], atol=0.5)


def test_vertical_harmonic_levels_follow_table4(straight_runs, config):
    sim = np.array(
        [
            np.concatenate([harmonic_peaks(r, config) for r in straight_runs[t]])[:, :, 1].mean(0)
            for t in PAPER_TERRAINS
        ]
    )
    paper = np.array([PAPER_HARMONIC_DB[t] for t in PAPER_TERRAINS])
    # the same trend: levels fall with the harmonic order, and mud < gravel < sand, asphalt
    assert np.all(np.diff(sim, axis=1) < 0)
    for k in range(4):
        col = dict(zip(PAPER_TERRAINS, sim[:, k], strict=True))
        assert col["mud"] < col["gravel"] < min(col["sand"], col["asphalt"])
    # and roughly the same levels (Welch, 4 s Hann segments)
    np.testing.assert_allclose(sim, paper, atol=4.0)


def test_current_follows_the_motor_model(runs, config):
    """I = I0 + T_s / (eta N k_t): inverting it recovers the true motion resistance.

    With the run's temperature the inversion is exact (up to noise and stone impacts);
    with the config's I0 and k_t alone (what a classifier knows) it is biased by it.
    """
    dt = config.drivetrain
    for terrain in PAPER_TERRAINS:
        for run in runs[terrain][:3]:
            t = run.motor_t_s
            (a, b), *_ = _segments(run, sc.STRAIGHT)
            m = (t > a + 10) & (t < b)
            d_temp = run.params["temperature_c"] - HIDDEN.temp_ref_c
            i0 = dt.no_load_current_a * (1 + HIDDEN.i0_per_c * d_temp)
            kt = dt.torque_constant_nm_per_a * (1 + HIDDEN.kt_per_c * d_temp)
            current = run.current_left[m] + run.current_right[m]
            force = (current - 2 * i0) * dt.efficiency * dt.gear_ratio * kt / dt.sprocket_radius_m
            mu = np.mean(force) / (run.params["mass_kg"] * 9.80665)
            assert mu == pytest.approx(np.nanmean(run.true_mu_r[m]), rel=0.04)


def test_same_seed_is_identical_and_seed_or_terrain_changes_it(config):
    a = simulate_run(config, "gravel", 20.0, seed=7)
    b = simulate_run(config, "gravel", 20.0, seed=7)
    for name, value in vars(a).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, getattr(b, name), err_msg=name)
    assert a.params == b.params
    c = simulate_run(config, "gravel", 20.0, seed=8)
    d = simulate_run(config, "sand", 20.0, seed=7)
    assert not np.array_equal(a.current_left, c.current_left)
    assert not np.array_equal(a.acc, d.acc)


def test_terrain_schedule_labels_and_response(config):
    schedule = [("asphalt", 56.0), ("sand", 56.0)]
    run = simulate_run(config, schedule, 112.0, seed=3)
    t = run.motor_t_s
    assert set(run.label[t < 55.0]) == {"asphalt"}
    assert set(run.label[t > 57.0]) == {"sand"}
    assert run.params["terrains"] == ["asphalt", "sand"]
    steady = [(a + 10, b) for a, b in _segments(run, sc.STRAIGHT) if b > a + 15]
    means = [np.mean(run.current_left[(t > a) & (t < b)]) for a, b in steady]
    labels = [run.label[(t > a) & (t < b)][0] for a, b in steady]
    assert labels[:2] == ["asphalt", "sand"]
    assert means[1] > means[0] + 2.0  # sand needs clearly more current than asphalt


def test_terrain_change_crosses_over_the_contact_length(config):
    # mid-straight at 0.75 m/s: the contact patch takes L / v (~0.8 s) to enter the sand,
    # so the current rises over that time, not in one sample (a window ending at the
    # change would otherwise hold a one-sample step: a current skew of 5-9)
    run = simulate_run(config, [("asphalt", 20.0), ("sand", 20.0)], 40.0, seed=3)
    t, cur = run.motor_t_s, run.current_left
    asphalt = np.mean(cur[(t > 15.0) & (t < 20.0)])
    sand = np.mean(cur[(t > 25.0) & (t < 35.0)])
    step = sand - asphalt
    assert step > 2.0
    crossing = config.tracks.contact_length_m / sc.PAPER_SPEED_M_S
    first = np.mean(cur[(t >= 20.0) & (t < 20.0 + 0.1 * crossing)])
    assert first < asphalt + 0.25 * step
    after = np.mean(cur[(t > 20.0 + 1.5 * crossing) & (t < 25.0)])
    assert after == pytest.approx(sand, abs=0.15 * step)
    assert set(run.label[t < 20.0]) == {"asphalt"} and set(run.label[t >= 20.0]) == {"sand"}


def test_crossing_weights_ramp_over_the_length_and_stay_pure_before_a_change():
    tidx = np.array([0] * 5 + [1] * 10 + [0] * 2 + [2] * 3, dtype=np.int16)
    travel = 0.1 * np.arange(tidx.size)
    w = sc.crossing_weights(tidx, 3, travel, 0.3)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    np.testing.assert_array_equal(w[:, :5], [[1.0] * 5, [0.0] * 5, [0.0] * 5])
    np.testing.assert_allclose(w[1, 5:9], [1 / 3, 2 / 3, 1.0, 1.0])
    # a change inside a crossing starts from its mix: 0 came back for 2 samples only
    np.testing.assert_allclose(w[0, 15:17], [1 / 3, 2 / 3])
    np.testing.assert_allclose(w[:, 17], [2 / 3 * 2 / 3, 1 / 3 * 2 / 3, 1 / 3])
    np.testing.assert_array_equal(sc.crossing_weights(tidx[:5], 1, travel[:5], 0.3), 1.0)


def test_bad_terrain_scenario_or_schedule_raise_config_error(config):
    with pytest.raises(ConfigError, match="unknown terrain"):
        simulate_run(config, "ice", 10.0, seed=0)
    with pytest.raises(ConfigError, match="unknown scenario"):
        simulate_run(config, "sand", 10.0, seed=0, scenario="drift")
    with pytest.raises(ConfigError, match="terrain schedule"):
        simulate_run(config, [("sand", -1.0)], 10.0, seed=0)


def test_random_scenario_has_turns_both_ways_and_stops(config):
    run = simulate_run(config, "asphalt", 180.0, seed=11, scenario="random")
    kinds = {k for k, *_ in run.params["segments"]}
    assert kinds == {sc.STOP, sc.STRAIGHT, sc.TURN}
    turning = run.phase == sc.TURN
    assert run.true_yaw_rate[turning].max() > 0.2 > -0.2 > run.true_yaw_rate[turning].min()
    still = run.phase == sc.STOP
    assert np.median(np.abs(run.sprocket_speed_left[still])) < 0.05


def test_sensor_conventions(config):
    run = simulate_run(config, "mud", 30.0, seed=5)
    fm, fi = config.sensors.motor_rate_hz, config.sensors.imu_rate_hz
    assert run.motor_t_ns.size == round(30.0 * fm) and run.imu_t_ns.size == round(30.0 * fi)
    assert np.all(np.diff(run.motor_t_ns) > 0) and run.motor_t_ns.dtype == np.int64
    # encoders: uint16 counts whose wrapped differences integrate the sprocket speed
    assert run.encoder_left.dtype == np.uint16
    steps = np.diff(run.encoder_left.astype(np.int64))
    steps = (steps + 32768) % 65536 - 32768
    rev = steps.sum() / config.drivetrain.encoder_counts_per_rev
    angle = np.sum(run.sprocket_speed_left[:-1]) / fm / (2 * np.pi)
    assert rev == pytest.approx(angle, rel=0.02)
    # currents quantised to 0.01 A
    np.testing.assert_allclose(run.current_left * 100, np.round(run.current_left * 100), atol=1e-6)
    # IMU: gravity on +z at rest, counters, 0.1 ms fine time, unit quaternions
    rest = run.imu_t_s < 1.0
    assert np.mean(run.acc[rest, 2]) == pytest.approx(9.81, abs=0.05)
    assert np.all(np.diff(run.sample_time_fine.astype(np.int64)) == round(1e4 / fi))
    assert run.packet_counter.dtype == np.uint16
    np.testing.assert_allclose(np.linalg.norm(run.quaternion, axis=1), 1.0, atol=1e-9)
    assert run.voltage.max() < 1.1 * config.drivetrain.nominal_voltage_v * 1.08


# --- terrain models -------------------------------------------------------------------


def test_compaction_resistance_is_the_work_of_sinkage(config):
    """Bekker: R_c = b * integral_0^z p dz, with p = (k_c/b + k_phi) z^n."""
    b, length = config.tracks.width_m, config.tracks.contact_length_m
    load = 0.5 * config.vehicle.weight_n
    for name in ("sand", "mud", "gravel"):
        mdl = tm.get_terrain(name)
        z = tm.sinkage(load, mdl, width_m=b, length_m=length)
        k = mdl.k_c / b + mdl.k_phi
        work = b * k * z ** (mdl.n + 1) / (mdl.n + 1)
        rc = tm.compaction_resistance(load, mdl, width_m=b, length_m=length)
        assert rc == pytest.approx(work, rel=1e-9)
    assert (
        tm.compaction_resistance(load, tm.get_terrain("asphalt"), width_m=b, length_m=length) == 0
    )


def test_slip_for_thrust_inverts_the_thrust_law_and_grows_with_side_sliding(config):
    b, length = config.tracks.width_m, config.tracks.contact_length_m
    load = 0.5 * config.vehicle.weight_n
    rng = np.random.default_rng(0)
    for name in PAPER_TERRAINS:
        mdl = tm.get_terrain(name)
        fmax = tm.max_thrust(load, mdl, width_m=b, length_m=length)
        force = rng.uniform(0.05, 0.6, 50) * fmax
        kw = {"width_m": b, "length_m": length, "track_speed": 0.4}
        slip = tm.slip_for_thrust(force, load, mdl, lateral_speed=0.0, **kw)
        back = tm.skid_thrust(slip, load, mdl, lateral_speed=0.0, **kw)
        np.testing.assert_allclose(back, force, rtol=1e-6)
        turning = tm.slip_for_thrust(force, load, mdl, lateral_speed=0.12, **kw)
        assert np.all(turning > slip)


def test_iso8608_profile_has_the_class_psd():
    from scipy import signal

    dx = 0.005
    d = np.arange(0, 400.0, dx)
    z = tm.iso8608_profile(d, "C", np.random.default_rng(1), dx_m=dx)
    n, g = signal.welch(z, fs=1 / dx, nperseg=8192)
    band = (n > 0.5) & (n < 5.0)
    slope, _ = np.polyfit(np.log10(n[band]), np.log10(g[band]), 1)
    assert slope == pytest.approx(-2.0, abs=0.15)  # waviness w = 2
    level = np.mean(g[band] * (n[band] / tm.ISO8608_N0) ** 2)  # G_d(n0) [m^3]
    assert 10 * np.log10(level / tm.ISO8608_GD0["C"]) == pytest.approx(0.0, abs=1.0)
