"""The live view in Foxglove: ``live --sim`` served over foxglove-sdk's WebSocket server and
read by a real client of the protocol (``websockets``, tests/foxglove_client.py)."""

from __future__ import annotations

import argparse
import json
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import test_live  # the module's campaign and model fixtures
import test_live_estimates  # the physics bank's
from foxglove_client import SUBPROTOCOLS, FoxgloveClient

W, H, SPEED = test_live.W, test_live.H, test_live.SPEED
training_table, model_path, model = test_live.training_table, test_live.model_path, test_live.model
physics_case = test_live_estimates.physics_case

SCHEDULE = [("asphalt", 16.0), ("mud", 16.0)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _view(model, vehicle, port=0):
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.foxglove_view import FoxgloveView

    return FoxgloveView(
        "127.0.0.1",
        port,
        classes=model.classes_,
        feature_names=FEATURE_COLUMNS,
        welch_segment_s=vehicle.features.welch_segment_s,
    ).start()


def _run_live(model, vehicle, view, schedule=SCHEDULE):
    """The live loop on the simulated vehicle, wired to the view as ``live --foxglove``."""
    from tracksense.pipeline.live import LiveSim
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    clf = LiveClassifier(model, vehicle, window_s=W, hop_s=H, speed=SPEED)
    sim = LiveSim(vehicle, schedule, speed=SPEED, seed=11)
    runner = LiveRunner(clf, vehicle, *sim.drivers(), speed=SPEED, sinks=[view.attach(clf)])
    try:
        runner.start()
        sim.start()
        sim.wait(runner, timeout_s=60)
        summary = runner.stop()
    finally:
        sim.close()
    return runner, summary


def test_foxglove_address():
    from tracksense.pipeline.foxglove_view import FoxgloveView, foxglove_address, serve_line

    assert foxglove_address("8765") == ("127.0.0.1", 8765)
    assert foxglove_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert foxglove_address("[::1]:9000") == ("::1", 9000)
    # ASCII digits only: int() would take a fullwidth 8765 or 87_65
    for bad in ("", "x", "70000", "host:", "host:-1", "\uff18\uff17\uff16\uff15", "87_65"):
        with pytest.raises(argparse.ArgumentTypeError):
            foxglove_address(bad)
    common = {"classes": ["a"], "feature_names": [], "welch_segment_s": 2.0}
    local = serve_line(FoxgloveView("127.0.0.1", 8765, **common))
    assert "ws://127.0.0.1:8765" in local and "not only this computer" not in local
    # another address only when named, and then said
    assert "listening on 0.0.0.0" in serve_line(FoxgloveView("0.0.0.0", 8765, **common))
    # an IPv6 literal in brackets, so that the URL can be pasted (RFC 3986)
    six = serve_line(FoxgloveView("::1", 8765, **common))
    assert "ws://[::1]:8765" in six and "not only this computer" not in six


def test_live_sim_every_channel_received_and_decoded(model, vehicle):
    from tracksense.pipeline.foxglove_view import DECIMATED_HZ, TOPICS

    view = _view(model, vehicle)
    client = FoxgloveClient(f"ws://127.0.0.1:{view.port}").start()
    try:
        runner, summary = _run_live(model, vehicle, view)
    finally:
        out = view.stop()
        client.stop()
    assert client.error is None and client.subprotocol in SUBPROTOCOLS
    assert out["drops"] == 0 and not out["errors"], out

    # self-describing: every channel advertises its schema
    for key, topic in TOPICS.items():
        ch = client.channels[topic]
        if key == "log":
            assert (ch["encoding"], ch["schemaName"]) == ("protobuf", "foxglove.Log")
        else:
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            assert json.loads(ch["schema"])["title"] == ch["schemaName"]

    # every decision, on the recording's clock (log time = the decision's t_ns)
    decisions = list(runner.decisions)
    got = client.messages[TOPICS["decision"]]
    assert [t for t, _ in got] == [d.t_ns for d in decisions]
    for (_, msg), d in zip(got, decisions, strict=True):
        assert msg["label"] == d.label and msg["reason"] == d.reason
        assert msg["valid"] == d.valid
        assert set(msg["probabilities"]) == {str(c) for c in model.classes_}
        assert msg["probabilities"] == pytest.approx(d.probabilities)
        assert msg["raw_probabilities"] == pytest.approx(d.raw_probabilities)
        assert {p["label"]: p["value"] for p in msg["filtered"]} == msg["probabilities"]
        stamp = msg["timestamp"]
        assert stamp["sec"] * 10**9 + stamp["nsec"] == d.t_ns
    assert [m["label"] for _, m in client.messages[TOPICS["terrain"]]] == [
        d.label for d in decisions
    ]

    # features and spectrum once per window, at its end
    windows = [d for d in decisions if np.isfinite(d.t_end)]
    feats = client.messages[TOPICS["features"]]
    assert [t for t, _ in feats] == [d.t_ns for d in windows]
    for _, f in feats:
        for name in ("current_mean", "equivalent_track", "equivalent_track_var", "mu_r"):
            assert name in f
        assert f["acc_h1_hz"] is None or 5.0 <= f["acc_h1_hz"] <= 15.0
    spectra = client.messages[TOPICS["imu_spectrum"]]
    # every valid window's spectrum; an invalid one has it when its IMU samples fill a
    # Welch segment (a loaded machine can starve the reader into a gap)
    shown = {t for t, _ in spectra}
    assert {d.t_ns for d in windows if d.valid} <= shown <= {d.t_ns for d in windows}
    assert len(shown) == len(spectra) > 0  # one per window at most
    for _, s in spectra:
        assert len(s["frequency_hz"]) == len(s["acc_z_db"]) > 10

    # decimated streams: one message per 1/50 s bin of data, none missing
    for key, stream_samples in (("imu", summary["imu_samples"]), ("motors", None)):
        times = np.array([t for t, _ in client.messages[TOPICS[key]]])
        step = 1e9 / DECIMATED_HZ
        assert np.all(np.diff(times) > 0)
        expected = (times[-1] - times[0]) / step + 1
        assert len(times) >= 0.99 * expected, (key, len(times), expected)
        if stream_samples is not None:
            assert len(times) < stream_samples  # decimated, not every sample

    # stale and unknown reports as foxglove Log messages
    reports = [d for d in decisions if d.reason != "ok"]
    logs = client.messages[TOPICS["log"]]
    assert len(logs) == len(reports) >= 1  # at least the stale report before data flows
    for (t, log), d in zip(logs, reports, strict=True):
        assert t == d.t_ns and log.message.startswith(d.reason) and log.level == 3  # WARNING


def test_a_client_that_stops_reading_costs_no_decision(model, vehicle):
    from tracksense.pipeline.foxglove_view import TOPICS

    view = _view(model, vehicle)
    client = FoxgloveClient(f"ws://127.0.0.1:{view.port}").start()
    client.pause()  # subscribed to everything, then never reads
    try:
        runner, summary = _run_live(model, vehicle, view)
        out = view.stop()
    finally:
        client.stop()
    windows = [d for d in runner.decisions if np.isfinite(d.t_end)]
    total = sum(s for _, s in SCHEDULE)
    # every window of the schedule decided, nothing dropped on the way to the server: the
    # publisher never waits for the client (the SDK's per-client backlog drops instead)
    assert len(windows) == int((total - W) / H) + 1
    assert all(v == 0 for v in summary["drops"].values()), summary
    assert out["drops"] == 0 and out["published"]["decision"] == len(runner.decisions)
    assert out["published"]["imu"] > client.count(TOPICS["imu"])


def test_cli_live_foxglove_serves_and_says_where(model_path, capsys):
    from tracksense.pipeline.cli import main

    port = _free_port()
    client = FoxgloveClient(f"ws://127.0.0.1:{port}").start(wait_s=None)
    args = ["live", "--sim", "gravel:8", "--speed", str(SPEED), "--window", str(W)]
    args += ["--hop", str(H), "--model", str(model_path), "--foxglove", str(port)]
    try:
        assert main(args) == 0
    finally:
        client.stop()
    err = capsys.readouterr().err
    assert f"serving on ws://127.0.0.1:{port}" in err and "0 dropped" in err
    assert client.error is None and client.channels  # a real client got the advertisement


def test_replay_foxglove_needs_realtime(model_path, tmp_path, capsys):
    from tracksense.pipeline.cli import main

    rec = tmp_path / "x.mcap"
    rec.write_bytes(b"")
    assert main(["replay", str(rec), "--model", str(model_path), "--foxglove", "0"]) == 2
    assert "--realtime" in capsys.readouterr().err


def test_layout_file_is_the_sdk_built_layout_of_the_view_topics():
    import re

    from tracksense.pipeline.foxglove_layout import live_layout_json
    from tracksense.pipeline.foxglove_view import TOPICS

    doc = Path(__file__).resolve().parents[2] / "docs" / "foxglove-live-layout.json"
    text = doc.read_text()
    assert text == live_layout_json()  # regenerate: see pipeline/foxglove_layout.py
    layout = json.loads(text)
    panels = re.findall(r'"panelType": "(\w+)"', text)
    assert {"Plot", "StateTransitions", "Log"} <= set(panels) and layout["version"] == 1
    used = set(re.findall(r'"(/tracksense/\w+)', text))
    assert used <= set(TOPICS.values()) and TOPICS["imu_spectrum"] in used


def test_cli_foxglove_address_in_use_is_one_line(model_path, tmp_path, capsys):
    """A port in use: one line; the session never started, so -o is left as it was (an
    older recording there untouched, no new file where there was none)."""
    from tracksense.pipeline.cli import main

    old = tmp_path / "old.mcap"
    old.write_bytes(b"an older recording")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        for out in (tmp_path / "run.mcap", old):
            args = ["live", "--sim", "gravel:8", "--model", str(model_path), "-o", str(out)]
            assert main([*args, "--foxglove", str(port)]) == 1
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "run.mcap").exists()
    assert old.read_bytes() == b"an older recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.mcap"]  # no partial left


