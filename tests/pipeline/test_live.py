"""Live classification: the simulated vehicle over a real virtual CAN bus and a real pty,
degraded modes, the TerrainStatus frame, the recording, and replay == offline extract."""

from __future__ import annotations

import itertools
import json
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest
from campaign_tables import shared_campaign_table
from evaluate_filter import evaluate_filter

W, H = 4.0, 2.0  # short windows keep the runs short; the model is trained on the same
SPEED = 10.0
SETTLE_S = W + 2 * H  # one window + two hops after a terrain change


@pytest.fixture(scope="module")
def training_table(tmp_path_factory):
    """Valid windows of a small simulated campaign (4 runs of 56 s per terrain)."""
    # 56 s runs hold every motion of the paper scenario (stop, straight, stop, turn)
    return shared_campaign_table(
        tmp_path_factory,
        runs_per_terrain=4, duration_s=56, seed=3, window_s=W, hop_s=H, workers=2,
    )  # fmt: skip


@pytest.fixture(scope="module")
def model_path(tmp_path_factory, training_table):
    """A small gbm trained on the campaign, saved as .tsm."""
    from threadpoolctl import threadpool_limits

    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.features.table import FEATURE_COLUMNS

    table = training_table
    folder = tmp_path_factory.mktemp("model")
    # features that are never finite on 4 s windows (no turn long enough) are left out
    cols = [c for c in FEATURE_COLUMNS if np.isfinite(table[c].to_numpy(float)).any()]
    with threadpool_limits(1):  # OpenMP threads crawl on a busy machine; one is enough here
        model = GradientBoostingReference(features=cols, max_iter=30).fit(table, table["label"])
    return save_model(model, folder / "gbm.tsm")


@pytest.fixture(scope="module")
def model(model_path):
    from tracksense.classifiers.persistence import load_model

    return load_model(model_path)


def _live(vehicle, model, schedule, *, writer=None, speed=SPEED):
    from tracksense.pipeline.live import LiveSim
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H, speed=speed)
    sim = LiveSim(vehicle, schedule, speed=speed, seed=11)
    runner = LiveRunner(clf, vehicle, *sim.drivers(), writer=writer, speed=speed)
    return clf, sim, runner


# -- temporal filter -----------------------------------------------------------------------
def test_hmm_filter_smooths_an_outlier_and_holds_the_prior_through_invalid_windows():
    from tracksense.classifiers.temporal import HmmForwardFilter

    f = HmmForwardFilter(["a", "b", "c"], p_stay=0.95)
    for _ in range(5):
        post = f.update([0.8, 0.1, 0.1], True)
    assert post.argmax() == 0
    # one window that votes "b" does not flip a persistent terrain
    post = f.update([0.2, 0.7, 0.1], True)
    assert post.argmax() == 0
    before = f.x_post.copy()
    held = f.update(None, False)
    np.testing.assert_allclose(held, f.F.T @ before)  # prediction only, no evidence
    assert held.argmax() == 0 and held.max() < before.max()
    # sustained evidence for "c" wins
    for _ in range(6):
        post = f.update([0.1, 0.1, 0.8], True)
    assert post.argmax() == 2
    with pytest.raises(ValueError):
        f.update([0.5, 0.5], True)
    with pytest.raises(ValueError):
        HmmForwardFilter(["a", "b"], p_stay=0.0)


def test_persistence_prior_is_set_in_seconds_whatever_the_hop(vehicle, model):
    import dataclasses

    from tracksense.classifiers.temporal import persistence_probability
    from tracksense.pipeline.live_core import LiveClassifier

    # a Poisson terrain process: two hops of h keep the terrain as often as one hop of 2h
    p1 = persistence_probability(hop_s=1.7, dwell_s=60.0)
    assert persistence_probability(hop_s=3.4, dwell_s=60.0) == pytest.approx(p1**2)
    assert p1 == pytest.approx(0.9721, abs=1e-4)
    with pytest.raises(ValueError):
        persistence_probability(hop_s=0.0, dwell_s=60.0)
    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    assert clf.p_stay == pytest.approx(np.exp(-H / vehicle.classification.terrain_dwell_s))
    assert clf.filter.F[0, 0] == pytest.approx(clf.p_stay)
    short = dataclasses.replace(
        vehicle, classification=dataclasses.replace(vehicle.classification, terrain_dwell_s=10.0)
    )
    assert LiveClassifier(model, short, window_s=W, hop_s=H).p_stay < clf.p_stay
    assert LiveClassifier(model, vehicle, window_s=W, hop_s=H, p_stay=0.5).p_stay == 0.5


def test_physics_recursion_streams_the_batch_filter(vehicle, training_table):
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.classifiers.temporal import PhysicsRecursionFilter, make_filter

    model = PhysicsHypothesisClassifier(vehicle=vehicle, calibrate=False)
    model.fit(training_table, training_table["label"])
    f = make_filter(model)
    assert isinstance(f, PhysicsRecursionFilter)
    run = training_table[training_table["recording"] == training_table["recording"].iloc[0]]
    run = run.sort_values("t_start").reset_index(drop=True)
    streamed = np.array([f.update(None, True, row=run.iloc[[i]]) for i in range(len(run))])
    np.testing.assert_allclose(streamed, model.filter_proba(run), rtol=1e-9, atol=1e-12)
    # an invalid window only predicts: the belief relaxes, no evidence enters
    before = streamed[-1]
    held = f.update(None, False)
    assert held.argmax() == before.argmax() and held.max() <= before.max() + 1e-12


