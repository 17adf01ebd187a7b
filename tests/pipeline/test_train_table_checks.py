"""train / evaluate refuse, in one line before any fit, a table they would misread: a
column the fit reads missing, a class named as the gate's answer or blank, window lengths
mixed in a table whose windowing is inferred, the physics bank under another vehicle's
constants; and they say what they fit on windows instead of held-out runs.

Tables are Parquet files written by pyarrow (with or without extraction settings)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_corpus import assert_one_line, make_table, run_cli

# tests of the command line, not of the model: a small boosting (conftest.py)
pytestmark = pytest.mark.usefixtures("small_cli_gbm")


FAST = ["--no-calibration", "--no-gate"]


def _write(table, path, settings=None):
    """``table`` as a Parquet file by pyarrow, ``settings`` in its schema metadata."""
    from tracksense.features.table import settings_metadata

    arrow = pa.Table.from_pandas(table, preserve_index=False).replace_schema_metadata(
        None if settings is None else settings_metadata(settings)
    )
    pq.write_table(arrow, path)
    return path


def _settings(vehicle: str = "maxxii"):
    """Extraction settings of the corpus table's 1 s windows, extracted with ``vehicle``."""
    from tracksense.config import load_vehicle_config
    from tracksense.features.table import TableSettings

    return TableSettings.of_extraction(load_vehicle_config(vehicle), window_s=1.0, hop_s=1.0)


def _both(path, tmp_path, *extra):
    """train (with ``extra``) and evaluate (fast) of ``path``: [(exit code, stderr)], each
    checked against the one-line rule."""
    out = []
    for argv in (
        ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *extra],
        ["evaluate", path, "--classifier", "gbm", "--folds", "2", "--report", tmp_path / "r"],
    ):
        argv = [*argv, *FAST] if argv[0] == "evaluate" else argv
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        out.append((code, err))
    return out


@pytest.mark.parametrize("column", ["t_start", "t_end", "valid"])
def test_a_column_the_fit_reads_is_checked_up_front(tmp_path, column):
    """Without t_start the calibration's decision floor raised KeyError; without t_end or
    valid the fit went on (every invalid window of an extract fitted as valid)."""
    table = make_table(np.random.default_rng(0))
    table.loc[::5, "valid"] = False  # an extract's invalid windows
    full = pa.Table.from_pandas(table, preserve_index=False)
    path = tmp_path / "t.parquet"
    pq.write_table(full.drop([column]), path)
    for argv in (
        ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm"],
        ["evaluate", path, "--classifier", "gbm", "--folds", "2", "--report", tmp_path / "r"],
    ):
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        assert code == 1 and err.strip().endswith(f"feature table lacks column(s): {column}")
    assert not (tmp_path / "m.tsm").exists() and not (tmp_path / "r").exists()


