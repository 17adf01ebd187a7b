"""The CLI's edges: argument types, vehicle-file limits, learnable tables, run budgets."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest
from cli_corpus import window_row
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.errors import ConfigError, FeatureError, TracksenseError
from tracksense.pipeline import argtypes


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_positive_float_takes_exactly_the_finite_positive_numbers(x):
    ok = math.isfinite(x) and x > 0
    try:
        assert argtypes.positive_float(repr(x)) == x and ok
    except argparse.ArgumentTypeError:
        assert not ok


@pytest.mark.parametrize(
    ("func", "good", "bad"),
    [
        (argtypes.positive_duration, ["1", "0.5", "604800"], ["0", "inf", "1e12", "-3", "x"]),
        (argtypes.window_length, ["0.01", "10", "1.7"], ["0.001", "1e9", "nan"]),
        (argtypes.seed, ["0", "1", "4294967295"], ["-1", "4294967296", "1.5", "inf"]),
        (argtypes.folds, ["2", "10"], ["1", "0", "-3", "2.5"]),
        (argtypes.positive_int, ["1", "9"], ["0", "-1", "1e3"]),
        (argtypes.persistence, ["0.5", "0.999"], ["0", "1", "1.01", "nan"]),
        (
            argtypes.scheduler_address,
            ["tcp://127.0.0.1:8786", "127.0.0.1:8786", "tls://host:1", "inproc://10.0.0.1/1/2"],
            ["notaurl", "tcp://", "http://h:80", "tcp://h:99999", "tcp://h"],
        ),
    ],
)
def test_argument_types(func, good, bad):
    for text in good:
        func(text)
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            func(text)


def test_workers_are_bounded_by_the_machine():
    import os

    limit = argtypes.WORKERS_PER_CORE * (os.cpu_count() or 1)
    assert argtypes.workers(str(limit)) == limit
    with pytest.raises(argparse.ArgumentTypeError, match="per core"):
        argtypes.workers(str(limit + 1))


def test_output_paths(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert argtypes.output_file(str(tmp_path / "m.tsm"))
    assert argtypes.output_file(str(plain))  # overwriting a file is allowed
    assert argtypes.output_dir(str(tmp_path / "new" / "deeper"))  # folders are created
    for text, words in (
        (tmp_path / "missing" / "m.tsm", "does not exist"),
        (plain / "m.tsm", "is a file"),
        (tmp_path, "is a folder"),
        ("", "empty"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match=words):
            argtypes.output_file(str(text))
    for text, words in ((plain, "is a file"), (plain / "sub", "is a file")):
        with pytest.raises(argparse.ArgumentTypeError, match=words):
            argtypes.output_dir(str(text))
    assert not list(tmp_path.glob(".tracksense-probe-*"))  # the probes leave nothing


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_a_pseudo_file_system_is_not_writable_even_for_root():
    # os.access says yes to root here; the probe tries a file, as the command would
    for check, text in (
        (argtypes.output_dir, "/proc/report"),
        (argtypes.output_file, "/proc/m.tsm"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match="not writable"):
            check(text)


# -- vehicle files ------------------------------------------------------------------------


def _bundled_text() -> str:
    from importlib import resources

    return (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text()


def test_a_non_utf8_vehicle_file_is_one_line(tmp_path):
    path = tmp_path / "v.toml"
    path.write_bytes(_bundled_text().replace("maXXII", "caf\xe9").encode("latin-1"))
    with pytest.raises(ConfigError, match=r"byte 0xe9 at offset \d+ is not UTF-8") as err:
        load_vehicle_config(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_oversized_and_nested_vehicle_files(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    with pytest.raises(ConfigError, match="is not a vehicle config"):
        load_vehicle_config(big)
    with pytest.raises(ConfigError, match="nested too deeply"):
        parse_vehicle_config("a = " + "[" * 5000 + "]" * 5000)


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ("imu_rate_hz = 400.0", "imu_rate_hz = 1e9", "must be <= 10000 Hz"),
        ("motor_rate_hz = 100.0", "motor_rate_hz = 0.0", "must be > 0"),
        ("hop_s = 5.0", "hop_s = 1e-308", "features.hop_s"),
        ("window_s = 10.0", "window_s = 1e300", "features.window_s"),
        ("mass_kg = 40.0", "mass_kg = 99999999999999999999999", "out of range"),
    ],
)
def test_absurd_vehicle_values_are_refused(old, new, words):
    text = _bundled_text()
    assert old in text
    with pytest.raises(ConfigError, match=words):
        parse_vehicle_config(text.replace(old, new))


def test_the_bundled_vehicles_pass_the_limits():
    for name in ("maxxii", "husky"):
        config = load_vehicle_config(name)
        assert config.features.hop_s >= 1 / config.sensors.motor_rate_hz


# -- tables -------------------------------------------------------------------------------


def _table():
    from tracksense.features.table import FEATURE_COLUMNS, rows_to_frame

    rng = np.random.default_rng(5)
    rows = [
        window_row({c: rng.normal() for c in FEATURE_COLUMNS}, f"r{i % 4}", label, i)
        for i, label in enumerate(("sand", "mud") * 4)
    ]
    return rows_to_frame(rows)


def test_check_learnable():
    from tracksense.features.table import FEATURE_COLUMNS, check_learnable

    table = _table()
    check_learnable(table)
    partly_nan = table.copy()
    partly_nan["mu_r"] = np.nan  # one NaN feature is normal (a band above Nyquist)
    check_learnable(partly_nan)
    cases = []
    t = table.copy()
    t[list(FEATURE_COLUMNS)] = np.nan
    cases.append((t, "NaN in every window"))
    t = table.copy()
    t["label"] = "mud"
    cases.append((t, r"single class \('mud'\)"))
    t = table.copy()
    t["current_mean"] = "high"
    cases.append((t, "not numeric: current_mean"))
    t = table.copy()
    t.loc[3, "acc_h1_db"] = -np.inf
    cases.append((t, "infinite values in 1 window"))
    cases.append((table.drop(columns=list(FEATURE_COLUMNS)), "no feature column"))
    t = table.copy()
    t["t_end"] = "later"
    cases.append((t, "t_end is not numeric"))
    t = table.copy()
    t["valid"] = "yes"
    cases.append((t, "valid is not true/false"))
    for bad, words in cases:
        with pytest.raises(FeatureError, match=words) as err:
            check_learnable(bad)
        assert "\n" not in str(err.value)


# -- budgets ------------------------------------------------------------------------------


def test_simulation_budget(tmp_path):
    from tracksense.pipeline.simulate.run import check_simulation_budget

    config = load_vehicle_config()
    check_simulation_budget(config, 60.0, runs=1, workers=1, out=tmp_path / "x.mcap")
    with pytest.raises(TracksenseError, match="GiB of memory"):
        check_simulation_budget(config, 6e5, runs=1, workers=1, out=tmp_path / "x.mcap")
    with pytest.raises(TracksenseError, match="GiB on disk"):
        check_simulation_budget(config, 600.0, runs=10**7, workers=1, out=tmp_path / "d")


def test_a_small_disk_budget_is_in_mib_and_says_no_runs_for_one(tmp_path, monkeypatch):
    """QA op 7: 'need ~0.0 GiB on disk (0.0 GiB free)'; live and record named 'run(s)'."""
    import shutil

    from tracksense.pipeline.simulate.run import (
        SIM_BYTES_PER_SAMPLE_DISK,
        byte_size,
        check_simulation_budget,
    )

    config = load_vehicle_config()
    rate = config.sensors.imu_rate_hz + 2 * config.sensors.motor_rate_hz
    need = 60.0 * rate * SIM_BYTES_PER_SAMPLE_DISK
    free = 2 * 2**20  # a 2 MiB tmpfs
    assert need > free  # the premise: 60 s does not fit
    usage = shutil.disk_usage(tmp_path)._replace(free=free)
    monkeypatch.setattr(shutil, "disk_usage", lambda _path: usage)
    with pytest.raises(TracksenseError) as one:
        check_simulation_budget(config, 60.0, runs=1, workers=1, out=tmp_path / "x.mcap")
    assert str(one.value) == (
        f"60 s of simulated data needs ~{byte_size(need)} on disk (2.0 MiB free in {tmp_path})"
    )
    assert "MiB on disk" in str(one.value) and "run" not in str(one.value)
    with pytest.raises(TracksenseError, match=r"^3 runs of 60 s need ~\d+\.\d MiB on disk"):
        check_simulation_budget(config, 60.0, runs=3, workers=1, out=tmp_path / "d")
    sizes = [byte_size(b) for b in (512, 1536, 3.5 * 2**20, 2**30)]
    assert sizes == ["512 bytes", "1.5 KiB", "3.5 MiB", "1.0 GiB"]
