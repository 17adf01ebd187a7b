"""evaluate / train on the command line: the figures without single-run classes on the
console, notes after the progress bar, one digest of the rows for model and report."""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np
import pandas as pd
import pytest

from tracksense.pipeline.cli import main

# tests of the command line, not of the model: a small boosting (conftest.py)
pytestmark = pytest.mark.usefixtures("small_cli_gbm")


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    """Two classes of 3 runs and one ('c') of a single run, 8 windows each, 2 features."""
    from tracksense.pipeline.extract import write_table

    rng = np.random.default_rng(0)
    rows = []
    centre = {"a": 0.0, "b": 3.0, "c": 6.0}
    for lab, n_runs in (("a", 3), ("b", 3), ("c", 1)):
        for i in range(n_runs):
            for w in range(8):
                rows.append(
                    {
                        "recording": f"{lab}_{i}",
                        "label": lab,
                        "valid": True,
                        "t_start": 2.0 * w,
                        "t_end": 2.0 * w + 2.0,
                        "f0": rng.normal(centre[lab]),
                        "f1": rng.normal(),
                    }
                )
    table = pd.DataFrame(rows)
    table.loc[3, "valid"] = False  # a window neither trained on nor scored
    path = tmp_path_factory.mktemp("t") / "syn.parquet"
    return write_table(table, path)


def test_evaluate_prints_the_figures_without_single_run_classes(table_path, tmp_path, capsys):
    rep = tmp_path / "rep"
    argv = ["evaluate", str(table_path), "--classifier", "gbm", "--folds", "3", "--no-gate"]
    assert main([*argv, "--temporal", "hmm", "--no-calibration", "--report", str(rep)]) == 0
    out = capsys.readouterr().out.splitlines()
    metrics = json.loads((rep / "metrics.json").read_text())
    seen = metrics["without_single_run_classes"]
    assert out[0].startswith("gbm (grouped by run, 3 folds): per-window accuracy")
    assert f"log loss {metrics['per_window']['log_loss']:.3f}" in out[0]
    assert out[1].startswith("without 'c' (1 run: no training fold holds it")
    assert f"per-window accuracy {seen['per_window']['accuracy']:.3f}" in out[1]
    assert f"HMM decision accuracy {seen['accuracy']:.3f}" in out[1]
    assert f"log loss {seen['log_loss']:.3f}" in out[1]
    assert seen["n_windows"] == 6 * 8 - 1
    assert metrics["n_scored"] == int(np.sum(metrics["confusion"]["counts"])) == 7 * 8 - 1
    # macro-F1 over the classes kept, 'a' and 'b' (3 sd apart): with 'c' at F1 0 in the
    # mean it could not pass 2/3
    assert seen["per_window"]["macro_f1"] > 2 / 3


