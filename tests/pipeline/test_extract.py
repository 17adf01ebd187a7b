"""extract: same rows whatever the engine; unreadable recordings are reported and skipped."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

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
    assert main(["extract", str(SAMPLES[0]), "-o", str(tmp_path / "f.xlsx")]) == 1
    assert "must end in .parquet or .csv" in capsys.readouterr().err
    with pytest.raises(SystemExit) as usage:  # a bad number is bad usage, found by argparse
        main(["extract", str(SAMPLES[0]), "-o", str(tmp_path / "f.csv"), "--hop", "0"])
    assert usage.value.code == 2
    assert main(["extract", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "f.csv")]) == 1
    assert "no such file" in capsys.readouterr().err
