"""Inputs that are not regular files, numbers float() would stretch, CSV rows with an
extra field or a control character (QA dmg 6, 15): one line, before the work, no hang
(a FIFO nobody writes would block an open forever; stat names it first)."""

from __future__ import annotations

import os

import pytest
from cli_corpus import assert_one_line, run_cli

from tracksense.drivers.recording.segments import SegmentsError, read_segments

pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


def test_fifo_and_folder_inputs_named(corpus, tmp_path):
    fifo, folder = tmp_path / "p", tmp_path / "d.tsm"
    os.mkfifo(fifo)
    folder.mkdir()
    rec, out = str(corpus["rec"]), str(tmp_path / "x.mcap")
    cases = [
        (["simulate", "--config", f"{fifo}", "--terrain", "sand", "-o", out], "FIFO"),
        (["label", rec, "--segments", str(fifo), "-o", out], "FIFO"),
        (["replay", rec, "--model", str(fifo)], "FIFO (named pipe), not a model file"),
        (["replay", rec, "--model", str(folder)], "a folder, not a model file"),
        (["train", str(folder), "--classifier", "gbm", "-o", str(tmp_path / "m.tsm")], "folder"),
        (["train", str(fifo), "--classifier", "gbm", "-o", str(tmp_path / "m.tsm")], "FIFO"),
    ]
    for argv, expected in cases:
        code, err = run_cli(argv)
        assert code == 1 and expected in err, (argv, err)
        assert_one_line(code, err, argv)
    code, err = run_cli(["replay", rec, "--model", str(tmp_path / "none.tsm")])
    assert code == 1 and "no such model file" in err


@pytest.mark.parametrize("value", ["2_0", "\uff12", "\u0662"])
def test_window_number_plain_ascii(corpus, tmp_path, value):
    out = tmp_path / "w.parquet"
    code, err = run_cli(["extract", str(corpus["rec"]), "-o", str(out), "--window", value])
    assert code == 2 and "--window" in err and "not a number" in err
    assert not out.exists()


@pytest.mark.parametrize(
    ("rows", "expected"),
    [
        ("0,5,sand,extra\n", "line 2: 4 fields, expected 3"),
        ("1_0,15,sand\n", "line 2: t_start '1_0' is not a number"),
        ("0,\uff11\uff15,sand\n", "line 2: t_end"),
        ('0,15,"mu\nd"\n', "control character"),
        ("0,15,sa\x01nd\n", "control character"),
    ],
)
def test_segments_csv_rows(tmp_path, rows, expected):
    path = tmp_path / "s.csv"
    path.write_text("t_start,t_end,label\n" + rows, encoding="utf-8")
    with pytest.raises(SegmentsError, match=expected):
        read_segments(path)


def test_segments_csv_plain_rows_read(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("t_start,t_end,label\n0,1.5e0,sand\n 2 , 3 ,mud\n")
    assert [(s.t_start, s.t_end, s.label) for s in read_segments(path)] == [
        (0.0, 1.5, "sand"),
        (2.0, 3.0, "mud"),
    ]


def test_record_label_with_a_newline_refused(tmp_path):
    out = tmp_path / "r.mcap"
    code, err = run_cli(["record", "--sim", "sand", "--label", "mu\nd", "-o", str(out)])
    assert code == 2 and "control character" in err
    assert_one_line(code, err)
    assert not out.exists()


@pytest.mark.parametrize("value", ["1_0", "\u0661"])
def test_import_offset_plain_ascii(corpus, tmp_path, value):
    out = tmp_path / "i.mcap"
    argv = ["import", str(corpus["rec"]), "-o", str(out), f"--imu-offset={value}"]
    code, err = run_cli(argv)
    assert code == 2 and "--imu-offset" in err and "not a number" in err
    assert not out.exists()
