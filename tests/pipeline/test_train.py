"""train / evaluate / report from the command line, on a small simulated campaign."""

from __future__ import annotations

import json
import math

import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    """features.parquet of 3 runs of 40 s per terrain (10 s windows, hop 5 s)."""
    from tracksense.pipeline.extract import extract_files, write_table
    from tracksense.pipeline.simulate.run import simulate_campaign

    folder = tmp_path_factory.mktemp("campaign")
    runs = simulate_campaign(
        folder, runs_per_terrain=3, duration_s=40, seed=7, workers=2, progress=False
    )
    table = extract_files([r.path for r in runs], workers=2, progress=False).table
    return write_table(table, folder / "features.parquet")


def test_train_writes_a_model_that_predicts_the_table(table_path, tmp_path, capsys):
    from tracksense.classifiers.persistence import load_model, read_manifest
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.extract import read_table

    out = tmp_path / "gbm.tsm"
    assert main(["train", str(table_path), "--classifier", "gbm", "-o", str(out)]) == 0
    assert "gbm:" in capsys.readouterr().out
    manifest = read_manifest(out)
    assert manifest["windowing"] == pytest.approx(
        {"window_s": 10.0, "hop_s": 5.0, "context_windows": 0}
    )
    assert manifest["training_digest"]
    assert manifest["gate"]["features"]  # stored by default, for the live loop
    plain = tmp_path / "plain.tsm"
    args = ["train", str(table_path), "--classifier", "gbm", "--no-gate", "-o", str(plain)]
    args += ["--no-calibration"]  # only the gate is checked here
    assert main(args) == 0
    assert read_manifest(plain)["gate"] is None
    table = read_table(table_path)
    rows = table[table["valid"]]
    model = load_model(out)
    # trained on these windows: it must (nearly) reproduce their labels
    assert (model.predict(rows) == rows["label"].to_numpy()).mean() > 0.9


@pytest.mark.usefixtures("small_cli_gbm")  # the command line, not the model
def test_evaluate_writes_the_report_and_the_hmm_uses_the_configured_dwell(
    table_path, tmp_path, vehicle
):
    from tracksense.pipeline.cli import main

    rep = tmp_path / "rep"
    args = ["evaluate", str(table_path), "--classifier", "gbm", "--folds", "3"]
    assert main([*args, "--temporal", "hmm", "--report", str(rep)]) == 0
    metrics = json.loads((rep / "metrics.json").read_text())
    assert {"accuracy", "macro_f1", "ece", "per_class", "confusion", "cv", "classifier"} <= set(
        metrics
    )
    assert metrics["cv"] == "run" and metrics["classifier"] == "gbm"
    assert 0.0 <= metrics["per_window"]["accuracy"] <= 1.0
    want = math.exp(-5.0 / vehicle.classification.terrain_dwell_s)
    assert metrics["temporal"]["p_stay"] == pytest.approx(want)
    assert metrics["temporal"]["kappa"] == pytest.approx(2.0)
    # an explicit prior overrides; an impossible one is refused by argparse (exit 2)
    fast = ["--no-calibration", "--no-gate"]  # only the prior is checked here
    assert main([*args, *fast, "--temporal", "hmm", "--p-stay", "0.5", "--report", str(rep)]) == 0
    assert json.loads((rep / "metrics.json").read_text())["temporal"]["p_stay"] == 0.5
    with pytest.raises(SystemExit) as err:
        main([*args, "--temporal", "hmm", "--p-stay", "2", "--report", str(rep)])
    assert err.value.code == 2
    assert main(["report", str(rep)]) == 0
    assert main([*args, "--p-stay", "0.5", "--report", str(rep)]) == 2  # without the HMM


@pytest.mark.usefixtures("small_cli_gbm")  # the command line, not the model
def test_train_refuses_a_table_without_labels(table_path, tmp_path, capsys):
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.extract import read_table, write_table

    bad = write_table(read_table(table_path).drop(columns=["label"]), tmp_path / "bad.parquet")
    code = main(["train", str(bad), "--classifier", "gbm", "-o", str(tmp_path / "m.tsm")])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "label" in err[0]


