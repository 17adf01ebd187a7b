"""Decoded values no sensor gives (QA dmg 9) and recordings missing a whole stream (QA dmg
17): the windows are invalid with the reason, and extract and replay say once on stderr
why no window is valid (a missing stream: exit 1), no RuntimeWarning."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from cli_corpus import run_cli
from recording_factory import HALF_S, IMU_N, MOTOR_N, T0

from tracksense.config import load_vehicle_config
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock, MotorBlock

pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


def _write(path: Path, *, speed: float = 0.7, nan_imu: bool = False, motors: bool = True):
    """8 s of 0.5 s blocks, straight driving; ``speed`` on the left track, a NaN
    acceleration at the start of each IMU block, or no motor block at all."""
    rng = np.random.default_rng(0)
    with RecordingWriter(path, vehicle=load_vehicle_config(), label="sand") as w:
        for b in range(16):
            start = T0 + b * HALF_S
            ti = start + np.arange(IMU_N) * 2_500_000
            acc = rng.normal(size=(IMU_N, 3)) + np.array([0, 0, 9.81])
            if nan_imu:
                acc[0, 2] = np.nan
            w.write_imu_block(ImuBlock(t_ns=ti, acc=acc, gyro=acc * 0.01))
            if motors:
                tm = start + np.arange(MOTOR_N) * 10_000_000
                cur = rng.normal(20, 1, size=MOTOR_N)
                sp = np.full(MOTOR_N, 0.7)  # track speed [m/s]; sprocket speed [rad/s]
                left = np.full(MOTOR_N, speed)
                w.write_motor_block(MotorBlock(tm, cur, cur, sp * 9, sp * 9, left, sp, sp + 23))
    return path


def _extract(tmp_path, rec):
    out = tmp_path / "t.parquet"
    code, err = run_cli([str(x) for x in ("extract", rec, "-o", out, "--window", "2", "--quiet")])
    return code, err, (pd.read_parquet(out) if out.exists() else None)


def test_absurd_speed_makes_windows_invalid(tmp_path):
    code, err, table = _extract(tmp_path, _write(tmp_path / "r.mcap", speed=1e300))
    assert not table["valid"].any()
    assert table["invalid_reason"].str.contains(r"motors:implausible\(speed_left=1e\+300\)").all()
    assert code == 0 and "warning" in err and "motors:implausible in" in err
    assert "RuntimeWarning" not in err and len(err.strip().splitlines()) == 1


def test_speeds_the_vehicle_can_reach_are_valid(tmp_path):
    code, err, table = _extract(tmp_path, _write(tmp_path / "r.mcap", speed=0.9))
    assert code == 0 and table["valid"].any() and err.strip() == ""


def test_a_nan_per_block_said_once(tmp_path):
    code, err, table = _extract(tmp_path, _write(tmp_path / "r.mcap", nan_imu=True))
    assert not table["valid"].any()
    assert code == 0
    lines = err.strip().splitlines()
    assert (
        len(lines) == 1 and f"0 of {len(table)} windows valid: imu:nan in {len(table)}" in lines[0]
    )


def test_missing_stream_is_an_error(tmp_path):
    code, err, table = _extract(tmp_path, _write(tmp_path / "r.mcap", motors=False))
    assert code == 1 and "holds no /motors sample" in err
    assert table is not None and not table["valid"].any()


def test_replay_says_why_no_window_is_valid(tmp_path, corpus):
    rec = _write(tmp_path / "r.mcap", motors=False)
    argv = ["replay", str(rec), "--model", str(corpus["model"]), "--window", "1", "--hop", "1"]
    code, err = run_cli(argv)
    assert code == 1 and "error: 0 of" in err and "holds no /motors sample" in err
