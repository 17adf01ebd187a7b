"""A DBC's own unit strings: a log whose currents are in mA (factor 10) decodes to the same
amperes as the default DBC's; an unknown unit is one line naming the signal and the unit."""

from __future__ import annotations

import sys
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import VehicleConfig, load_vehicle_config
from tracksense.drivers.can_bus import MotorDecoder, load_dbc
from tracksense.drivers.can_units import encoder_scale
from tracksense.drivers.recording.canlog import read_can_log
from tracksense.drivers.samples import CanFrame, CanFrameBlock
from tracksense.errors import ConfigError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import write_can_log

N = 200  # 100 Hz cycles
T0_NS = 1_700_000_000 * 10**9


def _dbc_text() -> str:
    return (resources.files("tracksense.drivers") / "dbc" / "tracksense_dual_dc.dbc").read_text()


def _vehicle(tmp_path: Path, dbc_text: str, encoder_only: bool = False) -> VehicleConfig:
    """maxxii.toml pointing at ``dbc_text`` written beside it (speeds from the encoders
    when ``encoder_only``)."""
    (tmp_path / "units.dbc").write_text(dbc_text)
    text = (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text("utf-8")
    text = text.replace('dbc = "tracksense_dual_dc.dbc"', 'dbc = "units.dbc"')
    if encoder_only:
        text = text.replace('speed_left = "MotorLeft.Speed_L"\n', "")
        text = text.replace('speed_right = "MotorRight.Speed_R"\n', "")
    path = tmp_path / "units.toml"
    path.write_text(text)
    return load_vehicle_config(path)


def _frames(dbc_path: Path, current_scale: float, speed_scale: float) -> CanFrameBlock:
    """Motor frames encoded by cantools from the DBC itself (values in its units)."""
    db = load_dbc(dbc_path)
    rng = np.random.default_rng(7)
    cur = np.round(rng.normal(24.0, 3.0, N), 2)  # A, on the 0.01 A grid of both DBCs
    speed = np.round(rng.normal(5.0, 0.5, N), 3)  # rad/s
    out = []
    for i in range(N):
        t = T0_NS + i * 10_000_000
        for name, side, dc in (("MotorLeft", "L", 0.0), ("MotorRight", "R", 1.0)):
            m = db.get_message_by_name(name)
            data = m.encode(
                {
                    f"Current_{side}": (cur[i] + dc) * current_scale,
                    f"Speed_{side}": speed[i] * speed_scale,
                    f"Encoder_{side}": (37 * i) % 65536,
                    f"BusVoltage_{side}": 12.5,
                    f"Fault_{side}": 0,
                    f"Counter_{side}": i % 16,
                }
            )
            out.append(CanFrame(t, m.frame_id, data, False, ""))
    return CanFrameBlock.from_frames(out)


def test_milliamp_dbc_gives_amperes(tmp_path) -> None:
    ma = _dbc_text().replace('(0.01,0) [-327.68|327.67] "A"', '(10,0) [-327680|327670] "mA"')
    assert ma.count('"mA"') == 2
    vehicle = _vehicle(tmp_path, ma)
    ref_vehicle = load_vehicle_config()
    frames_ma = _frames(vehicle.dbc_path(), 1000.0, 1.0)
    frames_a = _frames(ref_vehicle.dbc_path(), 1.0, 1.0)
    log = write_can_log(tmp_path / "run.log", frames_ma)
    got = read_can_log(log, vehicle).motors
    ref = MotorDecoder(ref_vehicle).decode_frames(frames_a)
    assert len(got) == len(ref) == N
    # mA on a 10 mA grid against A on a 0.01 A grid: the same amperes
    np.testing.assert_allclose(got.current_left, ref.current_left, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(got.current_right, ref.current_right, rtol=1e-12, atol=1e-9)
    assert 20 < np.nanmean(np.abs(got.current_left)) < 30
    # the frame-by-frame path gives what the vectorised one does
    dec = MotorDecoder(vehicle)
    rows = [s for s in (dec.feed(f) for f in frames_ma.frames()) if s is not None]
    np.testing.assert_array_equal([s.current_left for s in rows], got.current_left[: len(rows)])


def test_rpm_dbc_speed_is_converted(tmp_path) -> None:
    rpm = _dbc_text().replace('(0.001,0) [-32.768|32.767] "rad/s"', '(0.01,0) [-327|327] "rpm"')
    assert rpm.count('"rpm"') == 2
    vehicle = _vehicle(tmp_path, rpm)
    to_rpm = 60.0 / (2.0 * np.pi)
    got = MotorDecoder(vehicle).decode_frames(_frames(vehicle.dbc_path(), 1.0, to_rpm))
    ref_vehicle = load_vehicle_config()
    ref = MotorDecoder(ref_vehicle).decode_frames(_frames(ref_vehicle.dbc_path(), 1.0, 1.0))
    # rpm on a 0.01 grid: within half a step (0.0005 rad/s) of the rad/s DBC's
    np.testing.assert_allclose(got.sprocket_speed_left, ref.sprocket_speed_left, atol=1.2e-3)


def test_speed_unit_conflicting_with_dbc_is_refused(tmp_path) -> None:
    vehicle = _vehicle(tmp_path, _dbc_text())
    # the DBC says rad/s
    vehicle = replace(vehicle, can=replace(vehicle.can, speed_unit="rpm"))
    with pytest.raises(ConfigError, match=r"Speed_L is in 'rad/s' but can.speed_unit = 'rpm'"):
        MotorDecoder(vehicle)


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ('"A"', '"furlong"', r"Current_L \(current_left\) has unit 'furlong'"),
        ('"V"', '"bar"', r"BusVoltage_L \(voltage\) has unit 'bar'"),
        ('"rad/s"', '"knots"', r"Speed_L has unit 'knots', not a speed unit"),
        ('"counts"', '"inches"', r"Encoder_L has unit 'inches', not an encoder unit"),
    ],
)
def test_unknown_dbc_unit_is_one_line(tmp_path, old, new, pattern) -> None:
    vehicle = _vehicle(tmp_path, _dbc_text().replace(old, new), encoder_only=old == '"counts"')
    with pytest.raises(ConfigError, match=pattern) as err:
        MotorDecoder(vehicle)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ('"A"', '"amp"'),
        ('"A"', '"Ampere"'),
        ('"A"', '"amps"'),
        ('"A"', '" A "'),
        ('"V"', '"volt"'),
        ('"rad/s"', '"rad/sec"'),
        ('"counts"', '"Counts"'),
        ('"counts"', '"Ticks"'),
        ('"counts"', '"inc."'),
    ],
)
def test_dbc_unit_spellings_decode_as_the_base_unit(tmp_path, old, new) -> None:
    """Spellings DBC writers use for A, V, rad/s and counts decode as the default DBC does."""
    assert old in _dbc_text()
    vehicle = _vehicle(tmp_path, _dbc_text().replace(old, new), encoder_only=old == '"counts"')
    ref_vehicle = load_vehicle_config()
    if old == '"counts"':
        (tmp_path / "ref").mkdir()
        ref_vehicle = _vehicle(tmp_path / "ref", _dbc_text(), encoder_only=True)
    got = MotorDecoder(vehicle).decode_frames(_frames(vehicle.dbc_path(), 1.0, 1.0))
    ref = MotorDecoder(ref_vehicle).decode_frames(_frames(ref_vehicle.dbc_path(), 1.0, 1.0))
    assert len(got) == len(ref) == N
    for field in ("current_left", "sprocket_speed_left", "voltage"):
        if hasattr(ref, field):
            np.testing.assert_array_equal(getattr(got, field), getattr(ref, field))


