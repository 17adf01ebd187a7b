"""Recordings written by ``tracksense import`` (a ROS bag, a CAN log, a CSV data set)
carry a run id as the recorder's: each import its own."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.writer import META_RUN_ID
from tracksense.pipeline.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import bag_from_recording, can_log_from_recording

HEX32 = re.compile(r"[0-9a-f]{32}")


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tracksense.pipeline.simulate.run import simulate_recording

    out = tmp_path_factory.mktemp("sim") / "sand.mcap"
    return simulate_recording(load_vehicle_config(), "sand", 3.0, out, seed=7)


def _run_id(path: Path) -> str:
    run_id = read_recording(path).metadata[META_RUN_ID]
    assert HEX32.fullmatch(run_id)
    return run_id


def test_bag_imports_carry_their_own_run_id(sim, tmp_path) -> None:
    bag = bag_from_recording(sim, tmp_path / "bag", kind="mcap")
    ids = []
    for name in ("a.mcap", "b.mcap"):
        assert main(["import", str(bag), "-o", str(tmp_path / name), "--quiet"]) == 0
        ids.append(_run_id(tmp_path / name))
    assert ids[0] != ids[1] != _run_id(sim)


def test_can_log_import_carries_a_run_id(sim, tmp_path) -> None:
    log = can_log_from_recording(sim, tmp_path / "run.log")
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "x.mcap"
    assert main(["import", str(log), "--imu", str(imu), "-o", str(out), "--quiet"]) == 0
    assert _run_id(out) != _run_id(sim)


def test_csv_data_set_runs_carry_distinct_run_ids(tmp_path) -> None:
    src = tmp_path / "src" / "SAND"
    src.mkdir(parents=True)
    t = np.arange(0, 3, 0.01)
    imu = np.column_stack([t] + [np.sin(t + k) for k in range(6)])
    tm = np.arange(0, 3, 1 / 6.5)
    mot = np.column_stack([tm, tm * 0 + 2, tm * 0 + 3, tm * 0 + 0.5, tm * 0 + 0.4])
    for run in ("01", "02"):
        head = "time,wx,wy,wz,ax,ay,az"
        np.savetxt(src / f"imu_{run}.csv", imu, delimiter=",", header=head, comments="")
        head = "time,curL,curR,velL,velR"
        np.savetxt(src / f"pro_{run}.csv", mot, delimiter=",", header=head, comments="")
    out = tmp_path / "out"
    argv = ["import", str(tmp_path / "src"), "--format", "csv", "-o", str(out), "--quiet"]
    assert main(argv) == 0
    assert _run_id(out / "sand_01.mcap") != _run_id(out / "sand_02.mcap")
