"""extract: the splits of one recorder run are read as one continuous run."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader

from tracksense.drivers.recording.writer import META_RUN_ID, META_SPLIT_INDEX
from tracksense.pipeline.cli import main
from tracksense.pipeline.extract import extract_files, read_table

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from split_factory import SPLIT_S, whole_and_splits, write_items

W, H = 2.0, 1.0  # short windows: a 13 s run crosses each split boundary several times


@pytest.fixture(scope="module")
def run(tmp_path_factory, vehicle) -> tuple[Path, list[Path]]:
    """One simulated run written whole, and the same run in 4 s splits (as the recorder
    rotates: at the first item SPLIT_S after the split's first item)."""
    return whole_and_splits(tmp_path_factory.mktemp("splits"), vehicle, whole_id="w", run_id="r1")


def _items_of(path: Path) -> list:
    """The raw CAN frames and serial reads of a recording, in host-time order."""
    import heapq

    from tracksense.drivers.recording.reader import read_raw_can, read_raw_serial

    return list(
        heapq.merge(
            read_raw_can(path).frames(), read_raw_serial(path).chunks(), key=lambda i: i.t_ns
        )
    )


def test_splits_are_one_run_with_windows_across_the_boundaries(run):
    whole, splits = run
    assert len(splits) == 4
    for p in splits:  # the run id and split index are in each file's metadata
        with open(p, "rb") as f:
            meta = next(
                m.metadata for m in make_reader(f).iter_metadata() if m.name == "tracksense"
            )
        assert meta[META_RUN_ID] == "r1" and meta[META_SPLIT_INDEX] == p.stem[-1]
    joined = extract_files(splits, window_s=W, hop_s=H, progress=False).table
    ref = extract_files([whole], window_s=W, hop_s=H, progress=False).table
    assert set(joined["recording"]) == {"run"}
    assert len(joined) == len(ref) > 0
    for k in (1, 2, 3):  # windows over each split boundary
        edge = k * SPLIT_S
        assert ((joined["t_start"] < edge - H / 2) & (joined["t_end"] > edge + H / 2)).any()
    np.testing.assert_allclose(joined["t_start"], ref["t_start"])
    pd.testing.assert_frame_equal(joined.drop(columns="recording"), ref.drop(columns="recording"))


def test_splits_out_of_order_are_read_in_split_order(run):
    """`find` order: the splits join by their split index, with the same windows."""
    _, splits = run
    shuffled = [splits[2], splits[0], splits[3], splits[1]]
    got = extract_files(shuffled, window_s=W, hop_s=H, progress=False)
    ref = extract_files(splits, window_s=W, hop_s=H, progress=False)
    assert [r.paths for r in got.runs] == [tuple(map(str, splits))]
    assert set(got.table["recording"]) == {"run"} and len(got.table) > 0
    pd.testing.assert_frame_equal(got.table, ref.table)


def test_split_missing_or_given_twice_is_refused(run, tmp_path, capsys, vehicle):
    _, splits = run
    out = tmp_path / "f.parquet"
    for files, words in (
        ([splits[0], splits[2], splits[3]], "split 1 of this run missing"),
        ([splits[3], splits[0], splits[1]], "split 2 of this run missing"),
        ([splits[0], splits[1], splits[0].with_name("x.mcap")], None),
    ):
        if words is None:  # split 0 again, other bytes (a partial copy): the same recording
            head = _items_of(splits[0])[:400]
            meta = {META_RUN_ID: "r1", META_SPLIT_INDEX: "0"}
            write_items(files[2], vehicle, head, meta)
            words = "the same recording as"
        assert main(["extract", *map(str, files), "-o", str(out), "--window", "2"]) == 1
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_the_splits_cli_extracts_a_run_longer_than_one_split(run, tmp_path, capsys):
    """12 s in 4 s splits with 10 s windows: no split holds a window, the run does."""
    _, splits = run
    out = tmp_path / "f.parquet"
    assert main(["extract", *map(str, splits), "-o", str(out), "--quiet"]) == 0
    table = read_table(out)
    assert len(table) >= 1 and set(table["recording"]) == {"run"}
    assert "from 1/1 recordings" in capsys.readouterr().out
