from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tracksense.config import bundled_vehicles, load_vehicle_config, parse_vehicle_config
from tracksense.errors import ConfigError


def _default_text() -> str:
    from importlib import resources

    return (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text()


def test_default_vehicle_has_the_paper_constants(vehicle):
    assert vehicle.name == "maXXII"
    assert vehicle.vehicle.mass_kg == 40.0
    assert vehicle.vehicle.gauge_m == 0.95
    assert vehicle.drivetrain.gear_ratio == 60.0
    assert vehicle.sensors.imu_rate_hz == 400.0
    assert vehicle.sensors.motor_rate_hz == 100.0
    assert vehicle.dbc_path().name == "tracksense_dual_dc.dbc"
    assert "maxxii" in bundled_vehicles()


def test_unknown_key_names_key_and_file(tmp_path: Path):
    path = tmp_path / "v.toml"
    path.write_text(_default_text().replace("gear_ratio = 60.0", "gear_ratoi = 60.0"))
    with pytest.raises(ConfigError) as err:
        load_vehicle_config(path)
    msg = str(err.value)
    assert "drivetrain.gear_ratoi" in msg and str(path) in msg and "\n" not in msg


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("mass_kg = 40.0", "mass_kg = -1.0", "vehicle.mass_kg"),
        ("mass_kg = 40.0", 'mass_kg = "heavy"', "vehicle.mass_kg"),
        ('kind = "tracked"', 'kind = "legged"', "vehicle.kind"),
        ("configure = false", "configure = 1", "imu.configure"),
        ("bitrate = 500000", "bitrate = 5.5", "can.bitrate"),
        ('current_left = "MotorLeft.Current_L"', 'torque_left = "X.Y"', "can.signals.torque_left"),
        ("fundamental_band_hz = [5.0, 15.0]", "fundamental_band_hz = [5.0]", "fundamental_band_hz"),
        ("terrain_dwell_s = 60.0", "terrain_dwell_s = 0.0", "classification.terrain_dwell_s"),
        # exp(-hop / 1e300) is exactly 1: a filter that never lets the terrain change
        ("terrain_dwell_s = 60.0", "terrain_dwell_s = 1e300", "classification.terrain_dwell_s"),
        ("terrain_dwell_s = 60.0", "terrain_dwel_s = 60.0", "classification.terrain_dwel_s"),
    ],
)
def test_bad_values_are_one_line_errors(old: str, new: str, key: str):
    text = _default_text()
    assert old in text
    with pytest.raises(ConfigError) as err:
        parse_vehicle_config(text.replace(old, new), "v.toml")
    assert key in str(err.value) and "v.toml" in str(err.value)


@pytest.mark.parametrize("key", ["mass_kg", "gauge_m", "cg_height_m"])
def test_a_vehicle_file_without_its_body_constants_is_refused(key: str):
    """The vehicle's own mass, gauge and centre-of-gravity height are required: without
    one, the physics ran silently on the maXXII's (40 kg)."""
    import re

    text = re.sub(rf"(?m)^{key} = .*\n", "", _default_text(), count=1)
    assert f"{key} =" not in text.split("[drivetrain]")[0]
    with pytest.raises(ConfigError, match=rf"missing key 'vehicle.{key}'") as err:
        parse_vehicle_config(text, "v.toml")
    assert "v.toml" in str(err.value)


def test_statistics_band_at_or_just_below_nyquist_is_refused_as_the_extractor_would():
    """A band within BAND_EDGE_TOL below the nominal Nyquist frequency is refused when the
    file loads, with the rule the extractor applies (band_reaches_nyquist), not left to give
    NaN statistics at run time."""
    from tracksense.config import BAND_EDGE_TOL
    from tracksense.features.band_limit import band_reaches_nyquist

    text = _default_text()
    assert "imu_rate_hz = 400.0" in text and "imu_statistics_hz = 80.0" in text
    near = 200.0 * (1.0 - 0.5 * BAND_EDGE_TOL)  # 0.05 % below the 200 Hz Nyquist
    inside = 200.0 * (1.0 - 2.0 * BAND_EDGE_TOL)
    assert band_reaches_nyquist(near, 400.0) and not band_reaches_nyquist(inside, 400.0)
    for band in (near, 200.0):
        with pytest.raises(ConfigError, match=r"features\.imu_statistics_hz = .*Nyquist"):
            parse_vehicle_config(
                text.replace("imu_statistics_hz = 80.0", f"imu_statistics_hz = {band!r}"), "v.toml"
            )
    ok = parse_vehicle_config(
        text.replace("imu_statistics_hz = 80.0", f"imu_statistics_hz = {inside!r}"), "v.toml"
    )
    assert ok.features.imu_statistics_hz == inside


def test_missing_required_key():
    text = _default_text().replace("sprocket_radius_m = 0.11", "")
    with pytest.raises(ConfigError, match=r"missing key 'drivetrain\.sprocket_radius_m'"):
        parse_vehicle_config(text, "v.toml")


def test_not_toml_and_missing_file(tmp_path: Path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        parse_vehicle_config("[vehicle\nname=", "v.toml")
    with pytest.raises(ConfigError, match="no such vehicle config"):
        load_vehicle_config(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="no vehicle config"):
        load_vehicle_config("no-such-vehicle")


def test_import_tracksense_is_cheap():
    code = (
        "import sys, tracksense, tracksense.config; "
        "heavy = [m for m in ('pandas', 'scipy', 'sklearn', 'pgmpy', 'matplotlib', 'mcap') "
        "if m in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
