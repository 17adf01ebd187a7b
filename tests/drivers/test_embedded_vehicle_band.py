"""A recording made before the fundamental band's upper edge had to lie below the IMU
Nyquist still opens (review clf 2): its embedded vehicle is one warning, its features are
extracted with the band as recorded; a vehicle file the user gives is still refused."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import pandas as pd
import pytest
from recording_factory import HALF_S, T0, write_blocks

from tracksense.config import parse_vehicle_config
from tracksense.drivers.recording.reader import embedded_vehicle, read_recording
from tracksense.errors import ConfigError
from tracksense.pipeline.cli import main

BAND = "fundamental_band_hz = [5.0, 15.0]"
WIDE = "fundamental_band_hz = [5.0, 200.0]"  # the edge at the Nyquist of 400 Hz


@pytest.fixture(scope="module")
def wide_text(vehicle) -> str:
    assert BAND in vehicle.toml_text and vehicle.sensors.imu_rate_hz == 400.0
    return vehicle.toml_text.replace(BAND, WIDE)


@pytest.fixture(scope="module")
def old_recording(vehicle, wide_text, tmp_path_factory) -> Path:
    # the writer embeds the text as given: what a recording made before the rule carries
    wide = dataclasses.replace(vehicle, toml_text=wide_text)
    path = tmp_path_factory.mktemp("old") / "wide.mcap"
    write_blocks(path, wide, [T0 + b * HALF_S for b in range(60)], label="mud")
    return path


def test_the_embedded_vehicle_is_a_warning_and_the_recording_extracts(
    old_recording, wide_text, tmp_path, caplog, capsys
) -> None:
    with caplog.at_level(logging.WARNING, logger="tracksense"):
        config = embedded_vehicle(old_recording, read_recording(old_recording).vehicle_toml)
    assert config is not None and config.features.fundamental_band_hz == (5.0, 200.0)
    (warned,) = [r.getMessage() for r in caplog.records if "fundamental_band_hz" in r.getMessage()]
    assert "(embedded vehicle)" in warned and "Nyquist" in warned and "\n" not in warned
    out = tmp_path / "wide.parquet"
    assert main(["extract", str(old_recording), "-o", str(out), "--workers", "1", "--quiet"]) == 0
    table = pd.read_parquet(out)
    assert len(table) > 0 and table["valid"].all()
    line = table.filter(like="acc_h1")  # the band's strongest line, as recorded
    assert line.shape[1] == 2 and line.notna().all().all()
    capsys.readouterr()


def test_a_vehicle_file_the_user_gives_is_still_refused(
    old_recording, wide_text, tmp_path, capsys
) -> None:
    with pytest.raises(ConfigError, match=r"upper edge must lie below the IMU Nyquist"):
        parse_vehicle_config(wide_text, "custom.toml")
    given = tmp_path / "custom.toml"
    given.write_text(wide_text)
    out = tmp_path / "given.parquet"
    argv = ["extract", str(old_recording), "--config", str(given), "-o", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "custom.toml" in err[0] and "upper edge" in err[0]
    assert not out.exists()
