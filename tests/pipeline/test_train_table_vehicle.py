"""train/evaluate without --config take the vehicle the table was extracted with from the
table itself (its vehicle TOML in the Parquet settings), not the bundled vehicle's
constants; a table written before it was carried falls back with the note it had."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest

from tracksense.config import load_vehicle_config, parse_vehicle_config

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_corpus import run_cli

DWELL_S = 10.0  # the bundled vehicle's is 60 s


@pytest.fixture(scope="module")
def own_vehicle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(vehicle file of a rover not bundled, its table of 4 short simulated runs)."""
    from tracksense.pipeline.simulate.run import simulate_recording

    folder = tmp_path_factory.mktemp("own")
    text = load_vehicle_config().toml_text
    text = text.replace('name = "maXXII"', 'name = "rover7"', 1)
    text = text.replace("terrain_dwell_s = 60.0", f"terrain_dwell_s = {DWELL_S}", 1)
    toml = folder / "rover7.toml"
    toml.write_text(text)
    assert parse_vehicle_config(text).classification.terrain_dwell_s == DWELL_S
    runs = [
        simulate_recording(load_vehicle_config(), t, 25.0, folder / f"{t}{i}.mcap", seed=i)
        for t in ("gravel", "sand")
        for i in range(2)
    ]
    table = folder / "t.parquet"
    code, err = run_cli(["extract", *runs, "--config", toml, "-o", table, "--quiet"])
    assert code == 0, err
    return toml, table


def _without_vehicle_toml(table: Path, out: Path) -> Path:
    """The table as an extract from before the vehicle TOML was carried."""
    import pyarrow.parquet as pq

    from tracksense.features.table import SETTINGS_KEY

    t = pq.read_table(table)
    meta = dict(t.schema.metadata)
    settings = json.loads(meta[SETTINGS_KEY.encode()])
    assert settings.pop("vehicle_toml")
    meta[SETTINGS_KEY.encode()] = json.dumps(settings).encode()
    pq.write_table(t.replace_schema_metadata(meta), out)
    return out


def test_the_table_carries_its_vehicle_file(own_vehicle) -> None:
    from tracksense.features.table import table_settings
    from tracksense.pipeline.extract import read_table
    from tracksense.pipeline.model_checks import training_vehicle

    toml, table = own_vehicle
    settings = table_settings(read_table(table))
    assert settings is not None and settings.vehicle == "rover7"
    assert settings.vehicle_toml == toml.read_text()
    vehicle = training_vehicle(None, settings.to_dict(), classifier="gbm")
    assert vehicle.name == "rover7" and vehicle.digest == settings.config_digest
    assert vehicle.classification.terrain_dwell_s == DWELL_S
    # the physics bank models the table's own vehicle without --config
    assert training_vehicle(None, settings.to_dict(), classifier="physics").name == "rover7"


def test_train_takes_the_tables_dwell_and_old_tables_fall_back(own_vehicle, tmp_path) -> None:
    from tracksense.classifiers.persistence import load_model

    _, table = own_vehicle
    code, err = run_cli(["train", table, "--classifier", "gbm", "-o", tmp_path / "m.tsm"])
    assert code == 0 and "taken from" not in err, err
    assert load_model(tmp_path / "m.tsm").dwell_s == DWELL_S
    old = _without_vehicle_toml(table, tmp_path / "old.parquet")
    code, err = run_cli(["train", old, "--classifier", "gbm", "-o", tmp_path / "o.tsm"])
    assert code == 0 and "its decision dwell is taken from 'maXXII'" in err, err
    assert load_model(tmp_path / "o.tsm").dwell_s == 60.0


def test_merged_settings_keep_one_vehicle_file_only() -> None:
    from tracksense.features.table import TableSettings, merge_settings

    a = TableSettings.of_extraction(load_vehicle_config("maxxii"))
    b = dataclasses.replace(a, vehicle="rover7", config_digest="0123", vehicle_toml="x = 1\n")
    assert a.vehicle_toml == load_vehicle_config("maxxii").toml_text
    assert TableSettings.from_dict(a.to_dict()).vehicle_toml == a.vehicle_toml
    old = {k: v for k, v in a.to_dict().items() if k != "vehicle_toml"}
    assert TableSettings.from_dict(old).vehicle_toml == ""
    assert merge_settings([a, a]).vehicle_toml == a.vehicle_toml
    assert merge_settings([a, b]).vehicle_toml == ""


@pytest.mark.parametrize("carries_toml", [False, True])
@pytest.mark.parametrize("classifier", ["gbm", "physics"])
def test_an_older_bundled_vehicle_takes_the_bundled_file(capsys, classifier, carries_toml) -> None:
    """A table of the bundled Husky before ground_contact_length_m was added (its digest
    is not today's; with or without that old TOML carried): the bundled file is used, one
    note naming both digests, for every classifier; never "not a bundled one"."""
    from tracksense.features.table import TableSettings
    from tracksense.pipeline.model_checks import training_vehicle

    husky = load_vehicle_config("husky")
    old_text = "\n".join(
        line for line in husky.toml_text.splitlines() if "ground_contact_length_m" not in line
    )
    old = parse_vehicle_config(old_text + "\n")
    assert old.name == husky.name and old.digest != husky.digest
    settings = dataclasses.replace(
        TableSettings.of_extraction(old), vehicle_toml=old.toml_text if carries_toml else ""
    ).to_dict()
    assert settings["config_digest"] == old.digest
    vehicle = training_vehicle(None, settings, classifier=classifier)
    assert vehicle.digest == husky.digest
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a bundled" not in err, err
    assert "another version of the bundled 'Husky A200'" in err
    assert old.digest in err and husky.digest in err and "--config" in err
