"""Every subcommand over damaged and hostile inputs: exit 0/1/2, one line, no traceback.

The corpus: truncated, bit-flipped and garbage recordings, tables, model files, vehicle
files and report folders; semantically hostile tables (NaN, inf, strings, one class) and
manifests; bad numbers; output paths into missing folders or under regular files. The
rule (README, "The command line"): exit 0 on success, 1 for a runtime failure, 2 for bad
usage, each failure one line on stderr naming the problem, never a traceback. A few
memory-hungry inputs run in a child process under an address-space cap.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import resource
import subprocess
import sys
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tracksense.pipeline.cli import build_parser, main

# every subcommand, as `tracksense --help` lists them (a new one must join the corpus)
SUBCOMMANDS = (
    "simulate",
    "inspect",
    "import-csv",
    "extract",
    "train",
    "evaluate",
    "report",
    "record",
    "live",
    "replay",
    "label",
    "import",
    "export-bn",
)
FAST = settings(
    max_examples=30,
    deadline=None,  # a loaded machine: assert on outcomes, not on time
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,  # the same corpus every run: a failure reproduces
)


def run_cli(argv: Sequence[str]) -> tuple[int, str]:
    """Run ``tracksense ARGV`` in this process: (exit code, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse: usage errors and --help
            code = exc.code if isinstance(exc.code, int) else 0
    return code, err.getvalue()


def assert_one_line(code: int, err: str, argv: Sequence[str] = ()) -> None:
    """The CLI rule: exit 0/1/2; a failure is one stderr line naming the command."""
    where = f"tracksense {' '.join(map(str, argv))}"
    assert code in (0, 1, 2), f"{where}: exit {code}: {err}"
    assert "Traceback" not in err and "usage:" not in err, f"{where}: {err}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert not any(line[0].isspace() for line in lines), f"{where}: {err}"
    errors = [line for line in lines if ": error: " in line]
    if code != 0:
        assert len(errors) == 1, f"{where}: exit {code} with stderr {err!r}"
        assert errors[0].startswith("tracksense"), errors[0]
    else:
        assert not errors, f"{where}: exit 0 with {errors}"


def check(argv: Sequence[str]) -> int:
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    return code


# -- the valid inputs the corpus damages --------------------------------------------------


@pytest.fixture(autouse=True, scope="module")
def one_openmp_thread():
    """Fits on one OpenMP thread: on a loaded 2-core machine OpenMP's spinning threads
    turn a 0.5 s boosting fit of 36 windows into 90 s (measured)."""
    import sklearn.ensemble  # noqa: F401  (loads the OpenMP runtime the limit applies to)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="openmp"):
        yield


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.config import load_vehicle_config
    from tracksense.features.table import FEATURE_COLUMNS, PAPER_FEATURES
    from tracksense.pipeline.extract import write_table
    from tracksense.pipeline.simulate.run import simulate_recording

    root = tmp_path_factory.mktemp("corpus")
    rec = simulate_recording(load_vehicle_config(), "sand", 3.0, root / "rec.mcap", seed=2)
    table = _table(np.random.default_rng(0))
    write_table(table, root / "table.parquet")
    # the damaged-file corpus: the paper's four features keep each fit of a table that
    # survives its damage short
    small = table[[c for c in table.columns if c not in FEATURE_COLUMNS or c in PAPER_FEATURES]]
    write_table(small, root / "small.parquet")
    write_table(small, root / "small.csv")
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    save_model(model, root / "model.tsm", training_table=table)
    return {
        "root": root,
        "rec": rec,
        "table": root / "table.parquet",
        "small": root / "small.parquet",
        "csv": root / "small.csv",
        "model": root / "model.tsm",
    }


def _table(rng: np.random.Generator, classes: Sequence[str] = ("asphalt", "mud", "sand")):
    """A small labelled feature table: 3 runs per class, 4 windows of 1 s per run."""
    from tracksense.features.table import FEATURE_COLUMNS, rows_to_frame

    rows = []
    for k, label in enumerate(classes):
        for run in range(3):
            for w in range(4):
                row = {c: rng.normal(k, 1.0) for c in FEATURE_COLUMNS}
                row |= {
                    "recording": f"{label}_{run}",
                    "label": label,
                    "t_start": float(w),
                    "t_end": float(w + 1),
                    "maneuver": "straight",
                    "valid": True,
                    "n_imu": 400,
                    "n_motor": 100,
                    "invalid_reason": "",
                    "nan_reasons": "",
                }
                rows.append(row)
    return rows_to_frame(rows)


def _damage(data: bytes, how: str, where: float, byte: int) -> bytes:
    """Truncate, flip a byte, zero a stretch, or replace by garbage."""
    i = int(where * max(len(data) - 1, 0))
    if how == "truncate":
        return data[:i]
    if how == "flip":
        return data[:i] + bytes([data[i] ^ (byte or 1)]) + data[i + 1 :]
    if how == "zero":
        return data[:i] + bytes(min(4096, len(data) - i)) + data[i + 4096 :]
    return bytes((byte * (j + 7)) % 256 for j in range(64 + i % 4096))


DAMAGE = st.tuples(
    st.sampled_from(("truncate", "flip", "zero", "garbage")),
    st.floats(0.0, 1.0),
    st.integers(0, 255),
)


def test_the_corpus_covers_every_subcommand():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(SUBCOMMANDS)


# -- recordings ---------------------------------------------------------------------------


@FAST
@given(damage=DAMAGE)
def test_damaged_recordings(corpus, damage):
    bad = corpus["root"] / "bad.mcap"
    bad.write_bytes(_damage(corpus["rec"].read_bytes(), *damage))
    out = corpus["root"] / "out"
    out.mkdir(exist_ok=True)
    check(["inspect", bad])
    check(["inspect", bad, "--json"])
    check(["inspect", "--recover", bad, "-o", out / "fixed.mcap"])
    check(["extract", bad, "-o", out / "f.parquet", "--window", "1", "--hop", "1", "--quiet"])
    check(["replay", bad, "--model", corpus["model"], "--window", "1", "--hop", "1"])
    segments = corpus["root"] / "segments.csv"
    segments.write_text("t_start,t_end,label\n0,1,sand\n1,2,mud\n")
    check(["label", bad, "--segments", segments, "-o", out / "labelled.mcap"])


@pytest.fixture(scope="module")
def import_sources(corpus) -> dict[str, Path]:
    """The corpus recording as a ROS 1 bag, ROS 2 .db3 and .mcap files and two CAN logs,
    each written by its format's own library (tests/bag_factory.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bag_factory import bag_from_recording, can_log_from_recording

    root = corpus["root"] / "sources"
    root.mkdir()
    out = {"bag": bag_from_recording(corpus["rec"], root / "run.bag", kind="ros1")}
    for kind, suffix in (("sqlite3", "db3"), ("mcap", "mcap")):
        folder = bag_from_recording(corpus["rec"], root / kind, kind=kind)
        out[suffix] = next(folder.glob(f"*.{suffix}"))
    for suffix in ("log", "blf"):
        out[suffix] = can_log_from_recording(corpus["rec"], root / f"run.{suffix}")
    out["imu"] = root / "imu.csv"
    out["imu"].write_text("time,wx,wy,wz,ax,ay,az\n0,0,0,0,0,0,9.8\n1,0,0,0,0,0,9.8\n")
    return out


@FAST
@given(damage=DAMAGE, which=st.sampled_from(("bag", "db3", "mcap", "log", "blf")))
def test_damaged_import_sources(corpus, import_sources, damage, which):
    src = import_sources[which]
    bad = src.with_name(f"bad{src.suffix}")
    bad.write_bytes(_damage(src.read_bytes(), *damage))
    imu = ["--imu", import_sources["imu"]] if which in ("log", "blf") else []
    check(["import", bad, *imu, "-o", corpus["root"] / "imported.mcap", "--quiet"])


def test_a_recording_without_tracksense_streams_is_an_error(corpus, tmp_path):
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/camera", "json", schema)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    code, err = run_cli(["extract", foreign, "-o", tmp_path / "f.parquet", "--quiet"])
    assert_one_line(code, err)
    assert code == 1 and "tracksense" in err.split(": error: ")[1] and "stream" in err
    assert not (tmp_path / "f.parquet").exists()


def test_a_window_longer_than_the_recording_is_said_in_one_line(corpus, tmp_path):
    code, err = run_cli(
        ["extract", corpus["rec"], "-o", tmp_path / "f.parquet", "--window", "60", "--quiet"]
    )
    assert_one_line(code, err)
    assert code == 1 and "shorter than one 60 s window" in err
    # with another recording that has windows, the short one is named and the rest written
    code, err = run_cli(
        ["extract", corpus["rec"], corpus["rec"], "-o", tmp_path / "g.parquet", "--quiet"]
    )
    assert code == 1 and err.count("0 windows: ") == 2 and not (tmp_path / "g.parquet").exists()


# -- feature tables -----------------------------------------------------------------------


def _hostile_tables(corpus) -> dict[str, object]:
    from tracksense.features.table import FEATURE_COLUMNS

    base = _table(np.random.default_rng(1))
    out = {}
    t = base.copy()
    t[list(FEATURE_COLUMNS)] = np.nan
    out["all NaN"] = (t, "NaN in every window")
    t = base.copy()
    t["label"] = "sand"
    out["one class"] = (t, "single class")
    t = base.copy()
    t["mu_r"] = [f"{v:.2f} (est.)" for v in t["mu_r"]]  # text even after a CSV round trip
    out["string feature"] = (t, "not numeric")
    t = base.copy()
    t.loc[2, "current_mean"] = np.inf
    out["inf feature"] = (t, "infinite")
    t = base[[c for c in base.columns if c not in FEATURE_COLUMNS]].copy()
    out["no feature"] = (t, "no feature column")
    t = base.copy()
    t["valid"] = False
    out["no valid window"] = (t, "no valid labelled window")
    return out


@pytest.mark.parametrize(
    "case",
    ["all NaN", "one class", "string feature", "inf feature", "no feature", "no valid window"],
)
def test_tables_no_classifier_can_learn_from(corpus, tmp_path, case):
    from tracksense.pipeline.extract import write_table

    table, words = _hostile_tables(corpus)[case]
    for suffix in (".parquet", ".csv"):
        path = write_table(table, tmp_path / f"t{suffix}")
        for argv in (
            ["train", path, "--classifier", "gbm", "-o", tmp_path / "m.tsm"],
            ["evaluate", path, "--classifier", "gbm", "--report", tmp_path / "rep"],
        ):
            code, err = run_cli(argv)
            assert_one_line(code, err, argv)
            assert code == 1 and words in err, (argv, err)
    assert not (tmp_path / "m.tsm").exists() and not (tmp_path / "rep").exists()


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--folds", "200", "--cv", "window"], "has only 12 valid windows"),
        (["--folds", "200"], "the table has 9 recordings"),
        (["--folds", "1"], "must be >= 2"),
        (["--folds", "-3"], "must be >= 2"),
        (["--seed", "-1"], "must be in [0,"),
        (["--p-stay", "nan"], "finite"),
    ],
)
def test_fold_and_seed_arguments(corpus, tmp_path, extra, words):
    argv = ["evaluate", corpus["table"], "--classifier", "gbm", "--report", tmp_path / "r"]
    code, err = run_cli([*argv, *extra])
    assert_one_line(code, err)
    assert code in (1, 2) and words in err


@FAST
@given(damage=DAMAGE, suffix=st.sampled_from(("small", "csv")))
def test_damaged_table_files(corpus, damage, suffix):
    src = corpus[suffix]
    bad = corpus["root"] / f"bad{src.suffix}"
    bad.write_bytes(_damage(src.read_bytes(), *damage))
    out = corpus["root"] / "out"
    out.mkdir(exist_ok=True)
    fast = ["--no-calibration", "--no-gate"]
    check(["train", bad, "--classifier", "gbm", "-o", out / "m.tsm", *fast])
    check(["evaluate", bad, "--classifier", "gbm", "--report", out / "r", "--folds", "2", *fast])


# -- model files --------------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=6,
)
MANIFEST_KEYS = (
    "format",
    "version",
    "kind",
    "params",
    "feature_names",
    "fitted_on_table",
    "n_features_in",
    "classes",
    "windowing",
    "settings",
    "gate",
    "members",
    "metadata",
)


def _replay(corpus, model: Path) -> list[str]:
    return ["replay", corpus["rec"], "--model", model, "--window", "1", "--hop", "1"]


@FAST
@given(damage=DAMAGE)
def test_damaged_model_files(corpus, damage):
    bad = corpus["root"] / "bad.tsm"
    bad.write_bytes(_damage(corpus["model"].read_bytes(), *damage))
    check(_replay(corpus, bad))
    check(["export-bn", bad, "-o", corpus["root"] / "net.bif"])


@FAST
@given(key=st.sampled_from(MANIFEST_KEYS), value=JSON_VALUES)
def test_hostile_manifest_entries(corpus, key, value):
    with zipfile.ZipFile(corpus["model"]) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    manifest = json.loads(members["manifest.json"])
    manifest[key] = value
    members["manifest.json"] = json.dumps(manifest).encode()
    bad = corpus["root"] / "manifest.tsm"
    with zipfile.ZipFile(bad, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    check(_replay(corpus, bad))
    check(["export-bn", bad, "-o", corpus["root"] / "net.xmlbif"])


def test_model_files_of_other_kinds(corpus, tmp_path):
    for name, data in {
        "empty.tsm": b"",
        "pickle.tsm": b"\x80\x04K\x01.",
        "text.tsm": "ünïcode".encode(),
    }.items():
        (tmp_path / name).write_bytes(data)
        check(_replay(corpus, tmp_path / name))
    (tmp_path / "dir.tsm").mkdir()
    check(_replay(corpus, tmp_path / "dir.tsm"))
    check(_replay(corpus, tmp_path / "missing.tsm"))
    check(["live", "--sim", "asphalt:5", "--model", tmp_path / "pickle.tsm"])


# -- vehicle files ------------------------------------------------------------------------

HOSTILE_TOML = st.sampled_from(
    ("inf", "-inf", "nan", "-1", "0", "1e308", "1e-308", "99999999999999999999", '"x"', "[]", "{}")
)


def _vehicle_text() -> str:
    from importlib import resources

    return (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text()


@FAST
@given(line=st.integers(0, 200), value=HOSTILE_TOML)
def test_hostile_vehicle_values(corpus, line, value):
    lines = _vehicle_text().splitlines()
    numeric = [i for i, t in enumerate(lines) if "=" in t and t.split("=")[1].strip()[:1].isdigit()]
    i = numeric[line % len(numeric)]
    key = lines[i].split("=")[0]
    lines[i] = f"{key}= {value}"
    bad = corpus["root"] / "vehicle.toml"
    bad.write_text("\n".join(lines))
    out = corpus["root"] / "out"
    out.mkdir(exist_ok=True)
    check(["simulate", "--config", bad, "--terrain", "mud", "--duration", "0.5", "-o", out / "s"])
    check(["extract", corpus["rec"], "--config", bad, "-o", out / "v.csv", "--quiet"])


@FAST
@given(damage=DAMAGE)
def test_damaged_vehicle_files(corpus, damage):
    bad = corpus["root"] / "damaged.toml"
    bad.write_bytes(_damage(_vehicle_text().encode(), *damage))
    out = corpus["root"] / "out"
    out.mkdir(exist_ok=True)
    check(["simulate", "--config", bad, "--terrain", "sand", "--duration", "0.5", "-o", out / "d"])


def test_vehicle_files_that_are_not_text(corpus, tmp_path):
    cases = {
        "latin1.toml": "[vehicle]\nname = 'caf\xe9'\n".encode("latin-1"),
        "nested.toml": b"a = " + b"[" * 5000 + b"]" * 5000,
        "nul.toml": b"\x00\x00\x00",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        argv = ["simulate", "--config", tmp_path / name, "--terrain", "sand", "-o", tmp_path / "x"]
        code, err = run_cli(argv)
        assert_one_line(code, err, argv)
        assert code == 1 and name in err
    code, err = run_cli(["simulate", "--config", tmp_path / "latin1.toml", "--terrain", "sand"])
    assert "not UTF-8" in err or "-o FILE" in err


# -- CSV data sets (import-csv) -----------------------------------------------------------


def _csv_pair(rng: np.random.Generator) -> tuple[str, str]:
    """A 3 s BorealTC-layout run: imu_00.csv at 100 Hz, pro_00.csv at 6.5 Hz."""
    t_imu, t_pro = np.arange(300) / 100.0, np.arange(20) / 6.5
    imu = ["time,wx,wy,wz,ax,ay,az"] + [
        ",".join(f"{v:.4f}" for v in (t, *rng.normal(size=6))) for t in t_imu
    ]
    pro = ["time,curL,curR,velL,velR"] + [
        ",".join(f"{v:.4f}" for v in (t, *rng.uniform(0, 1, size=4))) for t in t_pro
    ]
    return "\n".join(imu) + "\n", "\n".join(pro) + "\n"


@FAST
@given(damage=DAMAGE, which=st.sampled_from(("imu_00.csv", "pro_00.csv")))
def test_damaged_csv_data_sets(corpus, damage, which):
    import shutil

    src = corpus["root"] / "csv_src"
    shutil.rmtree(src, ignore_errors=True)
    (src / "SAND").mkdir(parents=True)
    imu, pro = _csv_pair(np.random.default_rng(4))
    files = {"imu_00.csv": imu.encode(), "pro_00.csv": pro.encode()}
    files[which] = _damage(files[which], *damage)
    for name, data in files.items():
        (src / "SAND" / name).write_bytes(data)
    out = corpus["root"] / "csv_out"
    shutil.rmtree(out, ignore_errors=True)
    check(["import-csv", src, "--vehicle", "husky", "-o", out, "--no-progress"])


# -- report folders -----------------------------------------------------------------------


@FAST
@given(value=JSON_VALUES, key=st.sampled_from(("confusion", "classes", "accuracy", "per_class")))
def test_hostile_report_folders(corpus, tmp_path_factory, value, key):
    rep = tmp_path_factory.mktemp("rep")
    metrics = {
        "classifier": "gbm",
        "cv": "run",
        "classes": ["a", "b"],
        "accuracy": 0.5,
        "confusion": {"counts": [[1, 1], [1, 1]]},
    }
    metrics[key] = value
    (rep / "metrics.json").write_text(json.dumps(metrics))
    check(["report", rep])


def test_report_folders_that_are_not_reports(tmp_path):
    check(["report", tmp_path / "missing"])
    check(["report", tmp_path])
    (tmp_path / "metrics.json").write_bytes(b"\xff\xfe{")
    check(["report", tmp_path])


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
    for schedule in ("sand:1e12", "sand:inf", "sand:nan", "sand:-5", "sand", ":5", "sand:5,"):
        code, err = run_cli(["live", "--sim", schedule, "--model", model])
        assert_one_line(code, err, [schedule])
        assert code == 1 and "TERRAIN:SECONDS" in err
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
            "600",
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
    assert code == 1 and "--engine dask" in err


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
    fast = _vehicle_text().replace("imu_rate_hz = 400.0", "imu_rate_hz = 1e9")
    (tmp_path / "fast.toml").write_text(fast)
    for argv, words in (
        (_replay(corpus, bomb), "declares 1073741824 bytes"),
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
