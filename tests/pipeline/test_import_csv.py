"""CSV folders -> labelled MCAP recordings (pipeline.import_csv)."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader

from tracksense.config import load_vehicle_config
from tracksense.errors import ConfigError, TracksenseError
from tracksense.pipeline.cli import main
from tracksense.pipeline.import_csv import (
    ImportReport,
    add_import_csv_parser,
    import_csv,
    load_layout,
    parse_layout,
)

BOREALTC = Path(__file__).resolve().parents[2].parent / "shared" / "datasets" / "borealtc"
IMU_HZ, MOTOR_HZ, DURATION_S = 100.0, 6.5, 3.0
IMU_COLS = ["wx", "wy", "wz", "ax", "ay", "az"]
MOTOR_COLS = ["curL", "curR", "velL", "velR"]
Imported = tuple[ImportReport, dict[str, object]]  # (report, csv_set)


def _imu_frame(seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    n = int(DURATION_S * IMU_HZ)
    frame = pd.DataFrame(rng.normal(size=(n, 6)), columns=IMU_COLS)
    frame.insert(0, "time", np.arange(n) / IMU_HZ)
    return frame


def _motor_frame(seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed + 1000)
    n = int(DURATION_S * MOTOR_HZ)
    frame = pd.DataFrame(
        {
            "time": np.arange(n) / MOTOR_HZ,
            "curL": rng.uniform(0, 10, n),
            "curR": rng.uniform(0, 10, n),
            "velL": rng.uniform(-0.5, 0.8, n),
            "velR": rng.uniform(-0.5, 0.8, n),
        }
    )
    return frame


def _write(folder: Path, name: str, frame: pd.DataFrame) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    frame.to_csv(folder / name, index=False)


@pytest.fixture
def csv_set(tmp_path: Path) -> dict[str, object]:
    """Two classes, six runs: two clean-ish, four each broken in one way."""
    src = tmp_path / "src"
    gravel, mud = src / "GRAVEL", src / "Mud"
    frames: dict[str, tuple[pd.DataFrame, pd.DataFrame]] = {}
    # gravel/00: clean
    frames["gravel_00"] = (_imu_frame(0), _motor_frame(0))
    # gravel/01: one IMU row with a NaN value, two motor rows swapped (one step backwards)
    imu, mot = _imu_frame(1), _motor_frame(1)
    imu.loc[37, "ay"] = np.nan
    mot.iloc[[5, 6]] = mot.iloc[[6, 5]].to_numpy()
    frames["gravel_01"] = (imu, mot)
    # mud/04: one IMU row without a time
    imu = _imu_frame(4)
    imu.loc[120, "time"] = np.nan
    frames["mud_04"] = (imu, _motor_frame(4))
    for key, (imu, mot) in frames.items():
        folder = gravel if key.startswith("gravel") else mud
        run = key.split("_")[1]
        _write(folder, f"imu_{run}.csv", imu)
        _write(folder, f"pro_{run}.csv", mot)
    # gravel/02: motor file missing
    _write(gravel, "imu_02.csv", _imu_frame(2))
    # mud/00: empty IMU file
    (mud / "imu_00.csv").write_bytes(b"")
    _write(mud, "pro_00.csv", _motor_frame(5))
    # mud/03: IMU time runs backwards throughout
    imu = _imu_frame(3)
    imu["time"] = imu["time"].to_numpy()[::-1]
    _write(mud, "imu_03.csv", imu)
    _write(mud, "pro_03.csv", _motor_frame(3))
    return {"src": src, "frames": frames, "out": tmp_path / "out"}


@pytest.fixture
def imported(csv_set: dict[str, object]) -> Imported:
    report = import_csv(csv_set["src"], out_dir=csv_set["out"], progress=False)
    return report, csv_set


def test_runs_imported_and_skipped_with_reasons(imported: Imported) -> None:
    report, csv_set = imported
    assert sorted(r.output.name for r in report.imported) == [
        "gravel_00.mcap",
        "gravel_01.mcap",
        "mud_04.mcap",
    ]
    reasons = {f"{r.label}_{r.run}": r.skipped_reason for r in report.skipped}
    assert set(reasons) == {"gravel_02", "mud_00", "mud_03"}
    assert "pro_02.csv missing" in reasons["gravel_02"]
    assert "imu_00.csv: empty file" in reasons["mud_00"]
    assert "backwards" in reasons["mud_03"]
    assert sorted(p.name for p in Path(csv_set["out"]).iterdir()) == [
        "gravel_00.mcap",
        "gravel_01.mcap",
        "mud_04.mcap",
    ]
    assert "3 of 6 runs imported" in report.summary()


def test_issues_counted_per_run(imported: Imported) -> None:
    report, _ = imported
    runs = {f"{r.label}_{r.run}": r for r in report.runs}
    assert runs["gravel_00"].issues == []
    assert runs["gravel_01"].counts == {"imu_nan_rows": 1, "motors_unsorted": 1}
    assert runs["mud_04"].counts == {"imu_dropped_rows": 1}
    assert report.total("imu_nan_rows") == 1
    assert any("sorted" in msg for msg in runs["gravel_01"].issues)


def test_mcap_plain_reader_sees_streams_and_metadata(imported: Imported) -> None:
    report, _ = imported
    path = next(r.output for r in report.imported if r.run == "00")
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic for ch in summary.channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {"/imu", "/motors", "/terrain/label"} <= topics
    counts = {
        summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()
    }
    # blocks of 0.1 s: 3 s of IMU data -> 30 blocks; motors at 6.5 Hz -> one sample per block
    assert counts["/imu"] == int(DURATION_S / 0.1)
    assert counts["/motors"] == int(DURATION_S * MOTOR_HZ)
    record = meta["tracksense"]
    assert record["label"] == "gravel"
    assert record["source_files"] == "GRAVEL/imu_00.csv,GRAVEL/pro_00.csv"
    assert record["vehicle"] == load_vehicle_config("husky").name


def _data_end(*frames: pd.DataFrame) -> float:
    """A recording's end (QA 14): the latest last sample plus one mean period of its stream."""
    t = [f["time"].to_numpy(dtype=float) for f in frames]
    return max(x[-1] + (x[-1] - x[0]) / (len(x) - 1) for x in t)