def test_maneuver_is_description_only(tmp_path, one_openmp_thread):
    """No fit reads maneuver: a table without it trains."""
    table = make_table(np.random.default_rng(0)).drop(columns=["maneuver"])
    path = _write(table, tmp_path / "t.parquet")
    code, err = run_cli(["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *FAST])
    assert code == 0, err


@pytest.mark.parametrize("name", ["unknown", "Unknown", " UNKNOWN ", " ", "\t"])
def test_a_class_named_as_the_gates_answer_or_blank_is_refused(tmp_path, name):
    table = make_table(np.random.default_rng(0))
    table["label"] = table["label"].replace({"mud": name})
    path = _write(table, tmp_path / "t.parquet", _settings())
    for code, err in _both(path, tmp_path, *FAST):
        assert code == 1 and f"label {name!r} (12 windows)" in err
        if not name.strip():
            assert "blank" in err
        else:  # " UNKNOWN " is refused for its spaces before its name
            assert ("answer 'unknown'" if name == name.strip() else "spaces at its ends") in err
    assert not (tmp_path / "m.tsm").exists()


def _features(table):
    from tracksense.features.table import META_COLUMNS

    return [c for c in table.columns if c not in META_COLUMNS and c != "label"]


@pytest.mark.parametrize("case", ["constant features", "joined twice", "case", "padded"])
def test_a_table_that_would_mislead_the_fit_is_refused(tmp_path, case):
    """Each used to train with exit 0: constant features into a model file whose gate
    (threshold 0) no command could open; a table joined with itself (under --cv window a
    copy scored in the fold of its original, accuracy 1.000); 'Asphalt' beside 'asphalt'
    and ' asphalt ' beside 'asphalt', one terrain learnt as two classes."""
    import pandas as pd

    table = make_table(np.random.default_rng(0))
    if case == "constant features":
        table[_features(table)] = 1.0
        want = "no usable feature: every one of the"
    elif case == "joined twice":
        table = pd.concat([table, table], ignore_index=True)
        want = "window(s) twice (every column the same"
    elif case == "case":
        table.loc[table["label"] == "mud", "label"] = "Mud"
        table.loc[table.index[:3], "label"] = "mud"
        want = "differ only in case"
    else:
        table.loc[table.index[:3], "label"] = f" {table['label'].iloc[0]} "
        want = "has spaces at its ends"
    path = _write(table, tmp_path / "t.parquet", _settings())
    for code, err in _both(path, tmp_path):
        assert code == 1 and want in err, err
    assert not (tmp_path / "m.tsm").exists()


def test_label_problem():
    from tracksense.class_labels import label_problem

    assert label_problem("unknown") and label_problem("UnKnown ") and label_problem("  ")
    assert label_problem("unknown terrain") is None and label_problem("Sand, dry") is None


def test_unlabelled_windows_are_not_a_class(tmp_path, one_openmp_thread):
    """An empty label marks a window outside every labelled segment: left out, not refused;
    the class list quotes each label (one may hold ", ")."""
    table = make_table(np.random.default_rng(0))
    table.loc[table["label"] == "sand", "label"] = "Sand, dry"
    table.loc[::7, "label"] = ""
    path = _write(table, tmp_path / "t.parquet", _settings())
    argv = ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *FAST]
    out = _stdout(argv)
    assert "classes 'Sand, dry', 'asphalt', 'mud'," in out


def _stdout(argv) -> str:
    """stdout of a tracksense run that must succeed (stderr is its own business)."""
    import contextlib
    import io

    from tracksense.pipeline.cli import main

    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main([str(a) for a in argv])
    assert code == 0, err.getvalue()
    return out.getvalue()


def test_mixed_window_lengths_are_refused_when_inferred(tmp_path, one_openmp_thread):
    """A 1 s and a 2 s table concatenated, saved without settings: was fitted as the
    median window (with settings, rows against them: test_table_settings_rows.py). Within
    2 % is one length."""
    from tracksense.features.table import table_windowing

    table = make_table(np.random.default_rng(0))
    long = table["recording"].str.endswith("_2")
    table.loc[long, "t_end"] = table.loc[long, "t_start"] + 2.0
    path = _write(table, tmp_path / "mixed.parquet")
    for code, err in _both(path, tmp_path, *FAST):
        assert code == 1 and "mixes window lengths" in err
        assert "24 windows of 1 s, 12 of 2 s" in err and "note" not in err
    jitter = make_table(np.random.default_rng(0))
    jitter["t_end"] += np.random.default_rng(1).uniform(-0.01, 0.01, len(jitter))
    assert table_windowing(jitter)["window_s"] == pytest.approx(1.0, abs=0.01)
    ok = _write(jitter, tmp_path / "jitter.parquet")
    code, err = run_cli(["train", ok, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *FAST])
    assert code == 0 and "settings" in err  # the usual note that they are inferred


def test_another_vehicles_config(tmp_path):
    """--config of another vehicle than the table's: the physics bank refuses in one line
    naming both; the others warn in one line naming both; the table's own vehicle (or
    another file of it) passes."""
    from tracksense.config import load_vehicle_config
    from tracksense.errors import TracksenseError
    from tracksense.pipeline.model_checks import training_vehicle

    table = make_table(np.random.default_rng(0))
    path = _write(table, tmp_path / "t.parquet", _settings("maxxii"))
    for command in ("train", "evaluate"):
        out = ["-o", tmp_path / "m.tsm"] if command == "train" else ["--report", tmp_path / "r"]
        argv = [command, path, "--classifier", "physics", "--config", "husky", *out]
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        assert code == 1 and "'maXXII'" in err and "'Husky A200'" in err
        assert "physics bank" in err
    assert not (tmp_path / "m.tsm").exists() and not (tmp_path / "r").exists()
    settings = _settings("maxxii").to_dict()
    assert training_vehicle("husky", settings, classifier="gbm").name == "Husky A200"
    assert training_vehicle("maxxii", settings, classifier="physics").name == "maXXII"
    mixed = {"vehicle": "maXXII, Husky A200", "config_digest": "274d, d67d"}
    with pytest.raises(TracksenseError, match="physics bank models one vehicle"):
        training_vehicle(None, mixed, classifier="physics")
    assert training_vehicle(None, mixed, classifier="gbm") is None
    own = training_vehicle(None, settings, classifier="physics")
    assert own.digest == load_vehicle_config("maxxii").digest


def test_another_vehicles_config_warns_the_others(tmp_path, capsys):
    from tracksense.pipeline.model_checks import training_vehicle

    settings = _settings("maxxii").to_dict()
    training_vehicle("husky", settings, command="evaluate", classifier="gbm")
    err = capsys.readouterr().err
    assert err.startswith("tracksense evaluate: warning: the table was extracted with vehicle")
    assert "'maXXII'" in err and "'Husky A200'" in err and err.count("\n") == 1
    training_vehicle("maxxii", settings, classifier="gbm")
    assert capsys.readouterr().err == ""


def test_train_help_names_the_default_vehicle():
    import contextlib
    import io

    from tracksense.pipeline.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(out.getvalue().split())
    assert "seed-002" not in text and "default: the table's own vehicle" in text


@pytest.mark.parametrize("case", ["no recording column", "1 recording"])
def test_window_level_calibration_is_noted(tmp_path, case, one_openmp_thread):
    """Without runs to hold out, calibration and the gate are fitted on windows: one note
    (the README says they are fitted on held-out runs)."""
    table = make_table(np.random.default_rng(0))
    if case == "no recording column":
        table = table.drop(columns=["recording"])
    else:
        table["recording"] = "drive"
    path = _write(table, tmp_path / "t.parquet", _settings())
    argv = ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm"]
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    notes = [line for line in err.splitlines() if "window-level folds" in line]
    assert code == 0 and len(notes) == 1 and case in notes[0]
    # the gate is not fitted at all (no class of >= 2 runs): its own note
    gate = [line for line in err.splitlines() if "no out-of-distribution gate stored" in line]
    assert len(gate) == 1 and f"(the table has {case})" in gate[0]
    code, err = run_cli([*argv, *FAST])
    assert code == 0 and "held-out runs" not in err
    # runs to hold out: no note
    path = _write(make_table(np.random.default_rng(0)), tmp_path / "runs.parquet", _settings())
    code, err = run_cli(["train", path, "--classifier", "gbm", "-o", tmp_path / "r.tsm"])
    assert code == 0 and "held-out runs" not in err


def test_a_column_tracksense_does_not_extract_is_named_before_the_fit(tmp_path):
    """A column added or renamed by hand is a feature offline, but the model it makes is
    refused by live and replay (they cannot compute it): train says so first, once."""
    table = make_table(np.random.default_rng(0)).rename(columns={"current_mean": "Current_Mean"})
    table["my_extra"] = np.arange(len(table), dtype=float)
    path = _write(table, tmp_path / "t.parquet", _settings())
    argv = ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm", *FAST]
    code, err = run_cli(argv)
    notes = [line for line in err.splitlines() if "not features tracksense extracts" in line]
    assert code == 0 and len(notes) == 1
    assert "Current_Mean, my_extra" in notes[0] and "live and replay will refuse" in notes[0]
    clean = _write(make_table(np.random.default_rng(0)), tmp_path / "c.parquet", _settings())
    code, err = run_cli(["train", clean, "--classifier", "gbm", "-o", tmp_path / "c.tsm", *FAST])
    assert code == 0 and "not features tracksense extracts" not in err
