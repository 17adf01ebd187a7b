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
    assert main(["inspect", str(corpus["model"]), "--recover", "-o", str(tmp_path / "x")]) == 2
    assert "a model file" in capsys.readouterr().err


def test_an_older_files_calibration_bounds_are_judged_from_its_values() -> None:
    """A model file from before 'at_bound' was stored: inspect judges it from T and the
    uniform share (T = e^3 is the fit's bound)."""
    import math

    from tracksense.pipeline.model_inspection import model_summary

    old = {
        "kind": "calibrated",
        "metadata": {"calibration": {"temperature": math.exp(3.0), "epsilon": 0.1}},
    }
    assert model_summary(old)["calibration"]["at_bound"] == ["temperature 20.1 (e^+3)"]
    fitted = {
        "kind": "calibrated",
        "metadata": {"calibration": {"temperature": 1.7, "epsilon": 0.1}},
    }
    assert model_summary(fitted)["calibration"]["at_bound"] == []


def test_a_hand_edited_manifest_field_is_one_line(corpus, tmp_path, capsys) -> None:
    """A manifest field of the wrong kind (the window length a word): one line naming the
    file, not a traceback."""
    src = corpus["model"]
    bad = tmp_path / "edited.tsm"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "manifest.json":
                manifest = json.loads(data)
                manifest["windowing"] = {"window_s": "ten", "hop_s": 5.0}
                data = json.dumps(manifest).encode()
            zout.writestr(item, data)
    code = main(["inspect", str(bad)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and str(bad) in err[0] and "Traceback" not in err[0]
