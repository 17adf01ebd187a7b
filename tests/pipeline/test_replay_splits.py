"""replay given the splits of one recorder run, in any order, replays one continuous run
(as extract joins them): the same window rows and decisions as the run written whole, fast
or paced through the engine, raw or decoded; a split missing in the middle, a file given
twice and another run's file are refused in one line, by plan_runs' rules."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracksense.errors import TracksenseError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from split_factory import whole_and_splits

W, H = 2.0, 1.0  # short windows: the 13 s run crosses each split boundary several times


@pytest.fixture(scope="module")
def run(tmp_path_factory, vehicle) -> tuple[Path, list[Path]]:
    """One simulated run written whole, and the same items in 4 s splits of one run id (as
    the recorder rotates: at the first item SPLIT_S after the split's first)."""
    return whole_and_splits(
        tmp_path_factory.mktemp("splits"), vehicle, whole_id="w" * 32, run_id="r" * 32
    )


@pytest.fixture(scope="module")
def model(run):
    """A small gbm on the whole run's windows (two labels by halves: any model will do,
    the test compares two replays of one run)."""
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.extract import extract_files

    table = extract_files([run[0]], window_s=W, hop_s=H, progress=False).table
    table = table[table["valid"]].reset_index(drop=True)
    labels = np.where(np.arange(len(table)) < len(table) // 2, "mud", "sand")
    cols = [c for c in FEATURE_COLUMNS if np.isfinite(table[c].to_numpy(float)).all()]
    return GradientBoostingReference(features=cols, max_iter=5, n_threads=1).fit(table, labels)


def _replay(path, model, **options) -> tuple[pd.DataFrame, list]:
    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline.replay import replay_recording

    rows: list[dict] = []
    got = replay_recording(path, model, window_s=W, hop_s=H, on_row=rows.append, **options)
    frame = rows_to_frame(rows)
    return frame.drop(columns=[c for c in ("recording",) if c in frame]), got


def _same(a: tuple[pd.DataFrame, list], b: tuple[pd.DataFrame, list]) -> None:
    pd.testing.assert_frame_equal(a[0], b[0])
    assert [(d.t_start, d.t_end, d.valid, d.raw_label) for d in a[1]] == [
        (d.t_start, d.t_end, d.valid, d.raw_label) for d in b[1]
    ]
    for x, y in zip(a[1], b[1], strict=True):
        assert x.raw_probabilities == pytest.approx(y.raw_probabilities, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("source", ["raw", "decoded"])
def test_splits_in_any_order_replay_as_the_whole_run(run, model, source) -> None:
    whole, splits = run
    assert len(splits) == 4
    shuffled = [splits[2], splits[0], splits[3], splits[1]]
    ref = _replay(whole, model, source=source)
    assert sum(d.valid for d in ref[1]) >= 5  # windows across the split boundaries
    _same(_replay(shuffled, model, source=source), ref)


def test_paced_splits_through_the_engine_replay_as_the_whole_run(run, model) -> None:
    whole, splits = run
    options = {"source": "raw", "realtime": True, "speed": 200.0}
    _same(_replay(list(reversed(splits)), model, **options), _replay(whole, model, **options))


def test_a_consecutive_subset_of_splits_is_a_run(run, model) -> None:
    from tracksense.pipeline.replay import replay_paths

    _, splits = run
    assert replay_paths([splits[2], splits[1]]) == [str(splits[1]), str(splits[2])]
    rows, decisions = _replay([splits[2], splits[1]], model)
    assert len(decisions) > 0 and len(rows) == len(decisions)


def test_a_split_missing_in_the_middle_is_refused_in_one_line(run, model) -> None:
    _, splits = run
    with pytest.raises(TracksenseError) as err:
        _replay([splits[0], splits[3], splits[1]], model)
    text = str(err.value)
    assert "split 2 of this run missing" in text and str(splits[3]) in text
    assert "\n" not in text


def test_a_file_twice_or_another_runs_file_is_refused_in_one_line(run, model) -> None:
    whole, splits = run
    with pytest.raises(TracksenseError, match="given twice") as err:
        _replay([splits[0], splits[1], splits[0]], model)
    assert "\n" not in str(err.value)
    with pytest.raises(TracksenseError, match="not a split of the run of") as err:
        _replay([splits[0], whole], model)
    assert str(whole) in str(err.value) and "\n" not in str(err.value)


def test_an_unfinished_split_is_skipped_and_named(run, model, tmp_path, caplog) -> None:
    import logging

    from tracksense.pipeline.replay import replay_paths

    _, splits = run
    cut = tmp_path / "run_0004.mcap"  # a last split the recorder was killed in
    cut.write_bytes(splits[0].read_bytes()[:4000])
    with caplog.at_level(logging.WARNING):
        assert replay_paths([splits[3], cut, splits[2]]) == [str(splits[2]), str(splits[3])]
    lines = [r.getMessage() for r in caplog.records if str(cut) in r.getMessage()]
    assert len(lines) == 1 and "unfinished" in lines[0] and "skipped" in lines[0]


def test_cli_replay_of_shuffled_splits_prints_the_whole_runs_decisions(
    run, model, tmp_path, capsys
) -> None:
    """`tracksense replay SPLIT...` (any order) prints the decisions of the run written whole."""
    import json

    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.cli import main

    whole, splits = run
    path = save_model(model, tmp_path / "gbm.tsm")
    args = ["--model", str(path), "--window", f"{W:g}", "--hop", f"{H:g}"]
    assert main(["replay", str(whole), *args]) == 0
    expected = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    shuffled = [str(p) for p in (splits[2], splits[0], *splits[3:], splits[1])]
    assert main(["replay", *shuffled, *args]) == 0
    out, err = capsys.readouterr()
    got = [json.loads(x) for x in out.splitlines()]
    keys = ("window", "valid", "raw_label")
    assert expected and [[x.get(k) for k in keys] for x in got] == [
        [x.get(k) for k in keys] for x in expected
    ]
    assert f"{len(expected)} decisions" in err.splitlines()[-1]
    assert all(p in err.splitlines()[-1] for p in shuffled)


def test_cli_replay_refuses_a_missing_or_foreign_second_file_in_one_line(
    run, model, tmp_path, capsys
) -> None:
    """Only an unfinished split is skipped: a mistyped path or a file that is no recording
    among the splits is an error (exit 1, one line), not a shorter replay with exit 0."""
    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.cli import main

    _, splits = run
    path = save_model(model, tmp_path / "gbm.tsm")
    args = ["--model", str(path), "--window", f"{W:g}", "--hop", f"{H:g}"]
    (tmp_path / "log.asc").write_text(
        "date Mon Jan 1 00:00:00 2024\nbase hex timestamps absolute\n"
    )
    for other in (tmp_path / "run_0002.mcpa", tmp_path / "log.asc"):
        assert main(["replay", str(splits[0]), str(other), *args]) == 1
        out, err = capsys.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1 and str(other) in err, err