def test_read_recording_round_trip(imported: Imported) -> None:
    reader = pytest.importorskip("tracksense.drivers.recording.reader")
    report, csv_set = imported
    radius = load_vehicle_config("husky").drivetrain.sprocket_radius_m
    for run in report.imported:
        rec = reader.read_recording(run.output)
        imu_csv, mot_csv = csv_set["frames"][f"{run.label}_{run.run}"]
        imu_csv = imu_csv.dropna(subset=["time"])
        mot_csv = mot_csv.sort_values("time", kind="stable")
        assert rec.label == run.label
        assert rec.start_ns == 0  # epoch 0: t = 0 in the CSV is 0 ns
        np.testing.assert_allclose(rec.imu["t"], imu_csv["time"], atol=1e-9)
        want = imu_csv[["ax", "ay", "az", "wx", "wy", "wz"]].to_numpy()
        got = rec.imu[["ax", "ay", "az", "gx", "gy", "gz"]].to_numpy()
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))  # NaN kept, not filled
        np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)])
        np.testing.assert_allclose(rec.motors["t"], mot_csv["time"], atol=1e-9)
        np.testing.assert_allclose(rec.motors["current_left"], mot_csv["curL"])
        np.testing.assert_allclose(rec.motors["speed_right"], mot_csv["velR"])
        if "sprocket_speed_left" in rec.motors:
            np.testing.assert_allclose(rec.motors["sprocket_speed_left"], mot_csv["velL"] / radius)
        assert rec.duration_s == pytest.approx(_data_end(imu_csv, mot_csv), abs=1e-9)
        assert run.duration_s == pytest.approx(rec.duration_s, abs=1e-9)  # one definition


