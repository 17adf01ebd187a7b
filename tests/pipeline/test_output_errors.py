"""A full disk or a read-only folder while an output is written: one line (exit 1), never a
traceback, and no cut file (or temporary) left under the output's name.

A full disk is the writer raising ``OSError(ENOSPC)`` part-way (monkeypatched: no mount in
a test), or ``/dev/full`` where a plain file write fits.
"""

from __future__ import annotations

import errno
import json
from pathlib import Path

import pytest
from cli_corpus import assert_one_line, run_cli

from tracksense.outputs import OutputError, StagedFiles, atomic_path, os_reason

# tests of the command line, not of the model: a small boosting (conftest.py)
pytestmark = pytest.mark.usefixtures("small_cli_gbm")


NO_SPACE = "No space left on device"


def _full(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, NO_SPACE)


def _only_the_outputs(folder: Path, names: set[str]) -> None:
    """Nothing but ``names`` in ``folder``: no temporary left beside them."""
    assert {p.name for p in folder.iterdir()} == names


# ---- the helper ---------------------------------------------------------------------------


def test_atomic_path_renames_a_whole_file_and_removes_a_failed_one(tmp_path) -> None:
    target = tmp_path / "out.csv"
    target.write_text("earlier\n")
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".csv" and tmp != target
        tmp.write_text("new\n")
        assert target.read_text() == "earlier\n"  # not in place before the block ends
    assert target.read_text() == "new\n"
    refused = pytest.raises(OutputError, match=rf"^{target}: cannot write: {NO_SPACE}$")
    with refused, atomic_path(target) as tmp:
        tmp.write_text("cut")
        _full()
    assert target.read_text() == "new\n"
    _only_the_outputs(tmp_path, {"out.csv"})


def test_a_device_target_is_written_in_place_and_dev_full_is_one_line() -> None:
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    refused = pytest.raises(OutputError, match=rf"^/dev/full: cannot write: {NO_SPACE}$")
    with refused, atomic_path("/dev/full") as tmp:
        assert tmp == Path("/dev/full")
        with open(tmp, "w") as f:
            f.write("x" * 100_000)


def test_a_link_keeps_pointing_at_the_file(tmp_path) -> None:
    real = tmp_path / "real.json"
    real.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    with atomic_path(link) as tmp:
        tmp.write_text("[]")
    assert link.is_symlink() and real.read_text() == "[]"


def test_staged_files_appear_together_or_not_at_all(tmp_path) -> None:
    refused = pytest.raises(OutputError, match=f"{tmp_path / 'b.txt'}: cannot write")
    with refused, StagedFiles(tmp_path) as staged:
        staged.path(tmp_path / "a.txt").write_text("a")
        b = staged.path(tmp_path / "b.txt")
        raise OSError(errno.EROFS, "Read-only file system", str(b))
    assert list(tmp_path.iterdir()) == []


def test_os_reason_of_an_error_carrying_its_errno_in_the_text() -> None:
    # pyarrow's form: a bare OSError, the errno only in its message
    err = OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")
    assert os_reason(err) == NO_SPACE


# ---- the commands -------------------------------------------------------------------------


def test_train_on_a_full_disk_leaves_no_cut_model(corpus, tmp_path, monkeypatch) -> None:
    import zipfile

    out = tmp_path / "m.tsm"
    written = zipfile.ZipFile.writestr

    def some_then_full(self, name, data, *args, **kwargs):
        written(self, name, data, *args, **kwargs)  # the manifest goes in, then the disk fills
        if name != "manifest.json":
            _full()

    monkeypatch.setattr(zipfile.ZipFile, "writestr", some_then_full)
    argv = ["train", corpus["small"], "--classifier", "gbm", "-o", out]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    assert code == 1 and f"{out}: cannot write: {NO_SPACE}" in err
    _only_the_outputs(tmp_path, set())


def test_extract_on_a_full_disk_leaves_no_cut_table(corpus, tmp_path, monkeypatch) -> None:
    import pyarrow.parquet as pq

    def cut(_table, where, **_kwargs):
        Path(where).write_bytes(b"PAR1")  # some bytes, then the disk fills (pyarrow's error)
        raise OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")

    monkeypatch.setattr(pq, "write_table", cut)
    out = tmp_path / "f.parquet"
    argv = ["extract", corpus["rec"], "-o", out, "--window", "1", "--hop", "1", "--quiet"]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    assert code == 1 and f"{out}: cannot write: {NO_SPACE}" in err
    _only_the_outputs(tmp_path, set())


