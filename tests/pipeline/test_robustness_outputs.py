"""Outputs never replace inputs, nor an existing recording without --overwrite (QA dmg 8),
and record's --split-duration has a floor (QA dmg 16). Each refusal is one line, exit 2,
before the work: the file already there keeps its bytes."""

from __future__ import annotations

import shutil

import pytest
from cli_corpus import assert_one_line, run_cli

pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


def _digest(path) -> bytes:
    return path.read_bytes()


def test_evaluate_report_never_writes_over_its_table(corpus, tmp_path):
    folder = tmp_path / "rr"
    folder.mkdir()
    table = folder / "metrics.json"
    shutil.copy(corpus["small"], table)
    before = _digest(table)
    argv = ["evaluate", str(table), "--classifier", "gbm", "--report", str(folder)]
    code, err = run_cli([*argv, "--folds", "2", "--cv", "window", "--quiet"])
    assert code == 2 and "metrics.json" in err and "input" in err
    assert_one_line(code, err)
    assert _digest(table) == before
    # a PNG name under the folder is refused the same way (the report writes PNGs)
    png = folder / "confusion_counts.png"
    shutil.copy(corpus["small"], png)
    code, err = run_cli(["evaluate", str(png), "--classifier", "gbm", "--report", str(folder)])
    assert code == 2 and "confusion_counts.png" in err


def test_check_output_same_file_through_a_link(tmp_path):
    from tracksense.errors import UsageError
    from tracksense.pipeline.argtypes import check_output

    src = tmp_path / "a.mcap"
    src.write_bytes(b"x")
    link = tmp_path / "b.mcap"
    link.hardlink_to(src)
    with pytest.raises(UsageError, match="is the input"):
        check_output(link, [src], overwrite=True)  # never, even with --overwrite
    with pytest.raises(UsageError, match="--overwrite"):
        check_output(src, [])
    check_output(src, [], overwrite=True)
    check_output(tmp_path / "new.mcap", [src])


def test_an_output_that_is_a_fifo_or_folder_is_refused_even_with_overwrite(corpus, tmp_path):
    """Outputs are renamed onto their name: a FIFO, device or folder there would be replaced
    (a label/import -o /dev/null --overwrite replaced the device). One line, exit 2, before
    the work; the FIFO stays a FIFO."""
    import os
    import stat

    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    for argv in (
        ["import", str(corpus["rec"]), "-o", str(fifo), "--overwrite", "--quiet"],
        ["simulate", "--terrain", "sand", "--duration", "2", "-o", str(fifo), "--overwrite"],
        ["extract", str(corpus["rec"]), "-o", str(fifo), "--quiet"],
    ):
        code, err = run_cli(argv)  # before: import opened the FIFO to test it and hung
        assert code in (1, 2) and f"{fifo}: a FIFO, not a file" in err
        assert_one_line(code, err)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    from tracksense.errors import UsageError
    from tracksense.pipeline.argtypes import check_output

    with pytest.raises(UsageError, match="a folder, not a file"):
        check_output(tmp_path, [], overwrite=True)


def test_single_run_outputs_refuse_an_existing_recording(corpus, tmp_path):
    field = tmp_path / "field.mcap"
    shutil.copy(corpus["rec"], field)
    before = _digest(field)
    segments = tmp_path / "seg.csv"
    segments.write_text("t_start,t_end,label\n0,1,sand\n")
    other = tmp_path / "other.mcap"
    shutil.copy(corpus["rec"], other)
    cases = [
        ["simulate", "--terrain", "mud", "--duration", "1", "-o", str(field)],
        ["record", "--sim", "mud", "--duration", "1", "-o", str(field), "--quiet"],
        ["label", str(other), "--segments", str(segments), "-o", str(field)],
        ["inspect", str(other), "--recover", "-o", str(field)],
        ["import", str(other), "-o", str(field)],
    ]
    for argv in cases:
        code, err = run_cli(argv)
        assert code == 2, (argv, err)
        assert "--overwrite" in err, (argv, err)
        assert_one_line(code, err, argv)
        assert _digest(field) == before, argv
    # an output equal to the input: refused even with --overwrite
    code, err = run_cli(["inspect", str(field), "--recover", "-o", str(field), "--overwrite"])
    assert code == 2 and "is the input" in err
    assert _digest(field) == before


def test_simulate_overwrite_replaces(corpus, tmp_path):
    field = tmp_path / "field.mcap"
    shutil.copy(corpus["rec"], field)
    code, err = run_cli(
        ["simulate", "--terrain", "mud", "--duration", "2", "-o", str(field), "--overwrite"]
    )
    assert code == 0, err
    assert _digest(field) != corpus["rec"].read_bytes()


@pytest.mark.parametrize("value", ["0.001", "0.5", "0.99"])
def test_split_duration_floor(tmp_path, value):
    out = tmp_path / "sp" / "r.mcap"
    out.parent.mkdir()
    argv = ["record", "--sim", "sand", "--duration", "2", "--split-duration", value, "-o", str(out)]
    code, err = run_cli(argv)
    assert code == 2 and "--split-duration" in err and "at least 1 s" in err
    assert list(out.parent.iterdir()) == []
