"""Feature tables whose window times are not finite (QA dmg 12): train and evaluate refuse
them in one line before the fit, and evaluate leaves no report folder behind."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cli_corpus import assert_one_line, make_table, run_cli

from tracksense.pipeline.extract import write_table

pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


@pytest.mark.parametrize(("column", "value"), [("t_start", math.nan), ("t_end", math.inf)])
def test_non_finite_window_times_refused_before_the_work(tmp_path, column, value):
    table = make_table(np.random.default_rng(1))
    table.loc[3, column] = value
    path = tmp_path / "t.parquet"
    write_table(table, path)
    model = tmp_path / "m.tsm"
    code, err = run_cli(["train", str(path), "--classifier", "gbm", "-o", str(model)])
    assert code == 1 and column in err and "1 of 36" in err
    assert_one_line(code, err)
    assert not model.exists()
    report = tmp_path / "rep"
    argv = ["evaluate", str(path), "--classifier", "gbm", "--report", str(report)]
    code, err = run_cli([*argv, "--folds", "2", "--quiet"])
    assert code == 1 and column in err
    assert not report.exists()


def test_report_of_unwritable_metrics_leaves_no_folder(tmp_path):
    from tracksense.pipeline.report import REQUIRED_KEYS, ReportError, write_report

    metrics = {k: 0 for k in REQUIRED_KEYS} | {"confusion": {"counts": []}, "ece": math.nan}
    out = tmp_path / "rep"
    with pytest.raises(ReportError, match="not valid JSON"):
        write_report(metrics, out)
    assert not out.exists()
