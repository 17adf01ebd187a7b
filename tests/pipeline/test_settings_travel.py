"""Extraction settings travel with the data: Parquet metadata -> model file -> live, uninferred."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("small_cli_gbm")]

WINDOW_S, HOP_S = 6.0, 3.0  # not the vehicle config's 10 s / 5 s


@pytest.fixture(scope="module")
def table_path(tmp_path_factory):
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.simulate.run import simulate_campaign

    folder = tmp_path_factory.mktemp("travel")
    runs = simulate_campaign(folder, runs_per_terrain=2, duration_s=30, seed=3, progress=False)
    out = folder / "features.parquet"
    args = ["extract", *(str(r.path) for r in runs), "-o", str(out), "--quiet"]
    assert main([*args, "--window", str(WINDOW_S), "--hop", str(HOP_S)]) == 0
    return out


def _no_inference(monkeypatch):
    """Make every inference path fail: the settings must come from the data."""
    import tracksense.features.context as context

    def refuse(*_a, **_k):
        raise AssertionError("the window settings were inferred, not read")

    monkeypatch.setattr(context, "infer_context_windows", refuse)


def test_settings_reach_the_model_file_and_live_without_inference(
    table_path, tmp_path, monkeypatch, vehicle, capsys
):
    from tracksense.classifiers.persistence import ModelFile
    from tracksense.errors import FeatureError
    from tracksense.features.table import read_table_settings
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.live import load_model_file
    from tracksense.pipeline.live_core import LiveClassifier

    stored = json.loads(pq.read_schema(table_path).metadata[b"tracksense"])
    assert (stored["window_s"], stored["hop_s"], stored["context_windows"]) == (6.0, 3.0, 0)
    settings = read_table_settings(table_path)
    assert settings.vehicle == vehicle.name and settings.config_digest == vehicle.digest

    _no_inference(monkeypatch)
    model = tmp_path / "gbm.tsm"
    args = ["train", str(table_path), "--classifier", "gbm", "-o", str(model), "--json"]
    assert main([*args, "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["settings"] == settings.to_dict()
    opened = ModelFile.open(model)
    assert opened.settings == settings
    assert opened.windowing == {"window_s": WINDOW_S, "hop_s": HOP_S, "context_windows": 0}

    live_model, options = load_model_file(model)
    assert options["trained_windowing"] == opened.windowing
    LiveClassifier(live_model, vehicle, window_s=WINDOW_S, hop_s=HOP_S, **options)
    with pytest.raises(FeatureError, match="trained on a window of 6 s"):
        LiveClassifier(live_model, vehicle, **options)  # the config's 10 s windows


def test_a_csv_table_says_its_settings_are_inferred(table_path, tmp_path, capsys):
    from tracksense.classifiers.persistence import ModelFile
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.extract import read_table

    csv = tmp_path / "features.csv"
    read_table(table_path).to_csv(csv, index=False)
    model = tmp_path / "csv.tsm"
    args = ["train", str(csv), "--classifier", "gbm", "--no-calibration", "-o", str(model)]
    assert main([*args, "--quiet"]) == 0
    assert "carries no extraction settings" in capsys.readouterr().err
    opened = ModelFile.open(model)
    assert opened.settings is None
    assert opened.windowing == pytest.approx({"window_s": 6.0, "hop_s": 3.0, "context_windows": 0})


def test_evaluate_json_report_and_timeline(table_path, tmp_path, capsys, monkeypatch):
    from tracksense.pipeline.cli import main

    _no_inference(monkeypatch)  # the HMM's hop and context come from the table's settings
    rep = tmp_path / "rep"
    args = ["evaluate", str(table_path), "--classifier", "gbm", "--folds", "2", "--no-gate"]
    assert main([*args, "--temporal", "hmm", "--json", "--report", str(rep)]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert set(summary["per_window"]) >= {"accuracy", "macro_f1", "ece"}
    assert summary["decision"]["accuracy"] is not None
    metrics = json.loads((rep / "metrics.json").read_text())
    assert metrics["headline"] == "decision"
    assert metrics["per_window"]["confusion"]["counts"]
    assert metrics["provenance"]["rows_digest"]
    assert metrics["provenance"]["settings"]["window_s"] == WINDOW_S
    runs = metrics["timeline"]["runs"]
    assert len(runs) == 8 and all(len(r["proba"]) == 4 for r in runs.values())
    page = (rep / "index.html").read_text()
    assert "HMM decision" in page and "per window" in page
    assert (rep / "window_confusion_normalized.png").is_file()
    assert len(list((rep / "timeline").glob("*.png"))) == len(runs)
