"""Every recording the writer makes carries a run id (the recorder's key and format), so a
run's identity never rests on its file name."""

from __future__ import annotations

import re

import numpy as np

from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.writer import META_RUN_ID, RecordingWriter, new_run_id
from tracksense.drivers.samples import ImuBlock

HEX32 = re.compile(r"[0-9a-f]{32}")


def _write(path, metadata=None):
    with RecordingWriter(path, label="sand", metadata=metadata) as w:
        t = 1_700_000_000 * 10**9 + np.arange(40) * 2_500_000
        acc = np.ones((40, 3))
        w.write_imu_block(ImuBlock(t_ns=t, acc=acc, gyro=acc * 0.01))
    return read_recording(path).metadata


def test_a_recording_written_without_a_run_id_gets_its_own(tmp_path) -> None:
    a, b = _write(tmp_path / "a.mcap"), _write(tmp_path / "b.mcap")
    assert HEX32.fullmatch(a[META_RUN_ID]) and HEX32.fullmatch(b[META_RUN_ID])
    assert a[META_RUN_ID] != b[META_RUN_ID]


def test_a_given_run_id_is_kept(tmp_path) -> None:
    assert _write(tmp_path / "a.mcap", {META_RUN_ID: "0123abcd" * 4})[META_RUN_ID] == "0123abcd" * 4


def test_new_run_id_is_random_or_derived_from_its_key() -> None:
    assert HEX32.fullmatch(new_run_id()) and new_run_id() != new_run_id()
    assert new_run_id("seed 3") == new_run_id("seed 3") != new_run_id("seed 4")
    assert HEX32.fullmatch(new_run_id("seed 3"))