OTHER_LAYOUT = """
name = "other"
delimiter = ";"
label_case = "keep"
[imu]
file = "{run}-inertial.csv"
time_column = "stamp_ms"
time_unit = "ms"
[imu.columns]
acc_x = { role = "ax", unit = "g" }
acc_y = { role = "ay", unit = "g" }
acc_z = { role = "az", unit = "g", scale = -1.0 }
rot_x = { role = "gx", unit = "deg/s" }
rot_y = { role = "gy", unit = "deg/s" }
rot_z = { role = "gz", unit = "deg/s" }
[motors]
file = "{run}-drive.csv"
time_column = "stamp_ms"
time_unit = "ms"
[motors.columns]
iL = { role = "current_left", unit = "mA" }
iR = { role = "current_right", unit = "mA" }
wL = { role = "speed_left", unit = "rpm" }
wR = { role = "speed_right", unit = "rpm" }
"""


def test_another_layout_is_a_description(tmp_path: Path) -> None:
    layout_path = tmp_path / "other.toml"
    layout_path.write_text(OTHER_LAYOUT)
    folder = tmp_path / "src" / "Grass"
    folder.mkdir(parents=True)
    t_ms = np.arange(0, 1000, 10)
    imu = pd.DataFrame(
        {"stamp_ms": t_ms}
        | {
            c: np.full(len(t_ms), 0.5)
            for c in ["acc_x", "acc_y", "acc_z", "rot_x", "rot_y", "rot_z"]
        }
    )
    mot = pd.DataFrame({"stamp_ms": t_ms[::10], "iL": 1500.0, "iR": 500.0, "wL": 60.0, "wR": 30.0})
    imu.to_csv(folder / "a1-inertial.csv", sep=";", index=False)
    mot.to_csv(folder / "a1-drive.csv", sep=";", index=False)
    report = import_csv(
        tmp_path / "src", layout=layout_path, out_dir=tmp_path / "out", progress=False
    )
    assert [r.output.name for r in report.imported] == ["Grass_a1.mcap"]
    reader = pytest.importorskip("tracksense.drivers.recording.reader")
    rec = reader.read_recording(report.imported[0].output)
    radius = load_vehicle_config("husky").drivetrain.sprocket_radius_m
    np.testing.assert_allclose(rec.imu["t"], t_ms / 1e3)
    np.testing.assert_allclose(rec.imu["ax"], 0.5 * 9.80665)
    np.testing.assert_allclose(rec.imu["az"], -0.5 * 9.80665)
    np.testing.assert_allclose(rec.imu["gz"], np.deg2rad(0.5))
    np.testing.assert_allclose(rec.motors["current_left"], 1.5)
    np.testing.assert_allclose(rec.motors["speed_left"], 2 * np.pi * radius)  # 60 rpm
    np.testing.assert_allclose(rec.motors["speed_right"], np.pi * radius)
    assert rec.label == "Grass"


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("\ndelimiter", "\ncolour = 'red'\ndelimiter"), "unknown key 'colour'"),
        (('role = "gz"', 'role = "gq"'), "imu.columns.rot_z.role = 'gq': unknown role"),
        (('unit = "rpm" }\nwR', 'unit = "furlong" }\nwR'), "motors.columns.wL.unit"),
        (('iR = { role = "current_right", unit = "mA" }\n', ""), "current_right"),
        (('file = "{run}-drive.csv"', 'file = "drive.csv"'), "must contain {run}"),
    ],
)
def test_bad_layout_is_one_line_config_error(edit: tuple[str, str], needle: str) -> None:
    text = OTHER_LAYOUT.replace(*edit)
    assert text != OTHER_LAYOUT
    with pytest.raises(ConfigError) as info:
        parse_layout(text, "other.toml")
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_bundled_layout_and_unknown_layout() -> None:
    layout = load_layout("borealtc")
    assert layout.imu.role_columns()["gx"] == "wx"
    assert layout.motors.role_columns()["speed_left"] == "velL"
    with pytest.raises(ConfigError, match=r"no CSV layout 'nope'.*borealtc"):
        load_layout("nope")


