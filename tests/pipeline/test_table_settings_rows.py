"""A Parquet table whose rows contradict the extraction settings it carries: two tables
of 1 s and 2 s windows, written by the project's writer and concatenated by pyarrow (the
concatenation keeps the first file's settings). train and evaluate refuse it in one line,
as they refuse a mix without settings; a consistent table with settings passes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_corpus import assert_one_line, make_table, run_cli

FAST = ["--no-calibration", "--no-gate"]


def _extract(tmp_path, window_s: float):
    """A table of ``window_s`` windows with its settings, written by write_table."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.table import TableSettings, attach_settings
    from tracksense.pipeline.table_io import write_table

    table = make_table(np.random.default_rng(int(window_s)))
    table["t_start"] = table["t_start"] * window_s
    table["t_end"] = table["t_start"] + window_s
    settings = TableSettings.of_extraction(
        load_vehicle_config("maxxii"), window_s=window_s, hop_s=window_s
    )
    path = tmp_path / f"w{window_s:g}.parquet"
    return write_table(attach_settings(table, settings), path)


def _argvs(path, tmp_path):
    return (
        ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *FAST],
        ["evaluate", path, "--classifier", "gbm", "--folds", "2", "--report", tmp_path / "r",
         *FAST],
    )  # fmt: skip


def test_a_concatenation_of_two_window_lengths_with_settings_is_refused(tmp_path):
    one, two = _extract(tmp_path, 1.0), _extract(tmp_path, 2.0)
    a, b = pq.read_table(one), pq.read_table(two)
    recording = b.schema.get_field_index("recording")
    b = b.set_column(recording, "recording", pa.array([f"{r}_w2" for r in b["recording"]]))
    concat = pa.concat_tables([a, b.replace_schema_metadata(a.schema.metadata)])
    assert concat.schema.metadata == a.schema.metadata  # the first file's settings
    path = tmp_path / "concat.parquet"
    pq.write_table(concat, path)
    for argv in _argvs(path, tmp_path):
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        assert code == 1 and "mixes window lengths" in err, err
        assert "36 windows of 1 s, 36 of 2 s" in err and "settings say 1 s" in err
    # each table alone passes train
    code, err = run_cli(_argvs(two, tmp_path)[0])
    assert code == 0, err


def test_rows_of_another_length_than_the_settings_and_jitter(tmp_path):
    from tracksense.errors import FeatureError
    from tracksense.features.table import attach_settings, table_settings, table_windowing
    from tracksense.pipeline.table_io import read_table

    table = read_table(_extract(tmp_path, 2.0))
    assert table_windowing(table)["window_s"] == 2.0
    settings = table_settings(table)
    wrong = attach_settings(table.copy(), dataclasses.replace(settings, window_s=1.0))
    with pytest.raises(FeatureError, match=r"has windows of \(t_end - t_start: 36 windows of 2 s"):
        table_windowing(wrong)
    # within WINDOW_TOLERANCE (2 %) is the same length; NaN times are not a length
    jitter = table.copy()
    jitter["t_end"] += np.random.default_rng(1).uniform(-0.02, 0.02, len(jitter))
    jitter.loc[0, "t_end"] = np.nan
    assert table_settings(jitter) == settings