@pytest.mark.usefixtures("small_cli_gbm")  # the command line, not the model
def test_evaluate_hmm_needs_consecutive_windows(table_path, tmp_path, capsys):
    from tracksense.features.table import attach_settings
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.extract import read_table, write_table

    table = read_table(table_path)
    one = table[table["valid"]].groupby("recording").head(1)  # one window per run: no hop
    path = write_table(one, tmp_path / "one.parquet")
    args = ["evaluate", str(path), "--classifier", "gbm", "--folds", "3", "--temporal", "hmm"]
    # the table says its hop (extraction settings): no consecutive windows needed
    assert main([*args, "--no-calibration", "--report", str(tmp_path / "rep")]) == 0
    capsys.readouterr()
    # without the settings (an older table), the hop must be inferred: it cannot be
    args[1] = str(write_table(attach_settings(one, None), tmp_path / "old.parquet"))
    assert main([*args, "--no-calibration", "--report", str(tmp_path / "rep")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert "carries no extraction settings" in err[0]
    assert len(err) == 2 and "--temporal hmm needs" in err[1]


@pytest.mark.usefixtures("small_cli_gbm")  # the command line, not the model
def test_evaluate_hmm_tempers_context_features_by_their_span(table_path, tmp_path, capsys):
    """ctx_ columns average 3 windows: the evidence of one window spans 10 + 2 x 5 s, 4 hops."""
    import numpy as np

    from tracksense.features.context import add_causal_context
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.extract import read_table, write_table

    table = read_table(table_path)
    ctx = add_causal_context(table, columns=FEATURE_COLUMNS, windows=3)
    path = write_table(ctx, tmp_path / "ctx.parquet")
    rep = tmp_path / "rep"
    args = ["evaluate", str(path), "--classifier", "gbm", "--folds", "3", "--temporal", "hmm"]
    assert main([*args, "--no-calibration", "--report", str(rep)]) == 0
    assert json.loads((rep / "metrics.json").read_text())["temporal"]["kappa"] == 4.0
    # the paper preset reads no ctx_ column: its windows overlap by window / hop only
    bn = ["evaluate", str(path), "--classifier", "bayesnet", "--features", "paper"]
    assert (
        main([*bn, "--folds", "3", "--temporal", "hmm", "--no-calibration", "--report", str(rep)])
        == 0
    )
    assert json.loads((rep / "metrics.json").read_text())["temporal"]["kappa"] == 2.0
    capsys.readouterr()
    # a table without settings whose context columns no causal mean explains: one line
    # (after the note that the settings are inferred), before any fitting
    from tracksense.features.table import attach_settings

    rng = np.random.default_rng(0)
    ctx["ctx_current_mean"] = rng.permutation(ctx["ctx_current_mean"].to_numpy())
    bad = write_table(attach_settings(ctx, None), tmp_path / "bad.parquet")
    args[1] = str(bad)
    assert main([*args, "--no-calibration", "--report", str(rep)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "ctx_ columns are not the causal mean" in err[1]


def test_the_vehicle_is_the_one_the_table_was_extracted_with(capsys):
    """Without --config: the bundled vehicle of the table's config digest (a Husky table
    trained as a Husky, not as the default maXXII); a table of a vehicle not bundled is
    refused by the physics bank, which models the vehicle, and noted by the others."""
    from tracksense.config import load_vehicle_config
    from tracksense.errors import TracksenseError
    from tracksense.pipeline.model_checks import training_vehicle as _vehicle

    husky = load_vehicle_config("husky")
    settings = {"vehicle": husky.name, "config_digest": husky.digest}
    assert _vehicle(None, settings, classifier="physics").digest == husky.digest
    assert _vehicle("maxxii", settings).name == load_vehicle_config("maxxii").name
    assert _vehicle(None, None) is None and _vehicle(None, {"config_digest": "a,b"}) is None
    custom = {"vehicle": "my rover", "config_digest": "0123456789abcdef"}
    with pytest.raises(TracksenseError, match=r"vehicle 'my rover' .*give its file with --config"):
        _vehicle(None, custom, classifier="physics")
    capsys.readouterr()
    assert _vehicle(None, custom, command="evaluate", classifier="gbm") is None
    err = capsys.readouterr().err
    assert err.startswith("tracksense evaluate: note: the table was extracted with vehicle 'my")
    assert err.count("\n") == 1