def test_the_calibration_note_comes_after_the_bar_closes(table_path, tmp_path, capsys, monkeypatch):
    import tracksense.classifiers.kernels as kernels
    import tracksense.pipeline.console as console

    class Bar:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def update(self) -> None:
            sys.stderr.write("BAR-UPDATE\n")

        def close(self) -> None:
            sys.stderr.write("BAR-CLOSED\n")

    monkeypatch.setattr(console, "fold_bar", lambda *a, **k: Bar())
    monkeypatch.setattr(kernels, "calibration_bounds_note", lambda cal: "NOTE")
    argv = ["evaluate", str(table_path), "--classifier", "gbm", "--folds", "3", "--no-gate"]
    assert main([*argv, "--no-calibration", "--report", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err.splitlines()
    note = err.index("tracksense evaluate: note: NOTE")
    assert err.index("BAR-CLOSED") < note
    assert "BAR-UPDATE" not in err[note:]


def test_model_and_report_digest_the_same_rows_and_name_the_file(table_path, tmp_path, capsys):
    model, rep = tmp_path / "m.tsm", tmp_path / "rep"
    base = [str(table_path), "--classifier", "gbm", "--no-calibration", "--no-gate"]
    assert main(["train", *base, "-o", str(model)]) == 0
    assert main(["evaluate", *base, "--folds", "3", "--report", str(rep)]) == 0
    capsys.readouterr()
    assert main(["inspect", str(model), "--json"]) == 0
    trained = json.loads(capsys.readouterr().out)["trained_on"]
    prov = json.loads((rep / "metrics.json").read_text())["provenance"]
    sha = hashlib.sha256(table_path.read_bytes()).hexdigest()
    assert trained["digest"] == prov["rows_digest"] != sha  # the rows, not the file
    assert trained["file_sha256"] == prov["table_sha256"] == sha
    assert "not the file" in trained["digest_of"]
    assert main(["inspect", str(model)]) == 0
    text = capsys.readouterr().out
    rows = prov["rows_digest"][:16]
    assert f"rows digest {rows} (the windows learnt), file sha256 {sha[:16]}" in text
    page = (rep / "index.html").read_text()
    assert prov["rows_digest"][:16] in page and sha[:16] in page


def test_physics_recursion_settings_are_the_models_and_p_stay_is_refused(tmp_path, capsys):
    """--classifier physics --temporal hmm: metrics.json, --json and the page show the
    recursion's own switching_eps and kappa (what filtered), never an HMM p_stay; --p-stay
    with the physics classifier is a usage error (exit 2), before any work."""
    import html
    import re

    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.pipeline.extract import write_table
    from tracksense.pipeline.train import make_classifier

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
    from cli_corpus import make_table

    path = write_table(make_table(np.random.default_rng(0)), tmp_path / "t.parquet")
    argv = ["evaluate", str(path), "--classifier", "physics", "--temporal", "hmm"]
    argv += ["--folds", "2", "--no-calibration", "--quiet", "--json"]
    rep = tmp_path / "rep"
    assert main([*argv, "--p-stay", "0.5", "--report", str(rep)]) == 2 and not rep.exists()
    err = capsys.readouterr().err
    assert "--p-stay is the HMM's persistence; the physics recursion uses the model's" in err
    assert main([*argv, "--report", str(rep)]) == 0
    summary = json.loads(capsys.readouterr().out)
    temporal = json.loads((rep / "metrics.json").read_text())["temporal"]
    bank = make_classifier("physics", calibrated=False)
    bank = getattr(bank, "estimator", bank)
    assert isinstance(bank, PhysicsHypothesisClassifier)
    assert temporal == {
        "filter": "physics recursion",
        "switching_eps": bank.switching_eps,
        "kappa": bank.kappa,
    }
    assert summary["temporal"] == temporal
    page = re.sub(r"<[^>]+>", " ", (rep / "index.html").read_text())
    page = " ".join(html.unescape(page).split())
    assert (
        f"physics recursion: switching_eps {bank.switching_eps:.4f} per hop (the model's); "
        f"kappa {bank.kappa:.3f} (the model's)"
    ) in page
    assert "p_stay" not in page


def test_the_figures_without_single_run_classes_count_the_windows_scored(
    table_path, tmp_path, capsys
):
    """With the gate, the subset's figures are on the windows it accepted: n_scored of the
    subset is those (the timeline's non-unknown windows of the classes kept), said as
    "N scored of M valid windows" on the console and the page."""
    import html
    import re

    rep = tmp_path / "rep"
    argv = ["evaluate", str(table_path), "--classifier", "gbm", "--folds", "3", "--quiet"]
    assert main([*argv, "--temporal", "hmm", "--no-calibration", "--report", str(rep)]) == 0
    out = capsys.readouterr().out.splitlines()
    metrics = json.loads((rep / "metrics.json").read_text())
    seen = metrics["without_single_run_classes"]
    runs = metrics["timeline"]["runs"].values()
    kept = [w for r in runs for t, w in zip(r["truth"], r["window"], strict=True) if t != "c"]
    assert seen["n_windows"] == len(kept) == 6 * 8 - 1
    assert seen["n_scored"] == sum(w != "unknown" for w in kept)
    said = f"{seen['n_scored']} scored of {seen['n_windows']} valid windows"
    assert f"; {said}): per-window" in out[1]
    page = " ".join(
        html.unescape(re.sub(r"<[^>]+>", " ", (rep / "index.html").read_text())).split()
    )
    assert f"Without the single-run class(es) c ({said}):" in page


def test_a_library_warning_about_the_table_is_said_in_the_tools_words(capsys):
    """scikit-learn's "least populated class in y" reached the console as is; it is said
    as what it means for the table, once with its count. Other warnings pass unchanged."""
    import warnings

    from tracksense.pipeline.console import WarningsOnce

    with WarningsOnce("train"):
        for _ in range(3):
            warnings.warn(
                "The least populated class in y has only 1 members, which is less than "
                "n_splits=10.",
                UserWarning,
                stacklevel=1,
            )
        warnings.warn("something else", RuntimeWarning, stacklevel=1)
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "tracksense train: note: a class has only 1 window, fewer than the 10 folds a split "
        "makes: some of its folds hold none of it (3 times)",
        "tracksense train: RuntimeWarning: something else",
    ]
