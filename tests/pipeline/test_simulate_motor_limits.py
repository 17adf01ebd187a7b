"""The simulator keeps the drivetrain physical for any vehicle file that loads: no sprocket
faster than its motor's no-load speed at the supply voltage, a vehicle whose soil resists
more than its tracks can thrust crawls (traction-limited), not runs away; a campaign that
cannot encode a run says which run, with plain numbers."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.pipeline.simulate.world import HIDDEN

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cli_corpus import assert_one_line, run_cli


def _heavy() -> object:
    """The bundled vehicle at 3 times its mass: mud resists more than its tracks thrust."""
    text = load_vehicle_config().toml_text
    assert "mass_kg = 40.0" in text
    return parse_vehicle_config(text.replace("mass_kg = 40.0", "mass_kg = 120.0", 1))


def _no_load_track_speed(config, run) -> float:
    """Upper bound of r w_nl over the run: V / (k_e N) at the highest battery EMF and the
    warmest temperature's k_e (flux falls with temperature), in m/s of track."""
    dtr = config.drivetrain
    dtemp = max(HIDDEN.temp_range_c) - HIDDEN.temp_ref_c
    k_e = dtr.torque_constant_nm_per_a * (1 + HIDDEN.kt_per_c * dtemp)
    return run.params["battery_v0"] / (k_e * dtr.gear_ratio) * dtr.sprocket_radius_m


@pytest.mark.parametrize("seed", [0, 1])
def test_a_heavy_vehicle_in_mud_crawls_within_its_motors(seed: int) -> None:
    from tracksense.pipeline.simulate.dynamics import MAX_SLIP, simulate_run

    config = _heavy()
    run = simulate_run(config, "mud", 60.0, seed=seed)
    r = config.drivetrain.sprocket_radius_m
    v_max = _no_load_track_speed(config, run)
    noise = 5 * HIDDEN.speed_noise_rad_s * r  # the speed sensor's noise on top
    for side in (run.sprocket_speed_left, run.sprocket_speed_right):
        assert np.all(np.isfinite(side))
        assert np.abs(side).max() * r <= v_max + noise  # before: 165 rad/s (no-load 6.7)
    assert np.abs(run.true_speed).max() <= v_max  # before: 12.9 m/s
    spinning = np.maximum(run.true_slip_left, run.true_slip_right) >= MAX_SLIP * 0.999
    assert spinning.mean() > 0.05  # the soil does resist more than the tracks thrust there
    assert np.abs(run.true_speed[spinning]).mean() < 0.1 * np.abs(run.true_speed).max()


def test_the_bundled_vehicle_is_untouched_where_the_limits_do_not_bind(monkeypatch) -> None:
    """A paper run of the bundled vehicle below its no-load speed: the same arrays with the
    limits taken out (they change only what is beyond the motors)."""
    from tracksense.pipeline.simulate import dynamics

    config = load_vehicle_config()
    limited = dynamics.simulate_run(config, "asphalt", 30.0, seed=0)
    monkeypatch.setattr(dynamics, "_motor_limited", lambda w, vs, vg: (vs, vg))
    monkeypatch.setattr(dynamics, "_traction_limited", lambda w, f, s, v: f)
    free = dynamics.simulate_run(config, "asphalt", 30.0, seed=0)
    for name in ("sprocket_speed_left", "current_right", "true_speed", "acc", "voltage"):
        np.testing.assert_array_equal(getattr(limited, name), getattr(free, name))


def test_a_campaign_failure_names_its_run_in_plain_numbers(tmp_path: Path) -> None:
    """A DBC whose current signal is narrower than the motors draw: one line naming the
    run, its terrain and the value as a number (no np.float64 repr)."""
    dbc = load_vehicle_config().dbc_path().read_text()
    assert dbc.count("[-327.68|327.67]") == 2
    (tmp_path / "narrow.dbc").write_text(dbc.replace("[-327.68|327.67]", "[-5|5]"))
    text = load_vehicle_config().toml_text.replace(
        'dbc = "tracksense_dual_dc.dbc"', 'dbc = "narrow.dbc"', 1
    )
    (tmp_path / "narrow.toml").write_text(text)
    argv = ["simulate", "--config", tmp_path / "narrow.toml", "--campaign",
            "--runs-per-terrain", "1", "--duration", "12", "--out-dir", tmp_path / "camp",
            "--quiet"]  # fmt: skip
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    assert code == 1 and "campaign run asphalt_00.mcap (asphalt, seed " in err, err
    assert "np.float64" not in err and "MotorLeft.Current_L: value " in err
    value = float(err.split("MotorLeft.Current_L: value ")[1].split()[0])
    assert abs(value) > 5
