"""Plausibility ranges of the vehicle file: unit mistakes stop at load, naming the key."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path

import pytest

from tracksense.config import (
    DrivetrainConfig,
    SuspensionConfig,
    TracksConfig,
    VehicleBody,
    bundled_vehicles,
    load_vehicle_config,
    parse_vehicle_config,
)
from tracksense.errors import ConfigError
from tracksense.pipeline.cli import main
from tracksense.plausibility import (
    NO_LOAD_SPEED_RANGE_M_S,
    RANGES,
    no_load_speed_m_s,
    traction_current_limit_a,
)


def _text(name: str = "maxxii") -> str:
    return (resources.files("tracksense") / "vehicles" / f"{name}.toml").read_text("utf-8")


def _refused(old: str, new: str, name: str = "maxxii") -> str:
    text = _text(name)
    assert old in text
    with pytest.raises(ConfigError) as err:
        parse_vehicle_config(text.replace(old, new), "v.toml")
    message = str(err.value)
    assert "\n" not in message and message.startswith("v.toml: ")
    return message


def test_sprocket_radius_in_mm_is_refused_naming_key_and_unit():
    message = _refused("sprocket_radius_m = 0.11 ", "sprocket_radius_m = 110 ")
    assert "drivetrain.sprocket_radius_m = 110: implausible for metres (mm?)" in message


def test_gauge_in_mm_is_refused():
    message = _refused("gauge_m = 0.95 ", "gauge_m = 950 ")
    assert "vehicle.gauge_m = 950: implausible for metres (mm?)" in message


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        (
            "mass_kg = 40.0",
            "mass_kg = 40000",  # in range (a 40 t vehicle), not on 0.22 m^2 of tracks
            "vehicle.mass_kg = 40000 on 2 x tracks.contact_length_m x width_m = 0.22 m^2",
        ),
        ("mass_kg = 40.0", "mass_kg = 400000", "vehicle.mass_kg = 400000: implausible"),
        ("gauge_m = 0.95", "gauge_m = 95", "vehicle.gauge_m = 95: implausible for metres (cm?)"),
        ("pitch_m = 0.075", "pitch_m = 75", "tracks.pitch_m = 75: implausible for metres (mm?)"),
        ("width_m = 0.18", "width_m = 180", "tracks.width_m = 180: implausible for metres (mm?)"),
        ("contact_length_m = 0.611", "contact_length_m = 611", "(mm?)"),
        ("torque_constant_nm_per_a = 0.0273", "torque_constant_nm_per_a = 27.3", "(mN m/A?)"),
        ("no_load_current_a = 17.0", "no_load_current_a = 17000", "(mA?)"),
        ("nominal_voltage_v = 12.0", "nominal_voltage_v = 12000", "(mV?)"),
        (
            "gear_ratio = 60.0",
            "gear_ratio = 0.016667",
            "gear_ratio = 0.016667: implausible for a speed-reduction ratio (1/x?)",
        ),
        ("damping_ratio = 0.05", "damping_ratio = 5.0", "(percent?)"),
        ("imu_rate_hz = 400.0", "imu_rate_hz = 0.0025", "(a period in s?)"),
        ("idle_wheel_radius_m = 0.04", "idle_wheel_radius_m = 40", "(mm?)"),
        ("linkage_length_m = 0.1", "linkage_length_m = 100", "(mm?)"),
        ("natural_frequency_hz = 20.0", "natural_frequency_hz = 125.66", "(rad/s?)"),
        ("turn_rate_rad_s = 0.15", "turn_rate_rad_s = 8.6", "(deg/s?)"),
        ("stop_speed_m_s = 0.05", "stop_speed_m_s = 50", "(mm/s?)"),
        ("bitrate = 500000", "bitrate = 500", "(kbit/s?)"),
    ],
)
def test_unit_mistakes_name_the_likely_unit(old, new, words):
    assert words in _refused(old, new)


def test_husky_wheel_radius_in_mm_is_refused():
    message = _refused("sprocket_radius_m = 0.1651", "sprocket_radius_m = 165.1", "husky")
    assert "drivetrain.sprocket_radius_m = 165.1: implausible for metres (mm?)" in message


def test_constants_that_are_each_plausible_but_not_together():
    # 0.6 is a plausible ratio on its own, but 12 V / 0.0273 N m/A / 0.6 * 0.11 m = 81 m/s
    message = _refused("gear_ratio = 60.0", "gear_ratio = 0.6")
    assert "no-load track speed" in message and "80.6 m/s" in message


def test_a_part_heavier_than_the_vehicle_is_refused():
    message = _refused("idle_wheel_mass_kg = 0.5", "idle_wheel_mass_kg = 500")
    assert "suspension.idle_wheel_mass_kg = 500: not below vehicle.mass_kg = 40" in message


def test_every_physical_quantity_has_a_range():
    for cls, table in (
        (VehicleBody, "vehicle"),
        (DrivetrainConfig, "drivetrain"),
        (TracksConfig, "tracks"),
        (SuspensionConfig, "suspension"),
    ):
        numeric = [f.name for f in dataclasses.fields(cls) if f.type in ("float", float)]
        missing = [n for n in numeric if f"{table}.{n}" not in RANGES]
        assert missing == [], f"{table}: no plausibility range for {missing}"


def test_bundled_vehicles_load_well_inside_their_ranges():
    names = bundled_vehicles()
    assert {"maxxii", "husky"} <= set(names)
    for name in names:
        config = load_vehicle_config(name)
        for key, r in RANGES.items():
            table, _, field = key.partition(".")
            raw = getattr(getattr(config, table), field)
            if raw is None:  # an optional key the vehicle leaves unset
                continue
            value = float(raw)
            # a margin of 3 each side (0 stays 0): real vehicles are not at the edges
            hi = r.hi if key == "drivetrain.efficiency" else r.hi / 3  # 1 is a hard bound
            assert r.lo * 3 <= value <= hi or value == r.lo == 0, (name, key, value)
        lo, hi = NO_LOAD_SPEED_RANGE_M_S
        assert lo * 3 < no_load_speed_m_s(config) < hi / 3
        # the traction-limited current is above the no-load current and finite
        limit = traction_current_limit_a(config)
        assert config.drivetrain.no_load_current_a < limit and math.isfinite(limit)


def test_simulate_with_mm_fails_at_load_naming_the_key(tmp_path: Path, capsys):
    path = tmp_path / "mm.toml"
    path.write_text(_text().replace("sprocket_radius_m = 0.11 ", "sprocket_radius_m = 110 "))
    out = tmp_path / "run.mcap"
    argv = ["simulate", "--config", str(path), "--terrain", "sand", "--duration", "2"]
    assert main([*argv, "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "drivetrain.sprocket_radius_m = 110: implausible for metres (mm?)" in err
    assert "CAN" not in err and "Current_L" not in err and len(err.splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "edits",
    [
        {  # a Zumo-class robot
            "mass_kg = 40.0": "mass_kg = 0.3",
            "linkage_mass_kg = 0.9": "linkage_mass_kg = 0.01",
            "idle_wheel_mass_kg = 0.5": "idle_wheel_mass_kg = 0.01",
        },
        {  # a 60 t tank: 4.6 m of 0.6 m wide tracks
            "mass_kg = 40.0": "mass_kg = 60000",
            "contact_length_m = 0.611": "contact_length_m = 4.6",
            "width_m = 0.18": "width_m = 0.6",
        },
    ],
)
def test_real_platforms_at_the_ends_load(edits):
    text = _text()
    for old, new in edits.items():
        assert old in text
        text = text.replace(old, new)
    parse_vehicle_config(text, "v.toml")


def test_an_embedded_implausible_vehicle_is_a_warning_not_a_refusal(caplog):
    """A recording (or model) made with a vehicle file these ranges now refuse still opens:
    the data was recorded with it; the user is told in one line."""
    text = _text().replace("mass_kg = 40.0", "mass_kg = 0.05")
    with pytest.raises(ConfigError):
        parse_vehicle_config(text, "v.toml")
    with caplog.at_level("WARNING", logger="tracksense"):
        config = parse_vehicle_config(text, "rec.mcap (embedded vehicle)", implausible="warn")
    assert config.vehicle.mass_kg == 0.05
    (record,) = [r for r in caplog.records if "mass_kg = 0.05" in r.getMessage()]
    assert "rec.mcap (embedded vehicle)" in record.getMessage()
    assert "taken as written" in record.getMessage()