@pytest.mark.parametrize("unit", ["RPM", "1/min", "U/min"])
def test_rpm_spellings_agree_with_speed_unit_rpm(tmp_path, unit) -> None:
    """Vector/German rpm spellings are rpm; can.speed_unit = "rpm" agrees with them (by factor)."""
    old = '(0.001,0) [-32.768|32.767] "rad/s"'
    text = _dbc_text().replace(old, f'(0.01,0) [-327|327] "{unit}"')
    vehicle = _vehicle(tmp_path, text)
    vehicle = replace(vehicle, can=replace(vehicle.can, speed_unit="rpm"))
    to_rpm = 60.0 / (2.0 * np.pi)
    got = MotorDecoder(vehicle).decode_frames(_frames(vehicle.dbc_path(), 1.0, to_rpm))
    ref_vehicle = load_vehicle_config()
    ref = MotorDecoder(ref_vehicle).decode_frames(_frames(ref_vehicle.dbc_path(), 1.0, 1.0))
    np.testing.assert_allclose(got.sprocket_speed_left, ref.sprocket_speed_left, atol=1.2e-3)


@pytest.mark.parametrize(("unit", "turns"), [("revs", 1.0), ("°", 1.0 / 360.0)])
def test_encoder_position_spellings(tmp_path, unit, turns) -> None:
    """An encoder in "revs" or "°" (a UTF-8 DBC, read by cantools as cp1252) is a position."""
    (tmp_path / "units.dbc").write_text(_dbc_text().replace('"counts"', f'"{unit}"'), "utf-8")
    vehicle = _vehicle(tmp_path, (tmp_path / "units.dbc").read_text("utf-8"), encoder_only=True)
    sig = (
        load_dbc(vehicle.dbc_path())
        .get_message_by_name("MotorLeft")
        .get_signal_by_name("Encoder_L")
    )
    k, _ = encoder_scale(vehicle, sig)
    assert k == pytest.approx(2.0 * np.pi * turns)


def test_unit_error_names_the_dbc_file(tmp_path) -> None:
    vehicle = _vehicle(tmp_path, _dbc_text().replace('"A"', '"furlong"'))
    with pytest.raises(ConfigError, match=r"units\.dbc: DBC signal Current_L"):
        MotorDecoder(vehicle)
