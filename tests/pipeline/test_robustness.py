"""Every subcommand over damaged and hostile files: exit 0/1/2, one line, no traceback.

The corpus: truncated, bit-flipped and garbage recordings, import sources, tables, model
files, vehicle files, CSV data sets and report folders; semantically hostile tables (NaN,
inf, strings, one class) and manifests. The rule (README, "The command line"): exit 0 on
success, 1 for a runtime failure, 2 for bad usage, each failure one line on stderr naming
the problem, never a traceback. Hostile arguments (numbers, paths, memory bombs):
test_robustness_arguments.py.
"""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_corpus import (
    FAST,
    assert_one_line,
    check,
    make_table,
    replay_argv,
    run_cli,
    vehicle_text,
)
from hypothesis import given
from hypothesis import strategies as st

from tracksense.pipeline.cli import build_parser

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

# fits on one OpenMP thread (conftest.py)
pytestmark = pytest.mark.usefixtures("one_openmp_thread", "small_cli_gbm")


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
    # two short recordings (another run: the same file twice is refused): each one named
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.simulate.run import simulate_recording

    other = simulate_recording(load_vehicle_config(), "mud", 3.0, tmp_path / "other.mcap", seed=3)
    code, err = run_cli(["extract", corpus["rec"], other, "-o", tmp_path / "g.parquet", "--quiet"])
    assert code == 1 and err.count("0 windows: ") == 2 and not (tmp_path / "g.parquet").exists()


# -- feature tables -----------------------------------------------------------------------


def _hostile_tables(corpus) -> dict[str, object]:
    from tracksense.features.table import FEATURE_COLUMNS

    base = make_table(np.random.default_rng(1))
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
    assert code == 2 and words in err  # options the table cannot take: bad usage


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


@FAST
@given(damage=DAMAGE)
def test_damaged_model_files(corpus, damage):
    bad = corpus["root"] / "bad.tsm"
    bad.write_bytes(_damage(corpus["model"].read_bytes(), *damage))
    check(replay_argv(corpus, bad))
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
    check(replay_argv(corpus, bad))
    check(["export-bn", bad, "-o", corpus["root"] / "net.xmlbif"])


def test_model_files_of_other_kinds(corpus, tmp_path):
    for name, data in {
        "empty.tsm": b"",
        "pickle.tsm": b"\x80\x04K\x01.",
        "text.tsm": "ünïcode".encode(),
    }.items():
        (tmp_path / name).write_bytes(data)
        check(replay_argv(corpus, tmp_path / name))
    (tmp_path / "dir.tsm").mkdir()
    check(replay_argv(corpus, tmp_path / "dir.tsm"))
    check(replay_argv(corpus, tmp_path / "missing.tsm"))
    check(["live", "--sim", "asphalt:5", "--model", tmp_path / "pickle.tsm"])


# -- vehicle files ------------------------------------------------------------------------

HOSTILE_TOML = st.sampled_from(
    ("inf", "-inf", "nan", "-1", "0", "1e308", "1e-308", "99999999999999999999", '"x"', "[]", "{}")
)


@FAST
@given(line=st.integers(0, 200), value=HOSTILE_TOML)
def test_hostile_vehicle_values(corpus, line, value):
    lines = vehicle_text().splitlines()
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
    bad.write_bytes(_damage(vehicle_text().encode(), *damage))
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