def test_live_measures_the_imu_rate_on_its_device_clock(vehicle, model):
    """Serial reads 0.15 s late at the start: the logger's slewed alignment makes most of
    the first host intervals 3/4 long (533 Hz at 400); the device clock carried with each
    block keeps the rate the sensor's."""
    from tracksense.drivers.logger import SLEW_DIVISOR
    from tracksense.pipeline.live_core import STREAM_IMU, STREAM_MOTORS, LiveClassifier

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    fs = vehicle.sensors.imu_rate_hz
    n, step = int(3 * fs), round(1e9 / fs)
    device = np.arange(n, dtype=np.int64) * step
    t_ns = 10**18 + device + np.maximum(150_000_000 - np.arange(n) * (step // SLEW_DIVISOR), 0)
    clf.push_block(STREAM_MOTORS, t_ns[:1].copy(), np.zeros((1, 4)))
    for a in range(0, n, 40):
        clf.push_block(STREAM_IMU, t_ns[a : a + 40], np.zeros((40, 6)), device[a : a + 40])
    clf.finish()
    assert clf.extractor.rates["imu"].hz == pytest.approx(fs)


def test_every_stream_quiet_at_once_waits_a_hop_before_closing_as_at_the_end(vehicle, model):
    """Both streams quiet past their limits is what a starved process sees (data in flight):
    nothing is closed or reported until the quiet lasts a hop more, so that data is not
    late; then the report goes out at once."""
    from tracksense.pipeline.live_core import (
        REASON_STALE_IMU,
        STREAM_IMU,
        STREAM_MOTORS,
        LiveClassifier,
    )

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    t0 = 10**18
    rates = {STREAM_IMU: vehicle.sensors.imu_rate_hz, STREAM_MOTORS: vehicle.sensors.motor_rate_hz}
    width = {STREAM_IMU: 6, STREAM_MOTORS: 4}

    def feed(a_s: float, b_s: float) -> list:
        out = []
        for s, fs in rates.items():
            t = t0 + np.round(np.arange(a_s, b_s, 1.0 / fs) * 1e9).astype(np.int64)
            out += clf.push_block(s, t, np.ones((len(t), width[s])))
        return out

    feed(0.0, 5.0)
    limit = max(clf.stale_ns.values())
    last = max(clf.last_ns.values())
    assert clf.check_stale(last + limit + 1) == [] and clf.counts["stale"] == 0
    feed(5.0, 8.0)  # the data in flight arrives
    assert clf.late_samples == 0
    last = max(clf.last_ns.values())
    out = clf.check_stale(last + limit + clf.hop_ns + 1)
    assert clf.counts["stale"] == 1 and out and out[-1].reason == REASON_STALE_IMU
    assert [d.t for d in out] == sorted(d.t for d in out)


def test_a_stale_report_leaves_the_filter_to_the_windows(vehicle, model):
    """The IMU falls silent while the motors go on (the data stopping): the stale report
    waits for the windows ending before it and says the belief one prediction step on from
    theirs without taking that step (the windows the silence leaves invalid take it); so
    every window decides as replay decides it (replay has no stale report)."""
    from tracksense.pipeline.live_core import (
        REASON_OK,
        REASON_STALE_IMU,
        STREAM_IMU,
        STREAM_MOTORS,
        LiveClassifier,
    )

    t0 = 10**18
    rates = {STREAM_IMU: vehicle.sensors.imu_rate_hz, STREAM_MOTORS: vehicle.sensors.motor_rate_hz}
    width = {STREAM_IMU: 6, STREAM_MOTORS: 4}
    rng = np.random.default_rng(3)

    def blocks(stream: str, a_s: float, b_s: float) -> tuple[np.ndarray, np.ndarray]:
        t = t0 + np.round(np.arange(a_s, b_s, 1.0 / rates[stream]) * 1e9).astype(np.int64)
        return t, rng.normal(1.0, 0.1, (len(t), width[stream]))

    data = [(STREAM_IMU, *blocks(STREAM_IMU, 0.0, 12.0))]
    data += [(STREAM_MOTORS, *blocks(STREAM_MOTORS, 0.0, 14.0))]
    live, replay = (LiveClassifier(model, vehicle, window_s=W, hop_s=H) for _ in range(2))
    got: dict[str, list] = {"live": [], "replay": []}
    for name, clf in (("live", live), ("replay", replay)):
        for stream, t, d in data:
            for a in range(0, len(t), 50):
                got[name] += clf.push_block(stream, t[a : a + 50], d[a : a + 50])
    imu_last = int(data[0][1][-1])
    got["live"] += live.check_stale(imu_last + live.stale_ns[STREAM_IMU] + 1)
    got["live"] += live.finish()
    got["replay"] += replay.finish()
    windows = [d for d in got["live"] if d.reason != REASON_STALE_IMU]
    (report,) = [d for d in got["live"] if d.reason == REASON_STALE_IMU]
    assert [d.t for d in got["live"]] == sorted(d.t for d in got["live"])
    assert len(windows) == len(got["replay"]) and any(d.reason == REASON_OK for d in windows)
    for a, b in zip(windows, got["replay"], strict=True):
        assert (a.t, a.label, a.reason) == (b.t, b.label, b.reason)
        assert a.probabilities == pytest.approx(b.probabilities, rel=1e-12, abs=1e-15)
    # the report: one prediction step on from the window before it, the next (invalid,
    # the IMU silent) window the same step taken
    after = next(d for d in windows if d.t > report.t)
    assert not after.valid
    assert report.probabilities == pytest.approx(after.probabilities, rel=1e-12, abs=1e-15)


def test_stale_reports_of_a_long_silence_relax_as_replays_windows_would(vehicle, model):
    """Every stream silent for several hops: no window closes meanwhile, yet each report
    says the belief replay's filter holds by its time (a prediction step per window end
    passed), so successive reports relax toward the prior, not repeat one value."""
    from tracksense.pipeline.live_core import REASON_STALE_IMU, LiveClassifier

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    t0, rng = 10**18, np.random.default_rng(4)
    for stream, fs, width in (
        ("imu", vehicle.sensors.imu_rate_hz, 6),
        ("motors", vehicle.sensors.motor_rate_hz, 4),
    ):
        t = t0 + np.round(np.arange(0.0, 12.0, 1.0 / fs) * 1e9).astype(np.int64)
        clf.push_block(stream, t, rng.normal(1.0, 0.1, (len(t), width)))
    last = max(clf.last_ns.values())
    start = last + max(clf.stale_ns.values()) + clf.hop_ns + 1
    reports = [
        d
        for k in range(4)
        for d in clf.check_stale(start + k * clf.hop_ns)
        if d.reason == REASON_STALE_IMU
    ]
    assert len(reports) == 4
    top = [max(d.probabilities.values()) for d in reports]
    assert all(b < a for a, b in itertools.pairwise(top)), top


def test_parse_schedule():
    from tracksense.errors import UsageError
    from tracksense.pipeline.live import parse_schedule

    assert parse_schedule("asphalt:60,gravel:2.5") == [("asphalt", 60.0), ("gravel", 2.5)]
    for bad in ("asphalt", "asphalt:", "asphalt:-1", ":3", "a:1,,b:2", "a:2_0", "a:\uff12"):
        with pytest.raises(UsageError):
            parse_schedule(bad)


# -- on the simulated vehicle -----------------------------------------------------------------
def test_live_sim_schedule_status_frames_and_recording(vehicle, model, tmp_path):
    import can

    from tracksense.drivers.can_bus import decode_terrain_status, load_dbc
    from tracksense.drivers.logger import open_recording
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.drivers.samples import CanFrame

    schedule = [("asphalt", 16.0), ("gravel", 16.0), ("mud", 16.0), ("sand", 16.0)]
    out = tmp_path / "live.mcap"
    writer = open_recording(str(out), vehicle)
    clf, sim, runner = _live(vehicle, model, schedule, writer=writer)
    rows: list[dict] = []
    clf.row_sink = rows.append
    listener = can.Bus(interface="virtual", channel=sim.channel)
    frames: list[can.Message] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            msg = listener.recv(0.05)
            if msg is not None and msg.arbitration_id == 0x200:
                frames.append(msg)

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    before = sys.getswitchinterval()
    try:
        runner.start()
        # decisions must not wait out Python's 5 ms GIL hand-over behind a reader thread
        assert sys.getswitchinterval() == pytest.approx(0.001)
        sim.start()
        sim.wait(runner, timeout_s=60)
    finally:
        summary = runner.stop()  # also on a failure: no threads left for later tests
        sim.close()
        time.sleep(0.1)
        stop.set()
        thread.join()
        listener.shutdown()
    assert sys.getswitchinterval() == before  # restored for the rest of the process

    # the loop kept up at 10x: nothing dropped anywhere
    assert all(v == 0 for v in summary["drops"].values()), summary
    # windows closed on the last sample before their end where the streams' spacing allows
    # (close_early, the runner's default): none left a sample out, the rows are offline's
    assert clf.extractor.close_early == {"imu", "motors"} and summary["late_samples"] == 0
    _assert_rows_equal_offline(rows, out)
    windows = [d for d in runner.decisions if np.isfinite(d.t_end)]
    assert all(d.valid for d in windows), [(d.t, d.reason, d.detail) for d in windows]
    start = 0.0
    for terrain, seconds in schedule:
        settled = [d.label for d in windows if start + SETTLE_S <= d.t_end <= start + seconds]
        assert len(settled) >= 4, terrain
        # a small model on a few runs: most, not all, settled decisions are right
        assert settled.count(terrain) >= 0.75 * len(settled), (terrain, settled)
        assert settled[-1] == terrain, (terrain, settled)
        start += seconds

    # every decision went out as a TerrainStatus frame the DBC decodes
    db = load_dbc(vehicle.dbc_path())
    decisions = list(runner.decisions)
    assert len(frames) == len(decisions)
    for i, (msg, d) in enumerate(zip(frames, decisions, strict=True)):
        status = decode_terrain_status(
            db, CanFrame(0, msg.arbitration_id, bytes(msg.data), msg.is_extended_id)
        )
        assert status.counter == i % 16
        assert status.valid == d.valid
        expected_id = clf.classes.index(d.label) if d.valid else 255
        assert status.class_id == expected_id
        assert status.confidence == pytest.approx(d.confidence, abs=0.004)
        reason = db.get_message_by_name("TerrainStatus").get_signal_by_name("Reason")
        assert reason.choices[status.reason] == d.reason

    # the recording holds raw, decoded and the classifier output
    rec = read_recording(out)
    assert len(rec.imu) > 0 and len(rec.motors) > 0
    assert len(rec.classifications) == len(decisions)
    assert list(rec.classifications["label"]) == [d.label for d in decisions]
    assert list(rec.classifications["reason"]) == [d.reason for d in decisions]


def test_live_degrades_on_a_dead_stream_and_recovers(vehicle, model):
    from tracksense.pipeline.live_core import REASON_STALE_IMU, REASON_STALE_MOTORS, UNKNOWN

    # at half the usual pace: the stale report must come within an outage of 0.8 s of wall
    # time at 10x, which a starved thread on a busy 2-core machine once missed (1.6 s now)
    clf, sim, runner = _live(vehicle, model, [("gravel", 46.0)], speed=SPEED / 2)
    marks: dict[str, float] = {}

    def data_time() -> float:
        assert clf.t0_ns is not None
        return (runner.clock.now() - clf.t0_ns) / 1e9

    def at(t_data: float) -> None:  # sleep until the run reaches data time t_data
        deadline = time.monotonic() + 300  # a failed runner fails the test, never hangs it
        while clf.t0_ns is None or data_time() < t_data:
            assert not runner.failed and time.monotonic() < deadline, "the run stopped"
            time.sleep(0.01)

    try:
        runner.start()
        sim.start()
        for name, event, t_off, t_on in (
            ("imu", sim.vehicle.imu_enabled, 10.0, 18.0),
            ("motors", sim.vehicle.can_enabled, 26.0, 34.0),
        ):
            at(t_off)
            event.clear()
            marks[f"{name}_off"] = data_time()
            at(t_on)
            event.set()
            marks[f"{name}_on"] = data_time()
        sim.wait(runner, timeout_s=30)
        runner.stop()
    finally:
        sim.close()

    ds = list(runner.decisions)
    # in time order: the windows a silent stream held open close before its stale report
    times = [d.t for d in ds]
    assert times == sorted(times), " ".join(f"{d.t:.2f}:{d.reason}" for d in ds)
    # samples in flight when their stream was closed are left out and counted: a few at
    # most (the player drops what it does not send while a stream is off)
    summary = runner.stop()
    assert 0 <= summary["late_samples"] <= 0.01 * summary["imu_samples"]
    for name, reason in (("imu", REASON_STALE_IMU), ("motors", REASON_STALE_MOTORS)):
        off, on = marks[f"{name}_off"], marks[f"{name}_on"]
        stale = [d for d in ds if d.reason == reason and off < d.t < on + 1.0]
        assert stale, f"no {reason} report while the {name} stream was off"
        assert all(d.label == UNKNOWN and not d.valid for d in stale)
        # no window touching the outage is classified
        for d in ds:
            if np.isfinite(d.t_end) and d.t_start < on - 0.5 and d.t_end > off + 0.5:
                assert not d.valid and d.label == UNKNOWN, (name, d)
        # it recovers: valid gravel decisions come again after the stream returns
        after = [d for d in ds if d.valid and d.t_start > on]
        assert after and all(d.label == "gravel" for d in after[-2:])


def _assert_rows_equal_offline(rows: list[dict], path: object) -> None:
    """Live rows == ``extract`` of the recording (feature and contract columns)."""
    from tracksense.features.labels import LABEL_COLUMNS
    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline.extract_recording import extract_recording

    offline = extract_recording(path, window_s=W, hop_s=H)
    live = rows_to_frame(rows)
    cols = [c for c in offline.columns if c not in ("recording", "label", *LABEL_COLUMNS)]
    pd.testing.assert_frame_equal(
        live[cols].reset_index(drop=True), offline[cols].reset_index(drop=True)
    )


# -- replay --------------------------------------------------------------------------------
@pytest.mark.parametrize("source", ["raw", "decoded"])
def test_replay_equals_offline_extract_and_predict(vehicle, model, tmp_path, source):
    import pandas as pd

    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.replay import replay_recording
    from tracksense.pipeline.simulate.run import simulate_recording

    path = simulate_recording(
        vehicle, [("gravel", 14.0), ("mud", 14.0)], 28.0, tmp_path / "run.mcap", seed=5
    )
    offline = extract_recording(path, window_s=W, hop_s=H)
    rows: list[dict] = []
    decisions = replay_recording(
        path, model, window_s=W, hop_s=H, source=source, on_row=rows.append
    )
    from tracksense.features.labels import LABEL_COLUMNS

    live = rows_to_frame(rows)
    # live knows no label: the label bookkeeping columns are the offline table's own
    cols = [c for c in offline.columns if c not in ("recording", "label", *LABEL_COLUMNS)]
    pd.testing.assert_frame_equal(
        live[cols].reset_index(drop=True), offline[cols].reset_index(drop=True)
    )
    valid = offline["valid"].to_numpy(bool)
    assert valid.sum() >= 5
    proba = model.predict_proba(offline[valid])
    got = np.array([[d.raw_probabilities[c] for c in model.classes_] for d in decisions if d.valid])
    np.testing.assert_allclose(got, proba, rtol=1e-12, atol=1e-15)
    assert [d.raw_label for d in decisions if d.valid] == list(model.predict(offline[valid]))
    assert [d.valid for d in decisions] == list(valid)
    # physical estimates are the physics bank's: a GBM's decisions carry none
    assert not any(d.estimates or "estimates" in d.as_dict() for d in decisions)


# -- command line --------------------------------------------------------------------------
def test_cli_live_sim_then_replay(model_path, tmp_path, capsys):
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.cli import main

    out = tmp_path / "live.mcap"
    args = ["--model", str(model_path), "--window", str(W), "--hop", str(H)]
    code = main(
        ["live", "--sim", "asphalt:10,sand:10", "--speed", str(SPEED), "-o", str(out), *args]
    )
    assert code == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines and {"t", "label", "probabilities", "valid", "reason"} <= set(lines[0])
    classes = set(lines[0]["probabilities"])
    assert classes == {"asphalt", "gravel", "mud", "sand"}
    for x in lines:
        assert (x["label"] in classes) if x["valid"] else (x["label"] == "unknown")
        assert x["reason"] == "ok" if x["valid"] else x["reason"] != "ok"
        assert sum(x["probabilities"].values()) == pytest.approx(1.0, abs=1e-5)
    assert len(read_recording(out).classifications) == len(lines)

    # replaying the live recording (raw frames decoded again) gives the same windows
    assert main(["replay", str(out), *args]) == 0
    replayed = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    live_windows = [(x["window"], x.get("raw_label")) for x in lines if "window" in x]
    assert [(x["window"], x.get("raw_label")) for x in replayed] == live_windows


def test_model_file_gate_makes_live_answer_out_of_distribution(
    vehicle, model, training_table, tmp_path
):
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.runtime import RuntimeGate, load_runtime_gate
    from tracksense.pipeline.replay import replay_recording
    from tracksense.pipeline.simulate.run import simulate_recording

    gate = DistanceGate().fit(training_table)
    path = save_model(model, tmp_path / "gated.tsm", gate=gate)
    runtime = load_runtime_gate(path)
    assert runtime is not None and runtime.feature_names == list(gate.feature_names_in_)
    table = training_table.head(40)
    X = table[runtime.feature_names].to_numpy(float)
    # the same kernel on both sides
    np.testing.assert_allclose(runtime.distance(X), gate.distance(table), rtol=1e-12)
    assert (runtime.is_unknown(X) == gate.is_unknown(table)).all()
    assert load_runtime_gate(save_model(model, tmp_path / "plain.tsm")) is None

    rec = simulate_recording(vehicle, "sand", 20.0, tmp_path / "r.mcap", seed=5)
    nov = runtime.novelty
    meta = {"features": runtime.feature_names}
    arrays = {
        "mean": nov.mean,
        "scale": nov.scale,
        "locations": nov.locations,
        "covariances": nov.covariances,
    }
    for threshold, expect in ((-1.0, "out_of_distribution"), (np.inf, "ok")):
        strict = RuntimeGate(meta | {"threshold": threshold}, arrays)
        ds = replay_recording(rec, model, window_s=W, hop_s=H, gate=strict)
        windows = [d for d in ds if np.isfinite(d.t_end)]
        assert windows and all(d.reason == expect for d in windows)
        if expect != "ok":
            assert all(d.label == "unknown" and not d.valid for d in windows)


def test_model_file_records_its_windows_and_live_refuses_others(
    vehicle, model, training_table, tmp_path, capsys
):
    from tracksense.classifiers.persistence import read_manifest, save_model
    from tracksense.errors import FeatureError
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.simulate.run import simulate_recording

    path = save_model(model, tmp_path / "m.tsm", training_table=training_table)
    windowing = read_manifest(path)["windowing"]
    assert windowing == pytest.approx({"window_s": W, "hop_s": H, "context_windows": 0})
    assert vehicle.features.window_s == 10.0
    LiveClassifier(model, vehicle, window_s=W, hop_s=H, trained_windowing=windowing)
    with pytest.raises(FeatureError, match=rf"window of {W:g} s, this run uses 10 s.*--window"):
        LiveClassifier(model, vehicle, trained_windowing=windowing)  # the config's 10 s
    # no context features: the hop may differ
    LiveClassifier(model, vehicle, window_s=W, hop_s=1.0, trained_windowing=windowing)

    rec = simulate_recording(vehicle, "sand", 12.0, tmp_path / "r.mcap", seed=5)
    assert main(["replay", str(rec), "--model", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trained on a window of 4 s" in err[0]


def test_live_and_replay_refuse_a_model_trained_in_other_statistics_bands(
    vehicle, model, training_table, tmp_path, capsys
):
    import dataclasses

    from tracksense.classifiers.persistence import ModelFile, save_model
    from tracksense.config import load_vehicle_config
    from tracksense.errors import FeatureError
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.live import load_model_file
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.simulate.run import simulate_recording

    path = save_model(model, tmp_path / "m.tsm", training_table=training_table)
    live_model, options = load_model_file(path)
    assert options["trained_settings"] == ModelFile.open(path).settings
    assert options["trained_settings"].statistics() == vehicle.statistics_hz() == (80.0, 20.0)
    LiveClassifier(live_model, vehicle, window_s=W, hop_s=H, **options)  # the same bands
    toml = tmp_path / "other.toml"
    toml.write_text(
        vehicle.toml_text.replace("imu_statistics_hz = 80.0", "imu_statistics_hz = 60.0")
    )
    other = load_vehicle_config(toml)
    with pytest.raises(FeatureError, match=r"statistics bands IMU 80 Hz, currents 20 Hz.*IMU 60"):
        LiveClassifier(live_model, other, window_s=W, hop_s=H, **options)
    # a model trained on a table from before the bands (statistics over all samples)
    old = dataclasses.replace(
        options["trained_settings"], imu_statistics_hz=None, current_statistics_hz=None
    )
    with pytest.raises(FeatureError, match="statistics over all samples"):
        LiveClassifier(live_model, vehicle, window_s=W, hop_s=H, trained_settings=old)

    rec = simulate_recording(vehicle, "sand", 12.0, tmp_path / "r.mcap", seed=5)
    args = ["replay", str(rec), "--model", str(path), "--window", f"{W:g}", "--hop", f"{H:g}"]
    assert main([*args, "--config", str(toml)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "features.imu_statistics_hz" in err[0], err


def _context_model() -> tuple[pd.DataFrame, np.ndarray, object]:
    """A tiny GBM reading one ctx_ column: (its table, labels, model)."""
    from tracksense.classifiers.reference import GradientBoostingReference

    rng = np.random.default_rng(0)
    table = pd.DataFrame(
        {"current_mean": rng.normal(size=80), "ctx_current_mean": rng.normal(size=80)}
    )
    labels = np.repeat(["a", "b"], 40)
    model = GradientBoostingReference(max_iter=5, min_samples_leaf=5, n_threads=1)
    return table, labels, model.fit(table, labels)


def test_live_refuses_a_model_needing_features_the_config_does_not_make(vehicle):
    """No silent NaN fill-in: a model trained with causal context needs a config with it."""
    from tracksense.errors import FeatureError
    from tracksense.pipeline.live_core import LiveClassifier

    _, _, model = _context_model()
    with pytest.raises(FeatureError, match=r"ctx_current_mean.*context_windows"):
        LiveClassifier(model, vehicle)


def test_live_tempers_context_evidence_and_refuses_another_context_length(vehicle):
    """A model reading ctx_ columns over 3 windows: kappa spans them; k = 5 is refused."""
    import dataclasses

    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.classifiers.temporal import evidence_tempering
    from tracksense.errors import FeatureError
    from tracksense.pipeline.live_core import LiveClassifier

    assert evidence_tempering(window_s=1.7, hop_s=1.7, context_windows=3) == pytest.approx(3.0)
    assert evidence_tempering(window_s=10.0, hop_s=5.0) == 2.0
    assert evidence_tempering(window_s=1.0, hop_s=5.0, context_windows=1) == 1.0
    with pytest.raises(ValueError):
        evidence_tempering(window_s=1.0, hop_s=0.0)

    table, labels, model = _context_model()

    def with_context(k: int):
        return dataclasses.replace(
            vehicle, features=dataclasses.replace(vehicle.features, context_windows=k)
        )

    trained = {"window_s": W, "hop_s": H, "context_windows": 3}
    clf = LiveClassifier(model, with_context(3), window_s=W, hop_s=H, trained_windowing=trained)
    assert clf.kappa == pytest.approx((W + 2 * H) / H)
    assert clf.filter.kappa == clf.kappa
    with pytest.raises(FeatureError, match=r"causal context of 3 windows.*context_windows = 3"):
        LiveClassifier(model, with_context(5), window_s=W, hop_s=H, trained_windowing=trained)
    # a model without ctx_ inputs: only the window overlap counts
    plain = GradientBoostingReference(max_iter=5, min_samples_leaf=5, n_threads=1)
    plain.fit(table[["current_mean"]], labels)
    clf = LiveClassifier(plain, with_context(5), window_s=W, hop_s=H, trained_windowing=trained)
    assert clf.kappa == pytest.approx(max(1.0, W / H))


def test_live_process_imports_neither_pandas_nor_sklearn(model_path):
    """The live loop runs the compiled model: no scikit-learn, pandas or pgmpy import (their
    imports alone are most of the 200 MB RSS budget). ``live --sim`` in a fresh process."""
    import subprocess
    import sys

    code = (
        "import contextlib, io, json, sys\n"
        "from tracksense.pipeline.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        f"    code = main(['live', '--sim', 'gravel:10', '--speed', '{SPEED}', '--window', '{W}',\n"
        f"                 '--hop', '{H}', '--model', {str(model_path)!r}])\n"
        "lines = [json.loads(x) for x in out.getvalue().splitlines()]\n"
        "heavy = sorted(m for m in ('pandas', 'sklearn', 'pgmpy') if m in sys.modules)\n"
        "print(json.dumps({'code': code, 'valid': sum(x['valid'] for x in lines), "
        "'heavy': heavy}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["code"] == 0 and result["valid"] >= 2, result  # it did classify windows
    assert result["heavy"] == [], result


@pytest.mark.parametrize("sig_name", ["SIGINT", "SIGTERM"])
def test_live_signal_decides_queued_windows_and_finishes_the_file(model_path, tmp_path, sig_name):
    import signal
    import subprocess

    from tracksense.drivers.recording.reader import read_recording

    out = tmp_path / "sig.mcap"
    cmd = [sys.executable, "-m", "tracksense.pipeline.cli", "live", "--sim", "gravel:120"]
    cmd += ["--speed", str(SPEED), "--window", str(W), "--hop", str(H)]
    cmd += ["--model", str(model_path), "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(300, proc.kill)  # a hung child fails the test, never the suite
    watchdog.start()
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # one decision out: the loop is running
        assert first, proc.communicate()[1]
        proc.send_signal(getattr(signal, sig_name))
        rest, err = proc.communicate(timeout=120)
    finally:
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    lines = [first, *rest.splitlines()]
    rec = read_recording(out)
    assert rec.finished and len(rec.classifications) == len(lines)
    assert rec.duration_s < 60  # it stopped on the signal, not at the 120 s schedule's end


def test_live_classifier_compiles_an_estimator_and_keeps_the_physics_estimator(
    vehicle, model, training_table
):
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.classifiers.runtime import GradientBoostingRuntime
    from tracksense.classifiers.temporal import HmmForwardFilter, PhysicsRecursionFilter
    from tracksense.pipeline.live_core import LiveClassifier

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    assert isinstance(clf.runtime, GradientBoostingRuntime)
    assert isinstance(clf.filter, HmmForwardFilter)
    physics = PhysicsHypothesisClassifier(vehicle=vehicle, calibrate=False)
    physics.fit(training_table, training_table["label"])
    clf = LiveClassifier(physics, vehicle, window_s=W, hop_s=H)
    assert clf.runtime is None  # not compiled: the estimator and its own recursion run
    assert isinstance(clf.filter, PhysicsRecursionFilter)


def test_replay_filter_equals_the_evaluate_filter_on_a_recording(
    vehicle, model, training_table, tmp_path
):
    """``evaluate --temporal hmm`` and live run one filter on the same inputs: the replayed
    decisions' posteriors equal :func:`filter_decisions` over the recording's table, gated
    windows (prediction-only steps) included."""
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.live import load_model_file
    from tracksense.pipeline.replay import replay_recording
    from tracksense.pipeline.simulate.run import simulate_recording

    gate = DistanceGate().fit(training_table)
    path = simulate_recording(
        vehicle, [("gravel", 14.0), ("sand", 14.0)], 28.0, tmp_path / "f.mcap", seed=8
    )
    table = extract_recording(path, window_s=W, hop_s=H)
    table["label"] = "gravel"
    valid = table["valid"].to_numpy(bool)
    # about half the windows gated; the threshold halfway between two windows' distances,
    # so no window sits on it within round-off
    d = np.sort(gate.distance(table[valid]))
    gate.threshold_ = float(d[len(d) // 2 - 1 : len(d) // 2 + 1].mean())
    live_model, options = load_model_file(save_model(model, tmp_path / "g.tsm", gate=gate))
    decisions = [
        d for d in replay_recording(path, live_model, window_s=W, hop_s=H, gate=options["gate"])
        if np.isfinite(d.t_end)
    ]  # fmt: skip
    unknown = gate.is_unknown(table[valid])
    assert 0 < unknown.sum() < valid.sum()
    classes = np.asarray(model.classes_)
    dwell_s = vehicle.classification.terrain_dwell_s
    offline = evaluate_filter(
        model, table, valid, window_s=W, hop_s=H, dwell_s=dwell_s, unknown=unknown,
        classifier="gbm",
    )  # fmt: skip
    live = np.array([[d.probabilities[str(c)] for c in classes] for d in decisions])
    assert len(live) == len(table)
    np.testing.assert_allclose(live[valid], offline.proba, rtol=1e-9, atol=1e-12)
    gated = np.array([d.reason == "out_of_distribution" for d in decisions])
    np.testing.assert_array_equal(gated[valid], unknown)


def test_a_runner_that_fails_to_start_leaves_the_process_as_it_was(vehicle, model, monkeypatch):
    # start() freezes the gc and shortens the switch interval; if starting its threads fails,
    # both are undone (the process may go on, e.g. a test or a benchmark)
    import gc
    import sys

    from tracksense.pipeline import live_runner

    _, sim, runner = _live(vehicle, model, [("asphalt", 5.0)])
    frozen, interval = gc.get_freeze_count(), sys.getswitchinterval()

    class NoThreads:
        def __init__(self, *args, **kwargs) -> None:
            raise RuntimeError("can't start new thread")

    monkeypatch.setattr(live_runner.threading, "Thread", NoThreads)
    try:
        with pytest.raises(RuntimeError, match="new thread"):
            runner.start()
        assert gc.get_freeze_count() == frozen and sys.getswitchinterval() == interval
        assert not any(src.connected for src in runner.engine.sources)  # drivers closed
    finally:
        monkeypatch.undo()
        sim.close()


def test_the_window_warmer_changes_no_row_or_decision(vehicle, model, training_table, tmp_path):
    """A throwaway window of features and decision before every block (far more often than
    the runner's once per window end), after the start-up warm-up's throwaway decisions,
    leaves every row and decision as without them."""
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.runtime import load_runtime_gate
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.live_core import STREAM_IMU, STREAM_MOTORS, LiveClassifier
    from tracksense.pipeline.live_warm import WindowWarmer
    from tracksense.pipeline.simulate.run import simulate_recording

    gate = load_runtime_gate(
        save_model(model, tmp_path / "g.tsm", gate=DistanceGate().fit(training_table))
    )
    rec = read_recording(
        simulate_recording(
            vehicle, [("gravel", 9.0), ("mud", 9.0)], 18.0, tmp_path / "r.mcap", seed=7
        )
    )
    imu_cols, mot_cols = ["ax", "ay", "az", "gx", "gy", "gz"], [
        "current_left", "current_right", "speed_left", "speed_right"
    ]  # fmt: skip

    def run(warm: bool) -> tuple[list[dict], list]:
        clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H, t0_ns=rec.start_ns, gate=gate)
        rows: list[dict] = []
        clf.row_sink = rows.append
        warmer = WindowWarmer(clf) if warm else None
        if warm:  # the start-up warm-up too: throwaway decisions on synthetic windows
            clf.warm_up()
            assert not any(clf.counts.values()) and clf.last_x is None and not rows
        out = []
        for a in np.arange(0.0, rec.duration_s + 0.5, 0.5):  # half-second blocks, in order
            for stream, df, cols in ((STREAM_IMU, rec.imu, imu_cols),
                                     (STREAM_MOTORS, rec.motors, mot_cols)):  # fmt: skip
                part = df[(df.t >= a) & (df.t < a + 0.5)]
                if warmer is not None:
                    warmer.run()
                dev = part["device_t_ns"].to_numpy() if stream == STREAM_IMU else None
                out += clf.push_seconds(stream, part.t.to_numpy(), part[cols].to_numpy(), dev)
        out += clf.finish()
        if warmer is not None:
            assert warmer.runs > 0 and clf.last_x is not None
        return rows, out

    (rows_a, out_a), (rows_b, out_b) = run(False), run(True)
    assert len(rows_a) >= 5 and sum(d.valid for d in out_a) >= 3
    pd.testing.assert_frame_equal(pd.DataFrame(rows_b), pd.DataFrame(rows_a), check_exact=True)
    assert [(d.t, d.label, d.reason, d.probabilities, d.raw_probabilities) for d in out_b] == [
        (d.t, d.label, d.reason, d.probabilities, d.raw_probabilities) for d in out_a
    ]


def test_the_window_warm_up_skips_a_rate_far_above_the_vehicle_files(model, vehicle, monkeypatch):
    # a bursty host-stamped stream can measure a tiny median interval: a synthetic window
    # at that rate would outgrow the real one (28 ms at 10 kHz, under the classifier's lock)
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_warm import MAX_RATE_RATIO, WindowWarmer

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H, t0_ns=0)
    warmer = WindowWarmer(clf)
    imu_hz, motor_hz = vehicle.sensors.imu_rate_hz, vehicle.sensors.motor_rate_hz
    size = warmer.features._streams["imu"].shape[1]
    monkeypatch.setattr(clf, "measured_rates", lambda: (imu_hz, 10 * MAX_RATE_RATIO * motor_hz))
    warmer.run()
    assert warmer.features is None and warmer.runs == 1  # the decision part still ran
    monkeypatch.setattr(clf, "measured_rates", lambda: (1.5 * imu_hz, motor_hz))
    warmer.run()
    assert warmer.features is not None
    assert warmer.features._streams["imu"].shape[1] == pytest.approx(1.5 * size, abs=2)


def test_live_names_a_model_of_another_vehicle_first(model, vehicle):
    # as replay does (model_checks.check_model): the vehicles and windowings, then the
    # first check that failed, not that check alone
    from tracksense.config import load_vehicle_config
    from tracksense.errors import FeatureError
    from tracksense.features.table import TableSettings
    from tracksense.pipeline.live_core import LiveClassifier

    husky = load_vehicle_config("husky")
    with pytest.raises(FeatureError) as err:
        LiveClassifier(
            model, husky, t0_ns=0,
            trained_settings=TableSettings.of_extraction(vehicle, W, H),
            trained_windowing={"window_s": W, "hop_s": H},
        )  # fmt: skip
    line = str(err.value)
    assert line.startswith(f"the model was trained on vehicle {vehicle.name!r} with {W:g} s"), line
    assert f"this run is vehicle {husky.name!r}" in line and "first difference:" in line


def test_live_rate_warnings_name_the_bus_and_the_port(model, vehicle, caplog):
    # a replay's warnings name its file; a live run's its CAN bus and IMU port (was '<stream>:')
    import dataclasses
    import logging

    from tracksense.drivers.can_driver import CanDriver
    from tracksense.drivers.serial_imu import XsensImuDriver
    from tracksense.pipeline.live_core import STREAM_IMU, STREAM_MOTORS, LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    s = vehicle.sensors  # nominal rates 1.5x the data's: one warning line per stream
    off = dataclasses.replace(
        vehicle,
        sensors=dataclasses.replace(
            s, imu_rate_hz=1.5 * s.imu_rate_hz, motor_rate_hz=1.5 * s.motor_rate_hz
        ),
    )
    clf = LiveClassifier(model, off, window_s=W, hop_s=H)
    can, imu = CanDriver("virtual", "rates-test"), XsensImuDriver("/dev/ttyRATES")
    LiveRunner(clf, off, can, imu, warm_windows=False)  # not started: no driver opened
    t0 = 10**18
    with caplog.at_level(logging.WARNING):
        for stream, hz, cols in (
            (STREAM_IMU, s.imu_rate_hz, 6),
            (STREAM_MOTORS, s.motor_rate_hz, 4),
        ):
            n = int(3 * hz)
            t_ns = t0 + np.arange(n, dtype=np.int64) * round(1e9 / hz)
            clf.push_block(stream, t_ns, np.zeros((n, cols)))
        clf.finish()
    lines = [r.getMessage() for r in caplog.records if "stream measured at" in r.getMessage()]
    assert len(lines) == 2, lines
    assert all(
        line.startswith("live (CAN virtual:rates-test, IMU /dev/ttyRATES): ") for line in lines
    )


def test_the_model_row_takes_every_column_and_nan_where_a_row_has_none(model, vehicle):
    # the one-lookup row of the decision path against the column-by-column one
    import math

    from tracksense.pipeline.live_core import LiveClassifier

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H)
    row = {c: float(k) for k, c in enumerate(clf.features)}
    expect = np.arange(len(clf.features), dtype=float)
    assert np.array_equal(clf.model_row(row), expect)
    del row[clf.features[1]]
    expect[1] = math.nan
    assert np.array_equal(clf.model_row(row), expect, equal_nan=True)
