"""train, inspect and evaluate when the gate cannot be fitted (no class of >= 2 runs):
train stores no gate and says why in one note, inspect says it, evaluate notes the folds
whose gate could not be fitted (their windows are not gated) and says on its console how
many windows the gate called unknown."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
from cli_corpus import assert_one_line, make_table, run_cli

from tracksense.pipeline.cli import main

NOTE = "no out-of-distribution gate stored"


def _write(table, path):
    from tracksense.pipeline.extract import write_table

    write_table(table, path)
    return path


def _stdout(argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main([str(a) for a in argv])
    return code, out.getvalue()


def test_one_run_per_class_stores_no_gate_and_says_why(tmp_path, one_openmp_thread):
    from tracksense.classifiers.persistence import read_manifest

    table = make_table(np.random.default_rng(0))
    table["recording"] = table["label"]  # one run per class
    path = _write(table, tmp_path / "one.parquet")
    argv = ["train", path, "--classifier", "gbm", "--no-calibration", "-o", tmp_path / "m.tsm"]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    notes = [line for line in err.splitlines() if NOTE in line]
    assert code == 0 and len(notes) == 1, err
    assert notes[0].startswith("tracksense train: note: ") and "(1 run per class)" in notes[0]
    manifest = read_manifest(tmp_path / "m.tsm")
    assert manifest["gate"] is None
    assert manifest["metadata"]["gate_unfitted"] == "no class has >= 2 runs (1 run per class)"
    code, out = _stdout(["inspect", tmp_path / "m.tsm"])
    (line,) = [x for x in out.splitlines() if x.startswith("gate ")]
    assert code == 0 and "none: could not be fitted, no class has >= 2 runs" in line
    code, out = _stdout([*argv, "--json"])
    summary = json.loads(out)
    assert summary["gate"] is False and "1 run per class" in summary["gate_unfitted"]
    # --no-gate: no gate asked for, nothing to say; inspect as before
    code, err = run_cli([*argv, "--no-gate"])
    assert code == 0 and NOTE not in err
    code, out = _stdout(["inspect", tmp_path / "m.tsm"])
    assert "gate       none (every valid window is classified)" in out.splitlines()


def test_runs_to_hold_out_store_a_gate_without_a_note(tmp_path, one_openmp_thread):
    from tracksense.classifiers.persistence import read_manifest

    path = _write(make_table(np.random.default_rng(0)), tmp_path / "runs.parquet")  # 3 runs
    argv = ["train", path, "--classifier", "gbm", "--no-calibration", "-o", tmp_path / "m.tsm"]
    code, err = run_cli(argv)
    assert code == 0 and NOTE not in err
    gate = read_manifest(tmp_path / "m.tsm")["gate"]
    assert gate["threshold_source"] == "held-out runs" and np.isfinite(gate["threshold"])
    code, out = _stdout(["inspect", tmp_path / "m.tsm"])
    assert any(x.startswith("gate       class_gaussian, threshold") for x in out.splitlines())


def test_evaluate_says_which_folds_have_no_gate(tmp_path, one_openmp_thread):
    """2 runs per class, 2 folds: each training fold holds 1 run per class, so no fold's
    gate can be fitted; before, each fold's within-run gate called every test window
    unknown and the figures were n/a with no reason on the console."""
    table = make_table(np.random.default_rng(0))
    table = table[~table["recording"].str.endswith("_2")].reset_index(drop=True)
    path = _write(table, tmp_path / "two.parquet")
    argv = ["evaluate", path, "--classifier", "gbm", "--no-calibration", "--folds", "2"]
    argv += ["--report", tmp_path / "r"]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    notes = [line for line in err.splitlines() if "could not be fitted" in line]
    assert code == 0 and len(notes) == 1, err
    assert "in 2 of 2 training folds" in notes[0] and "not gated" in notes[0]
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["gate_unfitted_folds"] == 2
    assert metrics["unknown"]["count"] == 0 and metrics["accuracy"] is not None


def test_the_console_counts_gated_windows():
    from tracksense.pipeline.cross_validation import gated_line

    assert gated_line({"n_windows": 40, "unknown": {"count": 0}}) is None
    some = gated_line({"n_windows": 40, "unknown": {"count": 3}})
    assert some == "3 of 40 windows gated out as unknown (out of distribution; counted apart)"
    every = gated_line({"n_windows": 40, "unknown": {"count": 40}})
    assert every.startswith("40 of 40 windows gated out as unknown")
    assert "the figures above are n/a" in every
