"""plan_runs: the names of runs and which inputs are refused, on small real recordings."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tracksense.drivers.recording.writer import META_RUN_ID, META_SPLIT_INDEX, RecordingWriter
from tracksense.drivers.samples import ImuBlock
from tracksense.errors import TracksenseError
from tracksense.pipeline.runs import plan_runs

T0 = 1_700_000_000_000_000_000


def _rec(path: Path, run_id: str = "", split: int | None = None, seed: int = 0) -> Path:
    """A closed recording of 1 s of IMU samples with a run id and split index (when given)."""
    meta = {META_RUN_ID: run_id} if run_id else {}
    if split is not None:
        meta[META_SPLIT_INDEX] = str(split)
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    with RecordingWriter(path, label="sand", metadata=meta) as w:
        t = T0 + (split or 0) * 10**9 + np.arange(400) * 2_500_000
        acc = rng.normal(size=(400, 3))
        w.write_imu_block(ImuBlock(t_ns=t, acc=acc, gyro=acc * 0.01))
    return path


def _names(paths) -> list[str]:
    return [r.name for r in plan_runs(paths)]


def test_names_are_those_of_the_links_not_of_their_targets(tmp_path):
    """A git-annex / DVC layout: named files link to content-addressed objects."""
    store = tmp_path / "store"
    a = _rec(store / "SHA256E-s1--aaaa.mcap", seed=1)
    b = _rec(store / "SHA256E-s2--bbbb.mcap", seed=2)
    (tmp_path / "data").mkdir()
    sand, mud = tmp_path / "data" / "sand_00.mcap", tmp_path / "data" / "mud_00.mcap"
    sand.symlink_to(os.path.relpath(a, sand.parent))
    mud.symlink_to(os.path.relpath(b, mud.parent))
    assert _names([sand, mud]) == ["sand_00", "mud_00"]
    with pytest.raises(TracksenseError, match="given twice"):  # a link and its target
        plan_runs([sand, a])


def test_folders_and_unreadable_files_of_one_size_are_left_to_their_extraction(tmp_path):
    """The copy check hashes regular files it can read; the rest are named by extraction."""
    x, y = tmp_path / "x", tmp_path / "y"
    x.mkdir(), y.mkdir()  # one st_size (4096 on ext4)
    assert _names([x, y]) == ["x", "y"]
    if os.geteuid() != 0:  # root reads a file of mode 000
        a, b = _rec(tmp_path / "a.mcap"), tmp_path / "b.mcap"
        b.write_bytes(a.read_bytes())
        b.chmod(0)
        assert _names([a, b]) == ["a", "b"]


def test_empty_and_foreign_files_are_no_copies_of_each_other(tmp_path):
    """Two 0-byte starts of a crashed recorder, two equal CSV files: each is reported by its
    extraction (not a recording), not refused as a copy, and the good run still extracts."""
    good = _rec(tmp_path / "good.mcap")
    e1, e2 = tmp_path / "e1.mcap", tmp_path / "e2.mcap"
    e1.touch(), e2.touch()
    c1, c2 = tmp_path / "c1.csv", tmp_path / "c2.csv"
    c1.write_text("t,x\n0,1\n"), c2.write_text("t,x\n0,1\n")
    assert _names([good, e1, e2, c1, c2]) == ["good", "e1", "e2", "c1", "c2"]


def test_a_joined_run_and_a_file_of_its_base_name_keep_distinct_names(tmp_path):
    """run_0000..0002 joined is "run"; beside an unsplit run.mcap it keeps its split range."""
    single = _rec(tmp_path / "run.mcap", "R2", seed=9)
    splits = [_rec(tmp_path / f"run_{i:04d}.mcap", "R1", i, seed=i) for i in range(3)]
    runs = plan_runs([single, *splits])
    assert [r.name for r in runs] == ["run", "run_0000-0002"]
    assert runs[1].paths == tuple(map(str, splits))
    assert _names(splits) == ["run"]  # alone, the plain base
    other = _rec(tmp_path / "run.MCAP", "R3", seed=8)  # one base, two suffixes: the file names
    assert _names([single, other]) == ["run.mcap", "run.MCAP"]


def test_an_unfinished_file_between_two_splits_is_its_own_run(tmp_path):
    """run_0002.mcap unfinished (recorder killed) and its recovered copy beside it: in glob
    order the unfinished file lies between splits 1 and 2; the splits still join (3 of 4
    files), the unfinished file is left to its extraction, which reports it by name."""
    s = [_rec(tmp_path / f"run_{i:04d}.mcap", "R9", i, seed=i) for i in range(3)]
    recovered = tmp_path / "run_0002_recovered.mcap"
    s[2].rename(recovered)
    s[2].write_bytes(recovered.read_bytes()[: recovered.stat().st_size // 2])
    runs = plan_runs([s[0], s[1], s[2], recovered])
    assert [(r.name, len(r.paths)) for r in runs] == [("run", 3), ("run_0002", 1)]
    assert runs[0].paths == tuple(map(str, (s[0], s[1], recovered)))


def test_splits_in_any_order_join_by_split_index(tmp_path):
    """`find` order, or glob order past split 9999 (run_10000 sorts before run_9998): the
    splits of a run join by their split index; a missing one is still refused."""
    from tracksense.drivers.recorder import split_path

    base = tmp_path / "long" / "run.mcap"
    s = {i: _rec(split_path(base, i), "RL", i, seed=i) for i in (9998, 9999, 10000, 10001)}
    assert s[10000].name == "run_10000.mcap"  # what the recorder writes past 9999
    other = _rec(tmp_path / "other.mcap", "RO")
    assert _names(sorted(s.values())) == ["run"]  # glob order
    runs = plan_runs([s[10000], other, s[9998], s[10001], s[9999]])  # placed at its first
    assert [r.name for r in runs] == ["run", "other"]
    assert runs[0].paths == tuple(str(s[i]) for i in sorted(s))
    assert _names([s[10001], s[10000]]) == ["run"]  # a run's later splits only
    with pytest.raises(TracksenseError, match="split 9999 of this run missing"):
        plan_runs([s[10000], s[9998]])
