"""CAN logs written by other tools (Vector ASC/BLF, PEAK TRC; tests/data/python-can).

Their frames belong to other buses: ``import`` must read them through python-can, find no
frame of the vehicle's DBC and say so in one line listing the ids it saw; ``extract`` must
name the format and the command that reads it. Never a traceback or an empty recording.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from tracksense.pipeline.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "python-can"
SAMPLES = {
    "logfile.asc": "Vector ASC",
    "logfile_errorframes.asc": "Vector ASC",
    "test_CanFdMessage.asc": "Vector ASC",
    "test_CanMessage.blf": "Vector BLF",
    "test_CanMessage_V2_1.trc": "PEAK TRC",
}


@pytest.fixture(scope="module")
def imu_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    t = np.arange(0.0, 5.0, 0.0025)
    path = tmp_path_factory.mktemp("imu") / "imu.csv"
    cols = np.column_stack([t] + [np.sin(t + k) for k in range(6)])
    np.savetxt(path, cols, delimiter=",", header="time,wx,wy,wz,ax,ay,az", comments="")
    return path


def _ids(path: Path) -> set[int]:
    return {
        m.arbitration_id
        for m in can.LogReader(str(path))
        if not (m.is_error_frame or m.is_remote_frame or m.is_fd)
    }


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_foreign_log_is_refused_in_one_line_naming_its_ids(name, imu_csv, tmp_path, capsys):
    path = DATA / name
    out = tmp_path / "out.mcap"
    assert main(["import", str(path), "--imu", str(imu_csv), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, err
    if "channels (" in err:  # several buses, none the vehicle file's can.channel: named
        assert "is none of them: set can.channel" in err, err
    else:  # its classic data frames' ids, as python-can reads them
        assert "no motor frame" in err and all(f"{i:#x}" in err for i in _ids(path)), err
    assert not out.exists()


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_extract_names_the_format_and_the_import_command(name, tmp_path, capsys):
    path = DATA / name
    assert main(["extract", str(path), "-o", str(tmp_path / "t.parquet"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert SAMPLES[name] in err and "tracksense import" in err, err