def test_cli(csv_set: dict[str, object], capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="tracksense")
    add_import_csv_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "import-csv",
            str(csv_set["src"]),
            "--layout",
            "borealtc",
            "--vehicle",
            "husky",
            "-o",
            str(csv_set["out"]),
            "--quiet",
        ]
    )
    # some runs skipped: the report on stdout, one error line (exit 1) naming the first
    with pytest.raises(TracksenseError, match=r"3 of 6 runs skipped, first \w+/\d+: "):
        args.func(args)
    out = capsys.readouterr().out
    assert "3 of 6 runs imported" in out and "skipped mud/00" in out


def test_a_second_import_into_the_same_folder_needs_overwrite(
    csv_set: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Re-importing would give the runs new run ids under the names already extracted:
    refused before any run is written, one line, unless --overwrite."""
    out = tmp_path / "again"
    argv = ["import-csv", str(csv_set["src"]), "--vehicle", "husky", "-o", str(out), "--quiet"]
    assert main(argv) == 1  # 3 of the 6 runs are skipped by design (test_cli)
    first = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    assert len(first) == 3
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already holds 3" in err[0] and "--overwrite" in err[0]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")} == first  # untouched
    assert main([*argv, "--overwrite"]) == 1  # the same skips; the 3 runs written again
    assert sorted(p.name for p in out.glob("*.mcap")) == sorted(first)
    # a .mcap file name for the folder: refused as a usage error, nothing created
    assert main([*argv[:5], str(tmp_path / "rec3.mcap"), "--quiet"]) == 2
    assert not (tmp_path / "rec3.mcap").exists()


def test_missing_source_folder(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a folder"):
        import_csv(tmp_path / "absent", out_dir=tmp_path / "out", progress=False)


def test_class_folder_given_for_the_data_set_is_one_line(
    csv_set: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    gravel = csv_set["src"] / "GRAVEL"
    out = csv_set["out"]
    assert main(["import-csv", str(gravel), "-o", str(out), "--quiet"]) == 1
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "\n" not in err and f"{gravel}: a class folder" in err
    assert f"give the folder of class folders, e.g. {csv_set['src']}" in err
    assert "runs imported" not in captured.out and not out.exists()


def test_folder_without_class_folders_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("nothing here")
    with pytest.raises(ConfigError, match="no class folder: a data set is a folder of class"):
        import_csv(tmp_path, out_dir=tmp_path / "out", progress=False)


@pytest.mark.realdata
@pytest.mark.slow
@pytest.mark.skipif(not BOREALTC.is_dir(), reason=f"real data not present at {BOREALTC}")
def test_borealtc_all_runs(tmp_path: Path) -> None:
    reader = pytest.importorskip("tracksense.drivers.recording.reader")
    started = time.perf_counter()
    report = import_csv(
        BOREALTC, layout="borealtc", vehicle="husky", out_dir=tmp_path, progress=False
    )
    elapsed = time.perf_counter() - started
    assert report.skipped == [], report.summary()
    assert len(report.imported) == 68
    classes = sorted(p.name for p in BOREALTC.iterdir() if p.is_dir())
    assert sorted({r.label for r in report.imported}) == [c.lower() for c in classes]
    for run in report.imported:
        folder = BOREALTC / run.files["imu"].parent.name
        imu = pd.read_csv(folder / f"imu_{run.run}.csv", engine="pyarrow")
        mot = pd.read_csv(folder / f"pro_{run.run}.csv", engine="pyarrow")
        rec = reader.read_recording(run.output)
        assert rec.label == run.label == folder.name.lower()
        assert len(rec.imu) == len(imu) and len(rec.motors) == len(mot)
        start = min(imu["time"].iloc[0], mot["time"].iloc[0])
        assert rec.duration_s == pytest.approx(_data_end(imu, mot) - start, abs=1e-6)
    total_min = sum(r.duration_s for r in report.imported) / 60
    print(f"\nBorealTC: 68 runs, {total_min:.1f} min of data, imported in {elapsed:.1f} s")


def test_malformed_files_are_reported_not_crashing(tmp_path: Path) -> None:
    folder = tmp_path / "src" / "SAND"
    good_imu, good_mot = _imu_frame(7), _motor_frame(7)
    # 00: header only; 01: ragged row; 02: a missing column; 03: non-numeric text in a value
    _write(folder, "imu_00.csv", good_imu.iloc[:0])
    _write(folder, "pro_00.csv", good_mot)
    _write(folder, "imu_01.csv", good_imu)
    (folder / "pro_01.csv").write_text("time,curL,curR,velL,velR\n0,1,2,3,4\n0.1,1,2,3,4,5\n")
    _write(folder, "imu_02.csv", good_imu.drop(columns="wz"))
    _write(folder, "pro_02.csv", good_mot)
    text = good_mot.astype(object)
    text.loc[3, "curL"] = "overload"
    _write(folder, "imu_03.csv", good_imu)
    _write(folder, "pro_03.csv", text)
    report = import_csv(tmp_path / "src", out_dir=tmp_path / "out", progress=False)
    runs = {r.run: r for r in report.runs}
    assert "imu_00.csv: no data rows" in runs["00"].skipped_reason
    assert "pro_01.csv: unreadable CSV" in runs["01"].skipped_reason
    assert "imu_02.csv: missing column(s) wz" in runs["02"].skipped_reason
    assert runs["03"].ok
    assert runs["03"].counts == {"motors_non_numeric": 1, "motors_nan_rows": 1}
    reader = pytest.importorskip("tracksense.drivers.recording.reader")
    motors = reader.read_recording(runs["03"].output).motors
    assert np.isnan(motors["current_left"].iloc[3]) and motors["current_left"].isna().sum() == 1


def test_epoch_times_exact_without_python_strings(tmp_path) -> None:
    """Epoch-second times (past 2**53 ns) keep their ns, parsed from the CSV's text as Arrow
    strings: the table keeps a float64 time column (no column of Python str objects)."""
    from tracksense.drivers.recording import csv_layout as cl

    texts = [
        "1700000000.123456789",
        " 1700000000.1234567891",  # a 10th decimal: rounded, half up
        "1700000000",
        "1700000000.",
        "+1700000000.5",
        "1.7000000001e9",  # an exponent: through float64
        "1700000000.999999999999",  # carries into the seconds
        "1700000001.000000002",
    ]
    want = [
        1_700_000_000_123_456_789,
        1_700_000_000_123_456_789,
        1_700_000_000_000_000_000,
        1_700_000_000_000_000_000,
        1_700_000_000_500_000_000,
        1_700_000_000_100_000_000,
        1_700_000_001_000_000_000,
        1_700_000_001_000_000_002,
    ]
    csv = tmp_path / "imu.csv"
    csv.write_text("time,wx,wy,wz,ax,ay,az\n" + "".join(f"{t},0,0,0,0,0,9.8\n" for t in texts))
    layout = load_layout("borealtc")
    table = cl.read_table(csv, layout.imu, layout.delimiter)
    assert table[layout.imu.time_column].dtype == np.float64
    report = cl.RunReport(label="x", run="x", files={})
    layout = dataclasses.replace(layout, max_unsorted_fraction=1.0)
    t_ns, _ = cl.clean_stream(table, layout.imu, layout, "imu.csv", "imu", report)
    assert sorted(want) == t_ns.tolist()
    # the same digits from a pandas Series of text, and negative plain decimals
    got = cl.exact_time_ns(pd.Series(["-0.25", "-1700000000.000000001", "x"]), 1e9)
    assert got.tolist() == [-250_000_000, -1_700_000_000_000_000_001, 0]
    # milliseconds since 1970 with a fraction of a ms
    assert cl.exact_time_ns(pd.Series(["1700000000123.4567"]), 1e6).tolist() == [
        1_700_000_000_123_456_700
    ]


def test_a_run_of_broken_links_is_named_and_skipped(tmp_path: Path) -> None:
    """A class folder of links into a disk that is not mounted: a run whose two files are
    both broken links is skipped and named (it vanished: '1 of 1 runs imported', exit 0)."""
    folder = tmp_path / "src" / "Grass"
    _write(folder, "imu_00.csv", _imu_frame(0))
    _write(folder, "pro_00.csv", _motor_frame(0))
    for name in ("imu_01.csv", "pro_01.csv"):
        (folder / name).symlink_to(tmp_path / "unmounted" / name)
    report = import_csv(tmp_path / "src", out_dir=tmp_path / "out", progress=False)
    assert [r.run for r in report.imported] == ["00"]
    (skipped,) = report.skipped
    assert skipped.run == "01" and "broken link" in skipped.skipped_reason


def test_an_infinite_reading_is_counted_and_kept_as_nan(tmp_path: Path) -> None:
    """QA: a current logged as `inf` was imported silently (windows then went invalid for
    another reason). It is no measurement: NaN, counted in the run's issues."""
    from tracksense.drivers.recording.reader import read_recording

    src = tmp_path / "src" / "ICE"
    mot = _motor_frame(7)
    mot.loc[5:15, "curL"] = np.inf  # 11 rows
    _write(src, "imu_00.csv", _imu_frame(7))
    _write(src, "pro_00.csv", mot)
    report = import_csv(tmp_path / "src", vehicle="husky", out_dir=tmp_path / "o", progress=False)
    (run,) = report.runs
    assert any("11 infinite value(s) read as NaN" in i for i in run.issues), run.issues
    rec = read_recording(tmp_path / "o" / "ice_00.mcap")
    cur = rec.motors["current_left"].to_numpy()
    assert not np.isinf(cur).any() and np.isnan(cur).sum() == 11


def test_streams_on_no_common_clock_are_skipped_and_a_partial_overlap_trimmed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The CSV files of one run must share a clock, as a CAN log and its IMU must: motor
    times 100 s after the IMU's were imported as a 103 s recording with no valid window.
    A motor file cut short leaves the IMU's time alone out beyond one window, and says so;
    import's --quiet then prints that on stderr and nothing on stdout."""
    from tracksense.config import load_vehicle_config
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.cli import main

    window_s = load_vehicle_config("husky").features.window_s
    src = tmp_path / "src"
    late = _motor_frame(0)
    late["time"] += 100.0
    _write(src / "GRAVEL", "imu_00.csv", _imu_frame(0))
    _write(src / "GRAVEL", "pro_00.csv", late)
    report = import_csv(src, out_dir=tmp_path / "a", vehicle="husky", progress=False)
    (run,) = report.runs
    assert not run.ok and "do not overlap: not the same clock" in run.skipped_reason
    short = _motor_frame(0).iloc[: int(MOTOR_HZ)]  # motors stop after 1 s of 3
    _write(src / "GRAVEL", "pro_00.csv", short)
    out = tmp_path / "b"
    argv = ["import", str(src), "--format", "csv", "--vehicle", "husky", "-o", str(out)]
    assert main([*argv, "--quiet"]) == 0
    std, err = capsys.readouterr()
    assert std == "" and "overlap in part" in err and "of IMU alone left out" in err
    rec = read_recording(out / "gravel_00.mcap")
    assert rec.imu["t"].iloc[-1] <= rec.motors["t"].iloc[-1] + window_s + 1e-6
