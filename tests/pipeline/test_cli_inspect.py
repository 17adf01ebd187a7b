from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tracksense.pipeline.cli", *args], capture_output=True, text=True
    )


@pytest.fixture()
def recording(tmp_path: Path, vehicle) -> Path:
    path = tmp_path / "ok.mcap"
    with RecordingWriter(path, vehicle=vehicle, label="mud") as w:
        for b in range(6):
            t = 10**18 + b * 500_000_000 + np.arange(200) * 2_500_000
            w.write_imu_block(ImuBlock(t_ns=t, acc=np.zeros((200, 3)), gyro=np.zeros((200, 3))))
    return path


def test_inspect_text_and_json(recording: Path, vehicle):
    out = _cli("inspect", str(recording))
    assert out.returncode == 0, out.stderr
    assert "/imu" in out.stdout and "400.00" in out.stdout and "finished" in out.stdout
    data = json.loads(_cli("inspect", "--json", str(recording)).stdout)
    imu = next(s for s in data["streams"] if s["topic"] == "/imu")
    assert imu["samples"] == 1200 and abs(imu["rate_hz"] - 400) < 1e-6
    assert data["metadata"]["tracksense"]["label"] == "mud"
    # the vehicle TOML is left out of the JSON, its size said (not an empty record)
    toml = vehicle.toml_text
    assert data["metadata"]["tracksense.vehicle"] == {"toml_chars": len(toml)}


@pytest.mark.parametrize("kind", ["garbage", "empty", "truncated", "missing"])
def test_inspect_bad_files_one_line_exit_1(tmp_path: Path, recording: Path, kind: str):
    path = tmp_path / f"{kind}.mcap"
    if kind == "garbage":
        path.write_bytes(b"\x00\x01garbage" * 50)
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(recording.read_bytes()[:5000])
    out = _cli("inspect", str(path))
    assert out.returncode == 1
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_recover_then_inspect(tmp_path: Path, recording: Path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:-3000])
    fixed = tmp_path / "fixed.mcap"
    assert _cli("inspect", "--recover", str(cut), "-o", str(fixed)).returncode == 0
    assert _cli("inspect", str(fixed)).returncode == 0


def test_usage_errors_exit_2_and_version():
    assert _cli("inspect").returncode == 2
    assert _cli("no-such-command").returncode == 2
    out = _cli("--version")
    assert out.returncode == 0 and out.stdout.startswith("tracksense ")


def test_inspect_tells_damaged_chunks_from_unfinished(tmp_path: Path, vehicle):
    from recording_factory import chunk_offsets, flip, twenty_chunks

    path = tmp_path / "damaged.mcap"
    twenty_chunks(path, vehicle)
    start, length = chunk_offsets(path)[2]
    flip(path, start + length // 2)
    out = _cli("inspect", str(path))
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "state      finished, 1 damaged chunk (2.000-2.500 s)" in out.stdout
    assert "UNFINISHED" not in out.stdout + out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "--recover" in out.stderr
    data = json.loads(_cli("inspect", "--json", str(path)).stdout)
    assert data["finished"] and [d["number"] for d in data["damaged"]] == [3]
    assert data["state"].startswith("finished, 1 damaged chunk")
    fixed = tmp_path / "fixed.mcap"
    rec = _cli("inspect", "--recover", str(path), "-o", str(fixed))
    assert rec.returncode == 0 and "in 19 chunks" in rec.stdout, rec.stderr
    again = _cli("inspect", str(fixed))
    assert again.returncode == 0 and "state      finished\n" in again.stdout


def test_inspect_reports_time_going_backwards(tmp_path: Path, vehicle):
    from recording_factory import HALF_S, T0, write_blocks

    path = tmp_path / "back.mcap"
    starts = [T0 + b * HALF_S for b in range(10)] + [T0 + 2 * 10**9 + b * HALF_S for b in range(4)]
    write_blocks(path, vehicle, starts)
    out = _cli("inspect", str(path))
    assert out.returncode == 1
    assert "time back  /imu: 1 steps, longest 2.99" in out.stdout
    assert "time goes backwards in /imu, /motors" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_output_without_recover_is_refused(recording: Path, tmp_path: Path):
    """Options that do not go together are usage errors: one line, exit 2, no output."""
    out = _cli("inspect", str(recording), "-o", str(tmp_path / "x.mcap"))
    assert out.returncode == 2 and "--recover" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()
    out = _cli("inspect", str(recording), "--recover")
    assert out.returncode == 2 and "needs -o" in out.stderr


def test_inspect_shows_the_run_id_and_split_index(tmp_path: Path, vehicle):
    from tracksense.drivers.recording.writer import META_RUN_ID, META_SPLIT_INDEX

    path = tmp_path / "run_0001.mcap"
    meta = {META_RUN_ID: "0123abcd", META_SPLIT_INDEX: "1"}
    with RecordingWriter(path, vehicle=vehicle, label="mud", metadata=meta) as w:
        t = 10**18 + np.arange(200) * 2_500_000
        w.write_imu_block(ImuBlock(t_ns=t, acc=np.zeros((200, 3)), gyro=np.zeros((200, 3))))
    out = _cli("inspect", str(path))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "run_id     0123abcd" in lines and "split_index 1" in lines


def test_inspect_shows_the_can_decode_errors_of_an_import(tmp_path: Path, vehicle):
    # an imported CAN log's undecodable motor frames (kept as can_decode_errors): said in
    # the text and as a number in the JSON; a recording without them says nothing
    path = tmp_path / "imported.mcap"
    meta = {"source": "can_log", "can_decode_errors": "37"}
    with RecordingWriter(path, vehicle=vehicle, metadata=meta) as w:
        t = 10**18 + np.arange(200) * 2_500_000
        w.write_imu_block(ImuBlock(t_ns=t, acc=np.zeros((200, 3)), gyro=np.zeros((200, 3))))
    out = _cli("inspect", str(path))
    assert out.returncode == 0, out.stderr
    assert "CAN decode errors: 37 frames of the DBC's motor messages undecodable" in out.stdout
    assert json.loads(_cli("inspect", "--json", str(path)).stdout)["can_decode_errors"] == 37
    clean = tmp_path / "clean.mcap"
    with RecordingWriter(clean, vehicle=vehicle) as w:
        w.write_imu_block(ImuBlock(t_ns=t, acc=np.zeros((200, 3)), gyro=np.zeros((200, 3))))
    assert "CAN decode errors" not in _cli("inspect", str(clean)).stdout
    assert json.loads(_cli("inspect", "--json", str(clean)).stdout)["can_decode_errors"] == 0


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_not_opened(tmp_path: Path):
    """Opening a FIFO blocks until a writer comes: every reader refuses it by its kind
    first (the model sniff and the import-format sniff looked inside it before)."""
    fifo = tmp_path / "p.mcap"
    os.mkfifo(fifo)
    extract = ["extract", str(fifo), "-o", str(tmp_path / "f.csv"), "--quiet"]
    for argv in (["inspect", str(fifo)], extract):
        out = subprocess.run(
            [sys.executable, "-m", "tracksense.pipeline.cli", *argv],
            capture_output=True, text=True, timeout=120,  # a hang guard, not a timing check
        )  # fmt: skip
        assert out.returncode == 1 and "is a FIFO" in out.stderr, (argv, out.stderr)
