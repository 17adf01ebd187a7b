"""Every subcommand over hostile arguments: bad numbers, impossible schedules and runs,
scheduler addresses, output paths into missing folders or under regular files, and memory
bombs run in a child process under an address-space cap. Each failure exits 1 or 2 with
one line naming the problem, before any work (the rule of test_robustness.py).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import resource
import subprocess
import sys
from collections.abc import Sequence

import pytest
from cli_corpus import (
    assert_one_line,
    replay_argv,
    run_cli,
    vehicle_text,
)

from tracksense.pipeline.cli import build_parser

# fits on one OpenMP thread (conftest.py)
pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


# -- numbers and paths --------------------------------------------------------------------

BAD_NUMBERS = ("inf", "-inf", "nan", "1e309", "-1", "0", "abc", "", "1e12", "0x10", "1_0")


@pytest.mark.parametrize("value", BAD_NUMBERS)
def test_bad_numbers_are_usage_errors_before_any_work(corpus, tmp_path, value):
    rec, model, table = corpus["rec"], corpus["model"], corpus["table"]
    out = tmp_path / "x"
    cases = [
        (["simulate", "--terrain", "sand", "-o", out], "--duration"),
        (["simulate", "--terrain", "sand", "-o", out], "--seed"),
        (["simulate", "--campaign", "--out-dir", out], "--runs-per-terrain"),
        (["simulate", "--campaign", "--out-dir", out], "--workers"),
        (["extract", rec, "-o", f"{out}.csv"], "--window"),
        (["extract", rec, "-o", f"{out}.csv"], "--hop"),
        (["extract", rec, "-o", f"{out}.csv"], "--workers"),
        (["evaluate", table, "--classifier", "gbm", "--report", out], "--folds"),
        (["evaluate", table, "--classifier", "gbm", "--report", out], "--seed"),
        (["evaluate", table, "--classifier", "gbm", "--report", out], "--p-stay"),
        (["replay", rec, "--model", model], "--window"),
        (["replay", rec, "--model", model], "--p-stay"),
        (["live", "--sim", "sand:5", "--model", model], "--duration"),
        (["live", "--sim", "sand:5", "--model", model], "--seed"),
        (["live", "--sim", "sand:5", "--model", model], "--imu-baud"),
        (["record", "--sim", "sand", "-o", out], "--duration"),
        (["record", "--sim", "sand", "-o", out], "--split-duration"),
        (["record", "--sim", "sand", "-o", out], "--sim-speed"),
        (["live", "--sim", "sand:5", "--model", model], "--speed"),
    ]
    for prefix, option in cases:
        argv = [*prefix, option, value]
        parsed = _parse(argv)
        if parsed is None:  # refused by argparse: exit 2, one line, nothing written
            assert not out.exists(), argv
            continue
        # accepted: then the value is an ordinary one for this option (a seed may be 0)
        number = getattr(parsed, option.lstrip("-").replace("-", "_"))
        assert math.isfinite(number) and number >= 0, argv
        assert value == "1_0" or (value == "0" and option == "--seed"), argv  # 1_0 is 10


def _parse(argv: list) -> object:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            return build_parser().parse_args([str(a) for a in argv])
        except SystemExit as exc:
            assert exc.code == 2
    assert_one_line(2, err.getvalue(), argv)
    return None


def test_simulated_schedules_and_runs_beyond_memory(corpus, tmp_path):
    model = corpus["model"]
    bad = ("sand:1e12", "sand:inf", "sand:nan", "sand:-5", "sand", ":5", "sand:5,")
    # numbers in ASCII notation only, as every number option (float() takes these)
    for schedule in (*bad, "sand:2_0", "sand:\uff12\uff10", "sand:\u0662\u0660"):
        code, err = run_cli(["live", "--sim", schedule, "--model", model])
        assert_one_line(code, err, [schedule])
        assert code == 2 and "TERRAIN:SECONDS" in err  # bad usage
    for argv in (
        ["live", "--sim", "sand:600000", "--model", model],
        ["record", "--sim", "sand", "-o", tmp_path / "r.mcap", "--duration", "600000"],
        [
            "record",
            "--sim",
            "sand",
            "-o",
            tmp_path / "r.mcap",
            "--sim-speed",
            "1000",
            "--duration",
            "600000",
        ],
    ):
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        assert code == 1 and "GiB of memory" in err and not (tmp_path / "r.mcap").exists()


def test_scheduler_addresses(corpus, tmp_path):
    for address in ("notaurl", "tcp://", "tcp://host", "http://host:80", "tcp://h:99999"):
        argv = ["extract", corpus["rec"], "-o", tmp_path / "f.csv", "--engine", "dask"]
        code, err = run_cli([*argv, "--scheduler", address])
        assert_one_line(code, err, argv)
        assert code == 2 and "scheduler" in err
    code, err = run_cli(["extract", corpus["rec"], "-o", tmp_path / "f.csv", "--scheduler", "h:1"])
    assert code == 2 and "--engine dask" in err  # a usage error


def test_output_paths_are_checked_before_any_work(corpus, tmp_path):
    rec, model, table = corpus["rec"], corpus["model"], corpus["table"]
    plain = tmp_path / "plain"
    plain.write_text("a regular file")
    for target in (tmp_path / "missing" / "x", plain / "x"):
        argvs = [
            ["simulate", "--terrain", "sand", "--duration", "1", "-o", target],
            ["simulate", "--campaign", "--out-dir", plain / "d"],
            ["inspect", "--recover", rec, "-o", target],
            ["import-csv", tmp_path, "-o", plain / "d"],
            ["extract", rec, "-o", f"{target}.csv"],
            ["train", table, "--classifier", "gbm", "-o", target],
            ["evaluate", table, "--classifier", "gbm", "--report", plain / "r"],
            ["record", "--sim", "sand", "-o", target],
            ["live", "--sim", "sand:5", "--model", model, "-o", target],
        ]
        for argv in argvs:
            code, err = run_cli(argv)
            assert_one_line(code, err, argv)
            assert code == 2 and ("does not exist" in err or "is a file" in err), (argv, err)
    # a folder where a file is wanted, and a file where a folder is wanted
    code, err = run_cli(["train", table, "--classifier", "gbm", "-o", tmp_path])
    assert code == 2 and "is a folder" in err
    code, err = run_cli(["evaluate", table, "--classifier", "gbm", "--report", plain])
    assert code == 2 and "is a file" in err


# -- memory: hostile inputs in a child process under an address-space cap -----------------

CAP_BYTES = 3 << 30  # numpy + scipy + scikit-learn map ~1 GiB; the bombs ask for far more


def _capped(argv: Sequence[str]) -> subprocess.CompletedProcess:
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (CAP_BYTES, CAP_BYTES))

    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "tracksense.pipeline.cli", *map(str, argv)],
        capture_output=True,
        text=True,
        preexec_fn=limit,
        env=env,
        timeout=120,
    )


@pytest.mark.slow
def test_memory_bombs_are_refused_under_a_memory_cap(corpus, tmp_path):

    # a ~1 MB model file listing a 1 GiB member with its true digest
    from model_bomb import write_member_bomb

    bomb = write_member_bomb(corpus["model"], tmp_path / "bomb.tsm", 1 << 30)
    assert bomb.stat().st_size < 2 << 20
    fast = vehicle_text().replace("imu_rate_hz = 400.0", "imu_rate_hz = 1e9")
    (tmp_path / "fast.toml").write_text(fast)
    for argv, words in (
        (replay_argv(corpus, bomb), "declares 1073741824 bytes"),
        (["simulate", "--terrain", "sand", "--duration", "1e12", "-o", tmp_path / "s"], "week"),
        (["simulate", "--terrain", "sand", "--duration", "6e5", "-o", tmp_path / "s"], "GiB"),
        (
            [
                "simulate",
                "--config",
                tmp_path / "fast.toml",
                "--terrain",
                "mud",
                "-o",
                tmp_path / "f",
            ],
            "imu_rate_hz",
        ),
    ):
        done = _capped(argv)
        assert_one_line(done.returncode, done.stderr, argv)
        assert done.returncode in (1, 2) and words in done.stderr, (argv, done.stderr)


def test_playback_speed_bounded_below_and_above(corpus) -> None:
    """A --speed that would stretch the replay over days (1e-9) is a typo: refused, exit 2."""
    model, rec = str(corpus["model"]), str(corpus["rec"])
    for value in ("1e-9", "0.001", "1001"):
        for prefix in (
            ["replay", rec, "--model", model, "--realtime"],
            ["live", "--sim", "sand:5", "--model", model],
        ):
            assert _parse([*prefix, "--speed", value]) is None, (prefix, value)
    for value in ("0.01", "0.5", "1000"):
        assert _parse(["replay", rec, "--model", model, "--realtime", "--speed", value]) is not None


def test_a_persistence_that_never_lets_the_terrain_change_is_refused():
    """--p-stay 1 held the first terrain whatever the windows said: refused (exit 2)."""
    import argparse

    from tracksense.pipeline.argtypes import persistence

    assert persistence("0.92") == 0.92
    for bad in ("1", "1.0", "0", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            persistence(bad)
