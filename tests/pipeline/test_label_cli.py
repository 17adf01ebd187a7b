"""``tracksense label``: segments onto a copy of a simulated run with a terrain change, then
extract, train and evaluate leave the windows across the change out."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.pipeline.cli import main
from tracksense.pipeline.extract import write_table
from tracksense.pipeline.extract_recording import extract_recording
from tracksense.pipeline.label import default_output
from tracksense.pipeline.simulate.run import START_NS, simulate_recording

CHANGE_S = 12.0  # asphalt for 12 s, then gravel
DURATION_S = 24.0
WINDOW_S, HOP_S = 2.0, 0.5


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, float]:
    """A simulated run whose terrain changes at CHANGE_S, and that change in seconds from
    its first sample (the time base of a segments CSV)."""
    from tracksense.drivers.recording.segments import recording_span

    path = tmp_path_factory.mktemp("label") / "run.mcap"
    config = load_vehicle_config()
    schedule = [("asphalt", CHANGE_S), ("gravel", DURATION_S - CHANGE_S)]
    simulate_recording(config, schedule, DURATION_S, path, seed=3, keep_raw=False)
    origin = recording_span(path).origin_ns
    return path, (START_NS + CHANGE_S * 1e9 - origin) / 1e9


def _segments(tmp_path: Path, change: float, end: float) -> Path:
    p = tmp_path / "segments.csv"
    p.write_text(f"t_start,t_end,label\n0,{change:.9f},asphalt\n{change:.9f},{end},gravel\n")
    return p


def test_label_then_extract_marks_the_windows_across_the_change(run, tmp_path, capsys):
    path, change = run
    before = _digest(path)
    src = tmp_path / path.name
    src.write_bytes(path.read_bytes())
    csv = _segments(tmp_path, change, DURATION_S - 0.5)
    assert main(["label", str(src), "--segments", str(csv)]) == 0
    assert "2 segments (2 labels, 1 unlabelled gaps)" in capsys.readouterr().out
    out = default_output(src)
    assert out == tmp_path / "run.labelled.mcap" and out.is_file()
    assert _digest(src) == before  # the original is kept as it was

    table = extract_recording(out, window_s=WINDOW_S, hop_s=HOP_S)
    a, b = table["t_start"].to_numpy(), table["t_end"].to_numpy()
    across = (a < change) & (b > change)
    assert across.sum() == round(WINDOW_S / HOP_S)  # every window holding the change
    assert list(table["label_mixed"]) == list(across | ((a < DURATION_S - 0.5) & (b > 23.5)))
    assert set(table.loc[b <= change, "label"]) == {"asphalt"}
    inside = (a >= change) & (b <= DURATION_S - 0.5)
    assert set(table.loc[inside, "label"]) == {"gravel"}
    assert (table.loc[~table["label_mixed"], "label_fraction"] == 1.0).all()
    frac = table.loc[across, "label_fraction"].to_numpy()
    expect = np.maximum(change - a[across], b[across] - change) / WINDOW_S
    assert frac == pytest.approx(expect, abs=1e-6)
    # the simulator's own label messages (at the schedule's times) give the same labels
    own = extract_recording(path, window_s=WINDOW_S, hop_s=HOP_S)
    keep = b <= DURATION_S - 0.5
    assert list(own["label"][keep]) == list(table["label"][keep])
    assert list(own["label_mixed"][keep]) == list(table["label_mixed"][keep])


def test_train_and_evaluate_leave_the_mixed_windows_out(run, tmp_path, capsys):
    from tracksense.pipeline.cross_validation import evaluate_table

    path, change = run
    csv = _segments(tmp_path, change, DURATION_S)
    out = tmp_path / "l.mcap"
    assert main(["label", str(path), "--segments", str(csv), "-o", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    table = extract_recording(out, window_s=WINDOW_S, hop_s=HOP_S)
    mixed = int((table["label_mixed"] & table["valid"]).sum())
    assert mixed == round(WINDOW_S / HOP_S)
    parquet = tmp_path / "f.parquet"
    write_table(table, parquet)
    model = tmp_path / "m.tsm"
    argv = ["train", str(parquet), "--classifier", "gbm", "--no-calibration", "--no-gate"]
    assert main([*argv, "-o", str(model)]) == 0
    line = capsys.readouterr().out
    fitted = int((table["valid"] & ~table["label_mixed"] & (table["label"] != "")).sum())
    assert f"gbm: {fitted} windows ({mixed} spanning a label change left out)" in line
    metrics = evaluate_table(table, "gbm", cv="window", folds=2, calibrated=False, gate=False)
    assert metrics["mixed_windows_left_out"] == mixed
    assert metrics["n_windows"] == fitted


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (b"0,5,asphalt\n", "lacks t_start, t_end, label"),
        (b"t_start,t_end,label\n0,10,asphalt\n5,20,gravel\n", "line 3: starts at 5 s, inside"),
        (b"t_start,t_end,label\nnan,10,asphalt\n", "line 2: t_start 'nan' is not finite"),
        (b"t_start,t_end,label\n10,5,asphalt\n", "line 2: t_start 10 s is not before t_end 5"),
        (b"\x00\xff\xfe\x89garbage\x00", "not a UTF-8 text CSV"),
        (b"t_start,t_end,label\n0,99,asphalt\n", "segment 1 (asphalt, 0-99 s) ends after"),
    ],
)
def test_bad_segments_are_one_line_exit_1_and_nothing_written(
    run, tmp_path, capsys, text, expected
):
    path, _ = run
    before = _digest(path)
    csv = tmp_path / "bad.csv"
    csv.write_bytes(text)
    out = tmp_path / "out.mcap"
    assert main(["label", str(path), "--segments", str(csv), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("tracksense label: error: ") and expected in err
    assert err.count("\n") == 1
    assert not out.exists() and _digest(path) == before


def test_refuses_to_overwrite_its_inputs_as_a_usage_error(run, tmp_path, capsys):
    path, change = run
    before = _digest(path)
    csv = _segments(tmp_path, change, DURATION_S)
    link = tmp_path / "link.mcap"
    link.symlink_to(path)
    hard = tmp_path / "hard.mcap"
    os.link(path, hard)
    # the recording, a symlink or hard link to it, and the CSV: one exit code, one message
    for target in (path, link, hard, csv):
        argv = ["label", str(path), "--segments", str(csv), "-o", str(target), "--overwrite"]
        assert main(argv) == 2, target
        err = capsys.readouterr().err
        assert f"-o {target}: the output is the input" in err and err.count("\n") == 1
    assert _digest(path) == before


def test_an_existing_default_output_is_named_as_the_default(run, tmp_path, capsys):
    path, change = run
    src = tmp_path / path.name
    src.write_bytes(path.read_bytes())
    csv = _segments(tmp_path, change, DURATION_S)
    out = default_output(src)
    out.write_bytes(b"an earlier labelled copy")
    assert main(["label", str(src), "--segments", str(csv), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{out} (the default output) exists: --overwrite, or -o another file" in err
    assert "-o " + str(out) not in err and out.read_bytes() == b"an earlier labelled copy"
    assert main(["label", str(src), "--segments", str(csv), "--quiet", "--overwrite"]) == 0
    assert out.read_bytes() != b"an earlier labelled copy"


def test_output_folder_is_checked_before_the_work(run, tmp_path, capsys):
    path, change = run
    csv = _segments(tmp_path, change, DURATION_S)
    with pytest.raises(SystemExit) as exit_:
        main(["label", str(path), "--segments", str(csv), "-o", str(tmp_path / "no" / "x.mcap")])
    assert exit_.value.code == 2 and "does not exist" in capsys.readouterr().err


def test_a_file_that_is_not_a_recording_is_one_line(tmp_path, capsys):
    bogus = tmp_path / "x.mcap"
    bogus.write_bytes(b"not mcap at all")
    csv = tmp_path / "s.csv"
    csv.write_text("t_start,t_end,label\n0,1,a\n")
    assert main(["label", str(bogus), "--segments", str(csv)]) == 1
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and err.count("\n") == 1
    assert not default_output(bogus).exists()
