"""Every place a label enters refuses one that cannot name a class (``unknown``, the answer
for a window not classified, in any case; a blank one), in one line: a segments CSV, a
CSV data set's class folder, ``record`` / ``import --label``."""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

import pytest

from tracksense.errors import ConfigError, TracksenseError

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_import_csv as csv_case  # its CSV writers


def test_segments_csv_label_unknown_refused_naming_the_line(tmp_path) -> None:
    from tracksense.drivers.recording.segments import read_segments

    path = tmp_path / "seg.csv"
    path.write_text("t_start,t_end,label\n0,10,sand\n10,20,Unknown\n")
    with pytest.raises(TracksenseError, match=r"seg\.csv: line 3: label 'Unknown' is the answer"):
        read_segments(path)


def test_class_folder_named_unknown_refused(tmp_path) -> None:
    from tracksense.pipeline.import_csv import import_csv

    for name in ("sand", "UNKNOWN"):
        folder = tmp_path / "src" / name
        csv_case._write(folder, "imu_00.csv", csv_case._imu_frame(0))
        csv_case._write(folder, "pro_00.csv", csv_case._motor_frame(0))
    with pytest.raises(ConfigError, match=r"UNKNOWN/: class folder label 'unknown' is the answer"):
        import_csv(tmp_path / "src", out_dir=tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("value", ["unknown", " Unknown ", "  "])
def test_label_option_refused_by_argparse(tmp_path, value) -> None:
    from tracksense.pipeline.cli import build_parser

    out = tmp_path / "x.mcap"
    for argv in (
        ["record", "--sim", "sand", "-o", str(out), "--label", value],
        ["import", str(tmp_path / "in.bag"), "-o", str(out), "--label", value],
    ):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as exc:
            build_parser().parse_args(argv)
        assert exc.value.code == 2 and "--label" in err.getvalue(), argv
    assert (
        build_parser()
        .parse_args(["record", "--sim", "sand", "-o", str(out), "--label", "unknown terrain"])
        .label
        == "unknown terrain"
    )
