"""CSV import: unit mistakes in a layout (mA declared A, ms declared s, m/s^2 declared g)
are refused or warned about, against limits derived from the vehicle file."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.drivers.recording.csv_checks import current_limit_a
from tracksense.pipeline.import_csv import ImportReport, import_csv, parse_layout
from tracksense.plausibility import traction_current_limit_a

IMU_HZ, MOTOR_HZ, DURATION_S = 100.0, 6.5, 4.0  # the Husky's nominal rates


def _layout(
    *, time_unit: str = "s", current_unit: str = "A", acc_unit: str = "m/s^2", scale: float = 1.0
) -> str:
    acc = "\n".join(f'{a} = {{ role = "{a}", unit = "{acc_unit}" }}' for a in ("ax", "ay", "az"))
    return f"""
name = "lab"
label_case = "keep"
[imu]
file = "imu_{{run}}.csv"
time_column = "stamp"
time_unit = "{time_unit}"
[imu.columns]
{acc}
gx = {{ role = "gx" }}
gy = {{ role = "gy" }}
gz = {{ role = "gz" }}
[motors]
file = "mot_{{run}}.csv"
time_column = "stamp"
time_unit = "{time_unit}"
[motors.columns]
i_left = {{ role = "current_left", unit = "{current_unit}", scale = {scale} }}
i_right = {{ role = "current_right", unit = "{current_unit}", scale = {scale} }}
v_left = {{ role = "speed_left", unit = "m/s" }}
v_right = {{ role = "speed_right", unit = "m/s" }}
"""


def _write_set(
    root: Path,
    *,
    time_factor: float = 1.0,
    current: float = 6.0,
    gravity: float = 9.80665,
    imu_hz: float = IMU_HZ,
) -> Path:
    """One class folder, one run: IMU with gravity on z, currents around ``current``
    (numbers as written, in whatever unit), times in s times ``time_factor``."""
    rng = np.random.default_rng(7)
    src = root / "src"
    (src / "grass").mkdir(parents=True)
    n = int(DURATION_S * imu_hz)
    imu = pd.DataFrame(rng.normal(scale=0.02 * gravity, size=(n, 6)), columns=list("abcdef"))
    imu.columns = ["ax", "ay", "az", "gx", "gy", "gz"]
    imu["az"] += gravity
    imu.insert(0, "stamp", np.arange(n) / imu_hz * time_factor)
    imu.to_csv(src / "grass" / "imu_run0.csv", index=False)
    m = int(DURATION_S * MOTOR_HZ)
    mot = pd.DataFrame(
        {
            "stamp": np.arange(m) / MOTOR_HZ * time_factor,
            "i_left": current * rng.uniform(0.7, 1.3, m),
            "i_right": current * rng.uniform(0.7, 1.3, m),
            "v_left": rng.uniform(0.3, 0.6, m),
            "v_right": rng.uniform(0.3, 0.6, m),
        }
    )
    mot.to_csv(src / "grass" / "mot_run0.csv", index=False)
    return src


def _run(tmp_path: Path, src: Path, layout: str, vehicle: object = "husky") -> ImportReport:
    return import_csv(
        src,
        layout=parse_layout(layout, "lab.toml"),
        vehicle=vehicle,
        out_dir=tmp_path / "out",
        progress=False,
    )


def test_clean_data_imports_without_a_word(tmp_path: Path) -> None:
    report = _run(tmp_path, _write_set(tmp_path), _layout())
    assert len(report.imported) == 1 and report.runs[0].issues == []


def test_milliamperes_declared_as_amperes_are_refused(tmp_path: Path) -> None:
    src = _write_set(tmp_path, current=6000.0)  # 6 A written in mA
    report = _run(tmp_path, src, _layout(current_unit="A"))
    assert report.imported == []
    reason = report.runs[0].skipped_reason
    assert reason.startswith("mot_run0.csv: column i_left: median |current|")
    assert "beyond the 52 A" in reason and "unit 'A' declared: values in mA?" in reason
    assert "\n" not in reason
    # declared right, the same numbers import
    assert len(_run(tmp_path, src, _layout(current_unit="mA")).imported) == 1


def test_the_current_limit_comes_from_the_vehicle_file(tmp_path: Path) -> None:
    husky = (resources.files("tracksense") / "vehicles" / "husky.toml").read_text("utf-8")
    heavy = parse_vehicle_config(husky.replace("mass_kg = 50.0", "mass_kg = 500.0"), "h.toml")
    light = load_vehicle_config("husky")
    assert traction_current_limit_a(heavy) > 9 * traction_current_limit_a(light)
    src = _write_set(tmp_path, current=100.0)  # 100 A: too much for 50 kg, fine for 500 kg
    assert _run(tmp_path, src, _layout(), light).imported == []
    assert len(_run(tmp_path, src, _layout(), heavy).imported) == 1


def test_a_dbc_current_range_below_the_traction_limit_is_the_limit(tmp_path: Path) -> None:
    dbc = (resources.files("tracksense.drivers") / "dbc" / "tracksense_dual_dc.dbc").read_text()
    narrow = dbc.replace("(0.01,0) [-327.68|327.67]", "(0.01,0) [-20|20]")
    assert narrow != dbc
    (tmp_path / "narrow.dbc").write_text(narrow)
    text = (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text("utf-8")
    path = tmp_path / "v.toml"
    path.write_text(text.replace('dbc = "tracksense_dual_dc.dbc"', 'dbc = "narrow.dbc"'))
    vehicle = load_vehicle_config(path)
    assert current_limit_a(load_vehicle_config("maxxii"))[0] == pytest.approx(
        traction_current_limit_a(vehicle)
    )
    limit, how = current_limit_a(vehicle)
    assert limit == 20.0 and "DBC signal Current_L" in how


@pytest.mark.parametrize(("declared", "factor"), [("s", 1e3), ("ms", 1.0)])
def test_a_time_unit_off_by_1000_is_refused(tmp_path: Path, declared: str, factor: float) -> None:
    src = _write_set(
        tmp_path, time_factor=factor
    )  # ms written, s declared; or s written, ms declared
    report = _run(tmp_path, src, _layout(time_unit=declared))
    assert report.imported == []
    reason = report.runs[0].skipped_reason
    likely = "ms" if declared == "s" else "s"
    assert reason.startswith("imu_run0.csv: column stamp: ")
    assert f"times in {likely}, not {declared}?" in reason and "sensors.imu_rate_hz" in reason


def test_a_rate_far_off_without_a_unit_to_explain_it_is_a_warning(tmp_path: Path) -> None:
    src = _write_set(tmp_path, imu_hz=5.0)  # 20x below nominal, no time unit fits
    report = _run(tmp_path, src, _layout())
    assert len(report.imported) == 1
    assert report.runs[0].counts == {"imu_rate_off": 1}
    assert "0.05x: the wrong vehicle file or time_unit?" in report.runs[0].issues[0]


def test_acceleration_in_m_s2_declared_g_is_refused(tmp_path: Path) -> None:
    report = _run(tmp_path, _write_set(tmp_path), _layout(acc_unit="g"))
    assert report.imported == []
    reason = report.runs[0].skipped_reason
    assert reason.startswith("imu_run0.csv: column az")
    assert "unit 'g' declared: in m/s^2 (unit = \"m/s^2\")?" in reason


def test_gravity_in_g_declared_m_s2_is_a_warning(tmp_path: Path) -> None:
    report = _run(tmp_path, _write_set(tmp_path, gravity=1.0), _layout())
    assert len(report.imported) == 1
    assert report.runs[0].counts == {"imu_acc_unit": 1}
    assert 'unit = "g"?' in report.runs[0].issues[0]
