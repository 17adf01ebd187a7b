"""``tracksense inspect model.tsm``: what a model file holds (classifier, classes, windowing,
vehicle, calibration, gate), from its checked manifest; a damaged one is one line."""

from __future__ import annotations

import json
import zipfile

from tracksense.pipeline.cli import main


def test_inspect_a_model_file_text_and_json(corpus, capsys) -> None:
    assert main(["inspect", str(corpus["model"])]) == 0
    out = capsys.readouterr().out
    assert "model      gbm" in out and "classes    " in out and "windows    " in out
    assert main(["inspect", "--json", str(corpus["model"])]) == 0
    got = json.loads(capsys.readouterr().out)
    from tracksense.classifiers.persistence import read_manifest

    manifest = read_manifest(corpus["model"])
    assert got["classifier"] == "gbm" and got["classes"] == manifest["classes"]
    assert got["features"] == len(manifest["feature_names"])
    assert got["windowing"] == manifest["windowing"]


def test_inspect_a_damaged_model_file_is_one_line(corpus, tmp_path, capsys) -> None:
    bad = tmp_path / "bad.tsm"
    with zipfile.ZipFile(corpus["model"]) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            dst.writestr(item, data[:-8] + b"\0" * 8 if item.filename == "state.json" else data)
    assert main(["inspect", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "Traceback" not in err[0]
    assert main(["inspect", str(corpus["model"]), "--recover", "-o", str(tmp_path / "x")]) == 1
    assert "a model file" in capsys.readouterr().err
