"""evaluate --report: the report folder may be new, its parent must exist (as -o's folder)."""

from __future__ import annotations

import pytest

from tracksense.pipeline.cli import main


def test_report_in_a_missing_folder_is_refused_before_the_work(tmp_path, capsys) -> None:
    # the table is never read: the option is refused by argparse first (exit 2, one line)
    report = tmp_path / "missing" / "r"
    with pytest.raises(SystemExit) as exit_:
        main(
            [
                "evaluate",
                str(tmp_path / "t.parquet"),
                "--classifier",
                "gbm",
                "--report",
                str(report),
            ]
        )
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and "\n" not in err
    assert f"{report}: folder {report.parent} does not exist" in err
    assert not report.parent.exists()


@pytest.mark.parametrize("name", ["new", "."])
def test_report_folder_new_or_existing_passes_the_check(tmp_path, capsys, name) -> None:
    # past argparse: the command goes on to the table, which is missing (exit 1, one line)
    table = tmp_path / "t.parquet"
    assert (
        main(["evaluate", str(table), "--classifier", "gbm", "--report", str(tmp_path / name)]) == 1
    )
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(table) in err and "--report" not in err
    assert not (tmp_path / "new").exists()