def test_features_channel_carries_the_physics_estimates(physics_case, vehicle):
    """With the physics bank, a real protocol client reads every valid window's physical
    estimates on the features channel, whose schema declares them."""
    from tracksense.classifiers.physics_estimates import ESTIMATE_COLUMNS
    from tracksense.pipeline.foxglove_view import TOPICS

    physics, _ = physics_case
    view = _view(physics, vehicle)
    client = FoxgloveClient(f"ws://127.0.0.1:{view.port}").start()
    try:
        runner, _ = _run_live(physics, vehicle, view, [("asphalt", 14.0), ("sand", 14.0)])
    finally:
        view.stop()
        client.stop()
    assert client.error is None
    schema = json.loads(client.channels[TOPICS["features"]]["schema"])
    declared = set(schema["properties"]["estimates"]["properties"])
    assert {*ESTIMATE_COLUMNS, *(f"{c}_sigma" for c in ESTIMATE_COLUMNS), "hypothesis"} <= declared
    valid = {d.t_ns: d for d in runner.decisions if d.valid}
    feats = [(t, f) for t, f in client.messages[TOPICS["features"]] if t in valid]
    assert len(feats) == len(valid) >= 3
    for t, f in feats:
        assert f["estimates"] == pytest.approx(valid[t].estimates)
        assert set(f["estimates"]) <= declared  # mu_r_source too: every field declared
        assert f["estimates"]["mu_r"] is not None and f["estimates"]["mu_r_sigma"] > 0