def _fail_on_savefig(monkeypatch, after: int) -> None:
    """The disk fills after ``after`` figures: the next savefig writes a few bytes, fails."""
    from matplotlib.figure import Figure

    saved = Figure.savefig
    count = [0]

    def savefig(self, fname, *args, **kwargs):
        count[0] += 1
        if count[0] > after:
            Path(fname).write_bytes(b"\x89PNG")
            _full()
        return saved(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)


def test_evaluate_report_on_a_full_disk_leaves_no_half_report(corpus, tmp_path, monkeypatch):
    _fail_on_savefig(monkeypatch, after=1)
    report = tmp_path / "rep"
    argv = ["evaluate", corpus["small"], "--classifier", "gbm", "--folds", "3"]
    code, err = run_cli([*argv, "--report", report])
    assert_one_line(code, err, argv)
    assert code == 1 and NO_SPACE in err and str(report) in err
    assert not report.exists()  # neither half a report nor an empty folder


def test_report_rerender_failing_keeps_the_earlier_report_whole(corpus, tmp_path, monkeypatch):
    report = tmp_path / "rep"
    argv = ["evaluate", corpus["small"], "--classifier", "gbm", "--folds", "3"]
    assert run_cli([*argv, "--report", report])[0] == 0
    before = {p.name: p.read_bytes() for p in report.iterdir() if p.is_file()}
    assert "index.html" in before and "metrics.json" in before
    _fail_on_savefig(monkeypatch, after=1)
    code, err = run_cli(["report", report])
    assert_one_line(code, err, ["report"])
    assert code == 1 and NO_SPACE in err
    after = {p.name: p.read_bytes() for p in report.iterdir() if p.is_file()}
    assert after == before  # every figure and the page as the earlier render left them


def test_report_of_a_read_only_folder_is_refused_before_rendering(tmp_path, monkeypatch):
    # root can write anywhere chmod allows nothing: the writability probe says read-only
    import tracksense.pipeline.argtypes as argtypes

    report = tmp_path / "rep"
    report.mkdir()
    metrics = {
        "classifier": "gbm",
        "cv": "run",
        "classes": ["a", "b"],
        "accuracy": 1.0,
        "macro_f1": 1.0,
        "ece": 0.0,
        "per_class": {},
        "confusion": {"counts": [[1, 0], [0, 1]]},
    }
    (report / "metrics.json").write_text(json.dumps(metrics))
    monkeypatch.setattr(argtypes, "folder_writable", lambda _folder: False)
    code, err = run_cli(["report", report])
    assert_one_line(code, err, ["report"])
    assert code == 1 and f"{report}: the report folder is not writable" in err
    _only_the_outputs(report, {"metrics.json"})


def test_an_uncaught_write_error_is_one_line_naming_the_path(monkeypatch, tmp_path) -> None:
    # the CLI's net under every subcommand: a refused write wherever it was not caught
    import tracksense.pipeline.train as train

    where = tmp_path / "x.tsm"

    def read_only(_args):
        raise OSError(errno.EROFS, "Read-only file system", str(where))

    monkeypatch.setattr(train, "run_report", read_only)
    code, err = run_cli(["report", tmp_path])
    assert_one_line(code, err, ["report"])
    assert code == 1 and err.strip() == (
        f"tracksense report: error: {where}: Read-only file system"
    )


def test_a_write_error_naming_no_file_names_the_output(monkeypatch, tmp_path) -> None:
    # an MCAP stream's flush raises ENOSPC with no file name: the -o being written is named
    import tracksense.pipeline.train as train

    monkeypatch.setattr(train, "run_train", _full)
    out = tmp_path / "m.tsm"
    argv = ["train", tmp_path / "t.parquet", "--classifier", "gbm", "-o", out]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    assert code == 1 and err.strip() == f"tracksense train: error: {out}: {NO_SPACE}"


def test_a_rewritten_output_keeps_the_mode_of_the_file_it_replaces(tmp_path):
    """A table a user restricted (chmod 600) stays 600 after the rewrite (the temporary is
    made with the umask's mode)."""
    import stat

    from tracksense.outputs import StagedFiles

    target = tmp_path / "private.parquet"
    target.write_bytes(b"old")
    target.chmod(0o600)
    with StagedFiles(target) as staged:
        staged.path(target).write_bytes(b"new")
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
