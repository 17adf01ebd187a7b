"""extract: same rows whatever the engine; unreadable recordings are reported and skipped."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

from tracksense.features.table import SETTINGS_KEY
from tracksense.pipeline.cli import main
from tracksense.pipeline.extract import extract_files, read_table

REPO = Path(__file__).resolve().parents[2]
SAMPLES = sorted((REPO / "recordings").glob("*.mcap"))


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> list[Path]:
    bad = tmp_path_factory.mktemp("bad") / "broken.mcap"
    bad.write_bytes(SAMPLES[0].read_bytes()[:4000])  # a recorder killed early
    return [*SAMPLES, bad]


def test_engines_give_identical_tables(files):
    local = extract_files(files, progress=False)
    procs = extract_files(files, workers=2, progress=False)
    dask = extract_files(files, engine="dask", workers=2, progress=False)
    assert len(local.table) > 0
    pd.testing.assert_frame_equal(local.table, procs.table)
    pd.testing.assert_frame_equal(local.table, dask.table)
    for result in (local, procs, dask):
        assert len(result.errors) == 1 and "broken.mcap" in result.errors[0]
    assert set(local.table["recording"]) == {p.stem for p in SAMPLES}
    assert set(local.table["label"]) == {"asphalt", "gravel", "mud", "sand"}


def test_cli_writes_parquet_and_csv_and_reports_skips(files, tmp_path, capsys):
    out = tmp_path / "f.parquet"
    assert main(["extract", *map(str, files), "-o", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "skipped" in err and "broken.mcap" in err and "Traceback" not in err
    table = read_table(out)
    csv = tmp_path / "f.csv"
    assert main(["extract", *map(str, SAMPLES), "-o", str(csv), "--quiet"]) == 0
    pd.testing.assert_frame_equal(
        read_table(csv)[table.columns[:20]], table[table.columns[:20]], check_dtype=False
    )


def test_cli_bad_arguments(tmp_path, capsys):
    assert main(["extract", str(SAMPLES[0]), "-o", str(tmp_path / "f.xlsx")]) == 2
    assert "must end in .parquet or .csv" in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:  # a bad number is bad usage, found by argparse
        main(["extract", str(SAMPLES[0]), "-o", str(tmp_path / "f.csv"), "--hop", "0"])
    assert usage.value.code == 2
    assert main(["extract", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "f.csv")]) == 1
    assert "no such file" in capsys.readouterr().err


# -- streaming reads: damage, far-future stamps ---------------------------------------------
def test_one_damaged_chunk_of_twenty_keeps_95_percent(tmp_path, vehicle):
    """One byte flipped in chunk 3 of 20: every other chunk is extracted; the windows
    across the hole are invalid, the others are as in the intact file."""
    from recording_factory import chunk_offsets, flip, twenty_chunks

    from tracksense.pipeline.extract_recording import extract_recording

    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    intact, damaged = tmp_path / "a" / "run.mcap", tmp_path / "b" / "run.mcap"
    twenty_chunks(intact, vehicle)
    damaged.write_bytes(intact.read_bytes())
    start, length = chunk_offsets(damaged)[2]
    flip(damaged, start + length // 2)
    good = extract_recording(intact, window_s=1.0, hop_s=1.0)
    got = extract_recording(damaged, window_s=1.0, hop_s=1.0)
    assert good["valid"].all() and len(good) == 20
    assert got["valid"].sum() >= 0.95 * len(good)
    assert got["n_imu"].sum() >= 0.95 * good["n_imu"].sum()
    # the window of the lost second holds no sample: it is not a row; the others equal
    assert 2.0 not in set(got["t_start"])
    same = good[good["t_start"] != 2.0].reset_index(drop=True)
    pd.testing.assert_frame_equal(got.reset_index(drop=True), same)


def test_far_future_block_costs_its_own_windows_only(tmp_path, vehicle):
    """A 4.5 s recording whose last block is stamped 30 years later: the windows follow the
    data (memory asserted on the traced allocations, not on the process)."""
    import tracemalloc

    from recording_factory import HALF_S, T0, write_blocks

    from tracksense.pipeline.extract_recording import extract_recording

    path = tmp_path / "future.mcap"
    years30 = 30 * 365 * 86400 * 10**9
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(8)] + [T0 + years30])
    tracemalloc.start()
    try:
        table = extract_recording(path, window_s=1.0, hop_s=0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # 4 s of data: 7 windows; the lone block: windows that hold it (at most 2 + 1 edge)
    assert 7 <= len(table) <= 11
    assert table["t_start"].max() > 9e8
    assert peak < 64 * 2**20  # a span-sized window grid alone is 1.9e9 windows


def test_engine_dask_without_dask_names_the_extra(monkeypatch, tmp_path, capsys):
    # None in sys.modules makes the import fail as on a machine without the extra
    for name in ("dask.distributed", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)
    out = tmp_path / "f.parquet"
    assert main(["extract", str(SAMPLES[0]), "-o", str(out), "--engine", "dask"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "tracksense[dask]" in err and "dask.distributed" in err
    assert not out.exists()


# -- the table as columns: written without pandas ----------------------------------------
def test_parquet_from_columns_reads_back_as_the_dataframe_would(files, tmp_path):
    """write_result (pyarrow from the numpy columns) and write_table (the DataFrame) give
    files that read back equal, settings included."""
    from tracksense.pipeline.extract import write_result, write_table

    result = extract_files(SAMPLES, progress=False)
    by_frame, by_columns = tmp_path / "frame.parquet", tmp_path / "columns.parquet"
    write_table(result.table, by_frame)
    write_result(result, by_columns)
    a, b = read_table(by_frame), read_table(by_columns)
    pd.testing.assert_frame_equal(a, b)
    assert a.attrs == b.attrs and a.attrs
    assert result.rows == len(a) and result.valid == int(a["valid"].sum())
    assert result.recordings == {p.stem for p in SAMPLES}


def test_extract_cli_does_not_import_pandas(tmp_path):
    """extract writes its Parquet table from numpy columns: pandas (~45 MiB of a process
    whose target is 150 MiB) is never imported."""
    import subprocess

    out = tmp_path / "f.parquet"
    code = (
        "import sys; from tracksense.pipeline.cli import main; "
        f"code = main(['extract', {str(SAMPLES[0])!r}, '-o', {str(out)!r}, '--quiet']); "
        "print(code, 'pandas' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.split()[-2:] == ["0", "False"], done.stderr[-500:]
    assert len(read_table(out)) > 0


def test_extract_cli_writes_without_the_cloud_filesystems(tmp_path):
    """extract writes a local file: pyarrow's S3, GCS, Azure and HDFS support (~3.3 MiB)
    are not loaded for it, the table reads back with its settings, and the cloud modules
    stay importable afterwards (only marked absent while pyarrow.parquet loaded)."""
    import subprocess

    out = tmp_path / "f.parquet"
    code = (
        "import sys; from tracksense.pipeline.cli import main; "
        f"code = main(['extract', {str(SAMPLES[0])!r}, '-o', {str(out)!r}, '--quiet']); "
        "loaded = [m for m in ('pyarrow._s3fs', 'pyarrow._gcsfs') if sys.modules.get(m)]; "
        "import pyarrow._gcsfs; "
        "print(code, 'pyarrow.parquet' in sys.modules, len(loaded))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.split()[-3:] == ["0", "True", "0"], done.stderr[-500:]
    table = read_table(out)
    assert len(table) > 0 and table.attrs.get(SETTINGS_KEY) is not None


def test_same_stem_in_dated_folders_are_distinct_runs(tmp_path, capsys):
    """day1/asphalt.mcap and day2/asphalt.mcap: two runs, named by their folders."""
    for day, src in (("day1", SAMPLES[0]), ("day2", SAMPLES[1])):
        (tmp_path / day).mkdir()
        (tmp_path / day / "asphalt.mcap").write_bytes(src.read_bytes())
    files = [str(tmp_path / d / "asphalt.mcap") for d in ("day1", "day2")]
    out = tmp_path / "f.parquet"
    assert main(["extract", *files, "-o", str(out), "--quiet"]) == 0
    table = read_table(out)
    alone = [len(extract_files([f], progress=False).table) for f in SAMPLES[:2]]
    assert table["recording"].value_counts().to_dict() == dict(
        zip(["day1/asphalt", "day2/asphalt"], alone, strict=True)
    )
    for _, run in table.groupby("recording"):  # each run's windows once, in order
        assert run["t_start"].is_unique and run["t_start"].is_monotonic_increasing
    # unique stems keep their stem
    assert set(extract_files(SAMPLES[:2], progress=False).table["recording"]) == {
        p.stem for p in SAMPLES[:2]
    }


def test_the_same_file_twice_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(SAMPLES[0].parent)
    out = tmp_path / "f.parquet"
    assert main(["extract", SAMPLES[0].name, f"./{SAMPLES[0].name}", "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "given twice" in err and len(err.splitlines()) == 1 and not out.exists()


def test_config_of_another_vehicle_warns_once_naming_both(caplog):
    import logging

    from tracksense.config import load_vehicle_config

    husky = load_vehicle_config("husky")
    with caplog.at_level(logging.WARNING):
        extract_files([SAMPLES[0]], config_source="husky", progress=False)
    lines = [r.getMessage() for r in caplog.records if "recorded with vehicle" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert "'maXXII'" in lines[0] and repr(husky.name) in lines[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING):  # the recording's own vehicle: no such line
        extract_files([SAMPLES[0]], progress=False)
    assert not [r for r in caplog.records if "recorded with vehicle" in r.getMessage()]


def test_a_copy_of_a_recording_in_another_folder_is_refused(tmp_path, capsys):
    (tmp_path / "day2").mkdir()
    copy = tmp_path / "day2" / "other_name.mcap"
    copy.write_bytes(SAMPLES[0].read_bytes())
    out = tmp_path / "f.parquet"
    assert main(["extract", str(SAMPLES[0]), str(SAMPLES[1]), str(copy), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert f"{copy}: the same bytes as {SAMPLES[0]}" in err and len(err.splitlines()) == 1
