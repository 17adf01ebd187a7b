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


def test_a_decision_fallback_at_its_bound_is_flagged() -> None:
    """A decision fallback of 1 (the window's own probability only: the temporal filter
    does nothing) is named with T and the uniform share at their bounds, in inspect and in
    train/evaluate's note; one below it is not."""
    from tracksense.classifiers.kernels import calibration_bounds_note
    from tracksense.pipeline.model_inspection import model_summary

    def summary(fallback: float) -> dict:
        cal = {"temperature": 1.7, "epsilon": 0.1, "at_bound": [], "decision_fallback": fallback}
        return model_summary({"kind": "calibrated", "metadata": {"calibration": cal}})

    assert summary(0.9999999)["calibration"]["at_bound"] == ["decision fallback 1"]
    assert summary(0.71)["calibration"]["at_bound"] == []
    note = calibration_bounds_note(
        [{"at_bound": [], "decision_fallback": 1.0}, {"at_bound": [], "decision_fallback": 0.5}]
    )
    assert note is not None and note.startswith("decision fallback 1 (at its bound) in 1 of 2")
    assert "the filter does nothing" in note and "calibration at its bounds" not in note
    assert calibration_bounds_note([{"at_bound": [], "decision_fallback": 0.5}]) is None


def test_inspect_shows_the_window_without_float_noise(capsys) -> None:
    """A table's inferred window (1.7 s from CSV times) is shown as 1.7 s, not
    1.6999999999999995 s."""
    from tracksense.pipeline.model_inspection import format_model, model_summary

    manifest = {
        "kind": "gbm",
        "windowing": {"window_s": 1.6999999999999995, "hop_s": 1.6999999999999997},
    }
    text = format_model("m.tsm", model_summary(manifest))
    assert "windows    1.7 s, hop 1.7 s, context 0" in text
