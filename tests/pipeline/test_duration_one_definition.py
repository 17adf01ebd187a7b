"""One duration per recording: inspect, read_recording and label agree (QA 14).

The definition (drivers/recording/segments.py): first IMU or motor sample to the latest of
their last samples plus one mean sample period of that stream.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.segments import recording_span
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock, MotorBlock
from tracksense.errors import TracksenseError
from tracksense.pipeline.cli import main

T0 = 10**18
IMU_OFFSET_NS = 1_200_000  # the IMU starts 1.2 ms after the motors, as on a real bus
# motors: 150 samples at 100 Hz, 0-1.49 s, end 1.50 s; IMU: 600 at 400 Hz from 1.2 ms,
# last 1.4987 s, end 1.5012 s: the recording lasts 1.5012 s.
DURATION_S = 0.0012 + 600 * 0.0025


@pytest.fixture()
def run(tmp_path: Path, vehicle) -> Path:
    path = tmp_path / "run.mcap"
    with RecordingWriter(path, vehicle=vehicle, label="sand") as w:
        tm = T0 + np.arange(150) * 10_000_000
        cur, sp = np.full(150, 20.0), np.full(150, 6.8)
        w.write_motor_block(MotorBlock(tm, cur, cur, sp, sp, sp * 0.11, sp * 0.11, sp + 5))
        ti = T0 + IMU_OFFSET_NS + np.arange(600) * 2_500_000
        acc = np.tile([0.0, 0.0, 9.81], (600, 1))
        w.write_imu_block(ImuBlock(t_ns=ti, acc=acc, gyro=acc * 0.0))
    return path


def test_inspect_reader_and_label_quote_one_duration(run, capsys):
    assert main(["inspect", "--json", str(run)]) == 0
    inspected = json.loads(capsys.readouterr().out)["duration_s"]
    assert main(["inspect", str(run)]) == 0
    assert f"duration   {DURATION_S:.3f} s" in capsys.readouterr().out
    assert inspected == pytest.approx(DURATION_S, abs=1e-9)
    assert read_recording(run).duration_s == pytest.approx(DURATION_S, abs=1e-9)
    assert recording_span(run).duration_s == pytest.approx(DURATION_S, abs=1e-9)


def _label(tmp_path: Path, run: Path, rows: str, capsys) -> tuple[int, str, str]:
    seg = tmp_path / "seg.csv"
    seg.write_text("t_start,t_end,label\n" + rows)
    out_path = str(tmp_path / "out.mcap")  # written again by each call: --overwrite
    rc = main(["label", str(run), "--segments", str(seg), "-o", out_path, "--overwrite"])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_segments_to_the_end_leave_no_gap(tmp_path, run, capsys):
    """QA 14: 0-20, 20-40, 40-60 on a 60 s run printed '1 unlabelled gaps'."""
    for end in (1.5, DURATION_S):  # the nominal length, the duration: no sample after either
        rc, out, err = _label(tmp_path, run, f"0,0.75,grass\n0.75,{end!r},mud\n", capsys)
        assert rc == 0, err
        assert "(2 labels, 0 unlabelled gaps)" in out
        labels = read_recording(tmp_path / "out.mcap").labels["label"].tolist()
        assert labels == ["grass", "mud"]
    # a segment ending before the last samples: the rest is a gap
    rc, out, _ = _label(tmp_path, run, "0,0.75,grass\n0.75,1.49,mud\n", capsys)
    assert rc == 0 and "(2 labels, 1 unlabelled gaps)" in out
    # past the duration inspect quotes: refused, naming it
    rc, _, err = _label(tmp_path, run, "0,1.5013,grass\n", capsys)
    assert rc == 1 and f"({DURATION_S:.3f} s of data)" in err
    # the duration as inspect quotes it (to the ms) is the end, a little past the exact one
    from tracksense.drivers.recording.segments import Segment, check_segments_within

    exact = 245.99999999985  # QA: 'ends after ... (246.000 s of data)' for 0-246 s
    check_segments_within([Segment(0.0, float(f"{exact:.3f}"), "grass")], exact)
    with pytest.raises(TracksenseError, match=r"ends after"):
        check_segments_within([Segment(0.0, 246.001, "grass")], exact)
