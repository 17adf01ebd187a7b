"""What a user's input must be (QA dmg 6, 14, 15): a regular file (a FIFO never blocks,
a folder is named), plain ASCII numbers, names without control characters; the vehicle
file's DBC a DBC (its content never echoed) and its fundamental band below Nyquist."""

from __future__ import annotations

import os
from importlib import resources

import pytest

from tracksense.class_labels import label_problem
from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.errors import ConfigError
from tracksense.inputs import control_character, plain_float, plain_int, regular_file

MAXXII = (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text()


@pytest.mark.parametrize("text", ["1", "-0.5", " 2.0 ", "1e-3", ".5", "5.", "+3E2", "inf", "nan"])
def test_plain_float_takes_ascii_notation(text):
    assert plain_float(text) == pytest.approx(float(text), nan_ok=True)


@pytest.mark.parametrize("text", ["1_0", "2_0", "\uff12", "\u0662", "0x10", "", "1e", "--1"])
def test_plain_float_refuses_what_float_would_stretch(text):
    with pytest.raises(ValueError):
        plain_float(text)


def test_plain_int():
    assert plain_int(" 12 ") == 12 and plain_int("-3") == -3
    for text in ("1_0", "\uff11", "1.0", ""):
        with pytest.raises(ValueError):
            plain_int(text)


def test_regular_file_names_what_it_is(tmp_path):
    fifo = tmp_path / "p.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="a FIFO"):
        regular_file(fifo, "vehicle config", ConfigError)  # returns: stat never blocks
    with pytest.raises(ConfigError, match="a folder, not a vehicle config"):
        regular_file(tmp_path, "vehicle config", ConfigError)
    with pytest.raises(ConfigError, match="no such vehicle config"):
        regular_file(tmp_path / "missing.toml", "vehicle config", ConfigError)
    with pytest.raises(ConfigError, match="a character device"):
        regular_file("/dev/null", "vehicle config", ConfigError)
    with pytest.raises(ConfigError, match="a FIFO"):
        load_vehicle_config(fifo)


def test_labels_and_names_without_control_characters():
    assert control_character("sand") is None
    assert control_character("mu\nd") == repr("\n")
    for label in ("mu\nd", "sa\x00nd", "a\tb", "x\x7f"):
        assert "control character" in (label_problem(label) or "")
    assert label_problem("gravel") is None
    with pytest.raises(ConfigError, match=r"vehicle.name: holds the control character '\\n'"):
        parse_vehicle_config(MAXXII.replace('name = "maXXII"', 'name = "ma\\nXXII"'))
    with pytest.raises(ConfigError, match=r"vehicle\.name"):
        parse_vehicle_config(MAXXII.replace('name = "maXXII"', 'name = "ma\\u0000XXII"'))


def test_fundamental_band_above_nyquist_refused():
    band = "fundamental_band_hz = [5.0, 15.0]"
    text = MAXXII.replace(band, "fundamental_band_hz = [5.0, 1500.0]")
    assert text != MAXXII
    with pytest.raises(ConfigError, match=r"fundamental_band_hz.*Nyquist frequency 200 Hz"):
        parse_vehicle_config(text)
    ok = MAXXII.replace(band, "fundamental_band_hz = [5.0, 150.0]")
    assert parse_vehicle_config(ok).features.fundamental_band_hz == (5.0, 150.0)


def test_dbc_that_is_not_a_dbc_is_named_not_echoed(tmp_path):
    from tracksense.drivers.can_bus import load_dbc

    secret = tmp_path / "passwd"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    toml = tmp_path / "v.toml"
    toml.write_text(MAXXII.replace('dbc = "tracksense_dual_dc.dbc"', 'dbc = "passwd"'))
    config = load_vehicle_config(toml)
    with pytest.raises(ConfigError) as err:
        load_dbc(config.dbc_path())
    assert "not a DBC file" in str(err.value) and "line 1" in str(err.value)
    assert "root:x" not in str(err.value)
    os.mkfifo(tmp_path / "fifo.dbc")
    toml.write_text(MAXXII.replace('dbc = "tracksense_dual_dc.dbc"', 'dbc = "fifo.dbc"'))
    with pytest.raises(ConfigError, match="a FIFO"):
        load_vehicle_config(toml).dbc_path()
