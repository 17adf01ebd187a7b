"""tracksense import: a simulated recording round-tripped through every source format.

Bags are written by rosbags' own writers, CAN logs by python-can's, from the recording's
own samples and raw frames; the imported recording must give the original's features:
exactly (1e-9) from bags, whose messages carry the same float64 values and ns times; within
a relative 1e-4 from CAN logs, whose formats store times to the microsecond (BLF: ns, read
back through float seconds), which moves the current's peak-rate statistics by ~2e-5.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.recording.reader import read_raw_can, read_recording
from tracksense.pipeline.cli import main
from tracksense.pipeline.extract_recording import extract_recording

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import (
    bag_from_recording,
    can_log_from_recording,
    streams,
    write_can_log,
)

DURATION_S = 20.0  # 3 windows of the default vehicle (10 s, hop 5 s)
CAN_REL_TOL = 1e-4


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tracksense.pipeline.simulate.run import simulate_recording

    out = tmp_path_factory.mktemp("sim") / "sand.mcap"
    return simulate_recording(load_vehicle_config(), "sand", DURATION_S, out, seed=3)


@pytest.fixture(scope="module")
def reference(sim: Path):
    table = extract_recording(sim)
    assert len(table) >= 2 and table["valid"].all()
    return table


def _numeric(table) -> list[str]:
    return [c for c in table.columns if table[c].dtype.kind == "f"]


def _compare(got, ref, rel: float) -> None:
    cols = _numeric(ref)
    assert list(got["t_start"]) == pytest.approx(list(ref["t_start"]), abs=1e-6)
    a, b = got[cols].to_numpy(), ref[cols].to_numpy()
    assert (np.isnan(a) == np.isnan(b)).all()
    np.testing.assert_allclose(a, b, rtol=rel, atol=rel, equal_nan=True)
    assert list(got["label"]) == list(ref["label"])


def _import(*argv: str) -> int:
    return main(["import", *argv, "--quiet"])


@pytest.mark.parametrize("kind", ["mcap", "sqlite3", "ros1"])
def test_bag_round_trip_gives_the_same_features(sim, reference, tmp_path, kind) -> None:
    bag = bag_from_recording(sim, tmp_path / ("bag.bag" if kind == "ros1" else "bag"), kind=kind)
    out = tmp_path / "imported.mcap"
    assert _import(str(bag), "-o", str(out), "--vehicle", "maxxii") == 0
    _compare(extract_recording(out), reference, 1e-9)
    rec = read_recording(out)
    assert rec.metadata["source"] == ("ros1_bag" if kind == "ros1" else "ros2_bag")


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_rounds_of_a_few_messages_give_the_same_recording(
    sim, reference, tmp_path, monkeypatch, kind
) -> None:
    """The import reads and writes in rounds; rounds of 701 messages (a prime: horizons
    fall anywhere in the block grid) give the same features as one round."""
    from tracksense.drivers.recording import bagstream

    monkeypatch.setattr(bagstream, "BATCH", 701)
    bag = bag_from_recording(sim, tmp_path / ("bag.bag" if kind == "ros1" else "bag"), kind=kind)
    out = tmp_path / "rounds.mcap"
    assert _import(str(bag), "-o", str(out)) == 0
    _compare(extract_recording(out), reference, 1e-9)
    rec, orig = read_recording(out), read_recording(sim)
    assert len(rec.imu) == len(orig.imu) and len(rec.motors) == len(orig.motors)
    log = can_log_from_recording(sim, tmp_path / "run.blf")
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "can_rounds.mcap"
    assert _import(str(log), "--imu", str(imu), "-o", str(out), "--label", "sand") == 0
    _compare(extract_recording(out), reference, CAN_REL_TOL)
    assert len(read_raw_can(out)) == len(read_raw_can(sim))


def test_single_storage_files_import_too(sim, reference, tmp_path) -> None:
    folder = bag_from_recording(sim, tmp_path / "bag", kind="sqlite3")
    (db3,) = folder.glob("*.db3")
    out = tmp_path / "from_db3.mcap"
    assert _import(str(db3), "-o", str(out)) == 0
    _compare(extract_recording(out), reference, 1e-9)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc"])
def test_can_log_with_imu_bag_round_trip(sim, reference, tmp_path, suffix) -> None:
    log = can_log_from_recording(sim, tmp_path / f"run{suffix}")
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "imported.mcap"
    assert _import(str(log), "--imu", str(imu), "-o", str(out), "--label", "sand") == 0
    _compare(extract_recording(out), reference, CAN_REL_TOL)
    # the raw frames are kept as the recorder keeps them: same ids and bytes
    raw, orig = read_raw_can(out), read_raw_can(sim)
    assert np.array_equal(raw.arbitration_id, orig.arbitration_id)
    assert np.array_equal(raw.data, orig.data)
    assert read_recording(out).metadata["dbc_name"] == "tracksense_dual_dc.dbc"


def test_can_log_with_imu_csv_and_offset(sim, reference, tmp_path) -> None:
    imu, _, _ = streams(sim)
    # an IMU logger whose CSV counts seconds from its own start, 1.7e9 s (exact) before ours
    offset_s = 1_700_000_000.0
    csv = tmp_path / "imu.csv"
    table = imu[["ax", "ay", "az", "gx", "gy", "gz"]].copy()
    table.insert(0, "time", (imu["t_ns"] - round(offset_s * 1e9)).to_numpy() / 1e9)
    table.rename(columns={"gx": "wx", "gy": "wy", "gz": "wz"}).to_csv(csv, index=False)
    log = can_log_from_recording(sim, tmp_path / "run.blf")
    out = tmp_path / "imported.mcap"
    # without the offset the clocks do not overlap: refused, nothing written
    assert _import(str(log), "--imu", str(csv), "-o", str(out), "--label", "sand") == 1
    assert not out.exists()
    assert (
        _import(
            str(log),
            "--imu",
            str(csv),
            "--imu-offset",
            str(offset_s),
            "-o",
            str(out),
            "--label",
            "sand",
        )
        == 0
    )
    # the CSV has no orientation: the original's quaternion is not a feature input
    _compare(extract_recording(out), reference, CAN_REL_TOL)


def test_summary_names_the_vehicle_and_says_when_it_is_the_default(sim, tmp_path, capsys):
    bag = bag_from_recording(sim, tmp_path / "run.bag", kind="ros1")
    assert main(["import", str(bag), "-o", str(tmp_path / "a.mcap")]) == 0
    out = capsys.readouterr().out.strip()
    default = load_vehicle_config().vehicle.name
    assert f"vehicle {default} (the default; --vehicle to choose)" in out
    argv = ["import", str(bag), "-o", str(tmp_path / "b.mcap"), "--vehicle", "maxxii"]
    assert main(argv) == 0
    out = capsys.readouterr().out.strip()
    assert f"vehicle {default}," in out and "the default" not in out


def test_imu_csv_with_epoch_seconds_keeps_the_nanoseconds(sim, tmp_path) -> None:
    # a logger writing Unix times with 9 decimals: float64 holds them to ~0.24 us only
    imu, _, _ = streams(sim)
    ns = imu["t_ns"].to_numpy()
    assert ns[0] > 10**18
    csv = tmp_path / "imu.csv"
    table = imu[["gx", "gy", "gz", "ax", "ay", "az"]].rename(
        columns={"gx": "wx", "gy": "wy", "gz": "wz"}
    )
    table.insert(0, "time", [f"{t // 10**9}.{t % 10**9:09d}" for t in ns.tolist()])
    table.to_csv(csv, index=False, float_format="%.17g")
    log = can_log_from_recording(sim, tmp_path / "run.blf")
    out, via_bag = tmp_path / "csv.mcap", tmp_path / "bag.mcap"
    assert _import(str(log), "--imu", str(csv), "-o", str(out)) == 0
    np.testing.assert_array_equal(streams(out)[0]["t_ns"].to_numpy(), ns)
    bag = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    assert _import(str(log), "--imu", str(bag), "-o", str(via_bag)) == 0
    got, ref = extract_recording(out), extract_recording(via_bag)
    cols = [c for c in _numeric(ref) if c.startswith(("imu_", "acc_", "gyro_"))]
    assert cols
    np.testing.assert_allclose(got[cols].to_numpy(), ref[cols].to_numpy(), rtol=1e-9)
    # the same from times counted from the IMU's first sample and that sample's epoch time
    # as --imu-offset (9 decimals, also beyond float64)
    rel = table.assign(time=[f"{(t - ns[0]) / 1e9:.9f}" for t in ns.tolist()])
    rel.to_csv(csv, index=False, float_format="%.17g")
    offset = f"{ns[0] // 10**9}.{ns[0] % 10**9:09d}"
    shifted = tmp_path / "rel.mcap"
    assert _import(str(log), "--imu", str(csv), "--imu-offset", offset, "-o", str(shifted)) == 0
    np.testing.assert_array_equal(streams(shifted)[0]["t_ns"].to_numpy(), ns)


def _log_between(sim: Path, tmp_path: Path, start_s: float, end_s: float) -> Path:
    """A candump log of the run's frames from ``start_s`` to ``end_s`` s (cut at ends of
    line: no partial record), as a logger started late or stopped early writes it."""
    whole = can_log_from_recording(sim, tmp_path / "whole.log")
    lines = whole.read_text().splitlines(keepends=True)
    t0 = float(lines[0].split()[0].strip("()"))
    kept = [ln for ln in lines if start_s <= float(ln.split()[0].strip("()")) - t0 < end_s]
    short = tmp_path / "short.log"
    short.write_text("".join(kept))
    return short


@pytest.mark.parametrize(("start_s", "end_s", "cut_s"), [(0.0, 7.0, 13.0), (15.0, 99.0, 15.0)])
def test_can_log_much_shorter_than_its_imu_imports_the_overlap(
    sim, tmp_path, capsys, start_s, end_s, cut_s
) -> None:
    # a log cut short after 7 of the 20 s, or started 15 s late: the overlap is imported,
    # the IMU without motor data left out, and a warning names both spans
    short = _log_between(sim, tmp_path, start_s, end_s)
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "x.mcap"
    assert _import(str(short), "--imu", str(imu), "-o", str(out)) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"tracksense import: warning: {short}: ")
    span = DURATION_S - cut_s
    assert f"the CAN log spans {span:.1f} s" in err and f"its IMU {DURATION_S:.1f} s" in err
    assert f"{cut_s:.1f} s of IMU without motor data left out" in err
    got_imu, got_motors, _ = streams(out)
    t, m = got_imu["t_ns"].to_numpy(), got_motors["t_ns"].to_numpy()
    ref = streams(sim)[0]["t_ns"].to_numpy()
    # the side the log misses is cut at its motor span; the other (ms apart) is kept whole
    kept = ref >= m[0] if start_s > 0 else ref <= m[-1]
    np.testing.assert_array_equal(t, ref[kept])


def test_can_log_as_long_as_its_imu_gives_no_warning(sim, tmp_path, capsys) -> None:
    log = can_log_from_recording(sim, tmp_path / "run.log")
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    assert _import(str(log), "--imu", str(imu), "-o", str(tmp_path / "x.mcap")) == 0
    assert "warning" not in capsys.readouterr().err
    np.testing.assert_array_equal(
        streams(tmp_path / "x.mcap")[0]["t_ns"].to_numpy(), streams(sim)[0]["t_ns"].to_numpy()
    )


def test_offset_message_names_the_option(sim, tmp_path, capsys) -> None:
    imu, _, _ = streams(sim)
    csv = tmp_path / "imu.csv"
    table = imu[["ax", "ay", "az", "gx", "gy", "gz"]].rename(
        columns={"gx": "wx", "gy": "wy", "gz": "wz"}
    )
    table.insert(0, "time", np.arange(len(imu)) * 0.0025)
    table.to_csv(csv, index=False)
    log = can_log_from_recording(sim, tmp_path / "run.log")
    assert _import(str(log), "--imu", str(csv), "-o", str(tmp_path / "x.mcap")) == 1
    err = capsys.readouterr().err.strip()
    assert "--imu-offset" in err and "\n" not in err


def test_segments_become_label_messages(sim, tmp_path) -> None:
    pytest.importorskip("tracksense.drivers.recording.segments")
    bag = bag_from_recording(sim, tmp_path / "bag", kind="mcap")
    seg = tmp_path / "segments.csv"
    seg.write_text("t_start,t_end,label\n0,8,gravel\n8,19,mud\n")
    out = tmp_path / "seg.mcap"
    assert _import(str(bag), "-o", str(out), "--segments", str(seg)) == 0
    labels = read_recording(out).labels
    named = labels[labels["label"] != ""]
    assert named["label"].tolist() == ["gravel", "mud"]
    np.testing.assert_allclose(named["t"].to_numpy(), [0.0, 8.0], atol=1e-9)


def test_segments_to_the_end_of_the_data_pass_import_as_they_pass_label(sim, tmp_path) -> None:
    # import and label take the end of the data alike: last sample plus one sample period
    from tracksense.drivers.recording.segments import recording_span

    end = recording_span(sim).duration_s
    seg = tmp_path / "segments.csv"
    seg.write_text(f"t_start,t_end,label\n0,{end!r},gravel\n")
    bag = bag_from_recording(sim, tmp_path / "bag", kind="mcap")
    out = tmp_path / "seg.mcap"
    assert _import(str(bag), "-o", str(out), "--segments", str(seg)) == 0
    assert main(["label", str(sim), "--segments", str(seg), "-o", str(tmp_path / "l.mcap")]) == 0
    seg.write_text(f"t_start,t_end,label\n0,{end + 0.5!r},gravel\n")
    assert _import(str(bag), "-o", str(tmp_path / "late.mcap"), "--segments", str(seg)) == 1


def test_csv_data_set_through_import(tmp_path) -> None:
    src = tmp_path / "src" / "SAND"
    src.mkdir(parents=True)
    t = np.arange(0, 5, 0.01)
    imu = np.column_stack([t] + [np.sin(t + k) for k in range(6)])
    np.savetxt(src / "imu_01.csv", imu, delimiter=",", header="time,wx,wy,wz,ax,ay,az", comments="")
    tm = np.arange(0, 5, 1 / 6.5)
    mot = np.column_stack([tm, tm * 0 + 2, tm * 0 + 3, tm * 0 + 0.5, tm * 0 + 0.4])
    np.savetxt(
        src / "pro_01.csv", mot, delimiter=",", header="time,curL,curR,velL,velR", comments=""
    )
    out = tmp_path / "out"
    assert (
        main(["import", str(tmp_path / "src"), "--format", "csv", "-o", str(out), "--quiet"]) == 0
    )
    rec = read_recording(out / "sand_01.mcap")
    assert len(rec.imu) == len(t) and rec.label == "sand"


@pytest.mark.parametrize(
    ("content", "name", "what"),
    [
        (b"garbage bytes, not any format", "junk.bin", "not a format tracksense imports"),
        (b"#ROSBAG V2.0\n\x00\x01\x02", "broken.bag", "not a readable ROS 1 bag"),
        (b"\x01\x02garbage", "broken.blf", "not a readable Vector BLF log"),
        (b"date nonsense\nnot asc at all\n", "broken.asc", "holds no CAN data frame"),
    ],
)
def test_unsupported_or_damaged_source_is_one_line(tmp_path, capsys, content, name, what) -> None:
    src = tmp_path / name
    src.write_bytes(content)
    imu = tmp_path / "imu.csv"
    imu.write_text("time,wx,wy,wz,ax,ay,az\n0,0,0,0,0,0,9.8\n")
    extra = [] if name.endswith(".bag") else ["--imu", str(imu)]  # a CAN log needs its IMU
    assert _import(str(src), *extra, "-o", str(tmp_path / "o.mcap")) == 1
    err = capsys.readouterr().err.strip()
    assert what in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "o.mcap").exists()


def test_extract_and_inspect_name_a_db3_and_the_command(sim, tmp_path, capsys) -> None:
    folder = bag_from_recording(sim, tmp_path / "bag", kind="sqlite3")
    (db3,) = folder.glob("*.db3")
    for argv in (
        ["inspect", str(db3)],
        ["extract", str(db3), "-o", str(tmp_path / "f.parquet"), "--quiet"],
    ):
        assert main(argv) == 1
        err = capsys.readouterr().err.strip()
        assert "this is a ROS 2 sqlite3 bag; run `tracksense import" in err
        assert "\n" not in err


def test_imu_csv_in_ms_declared_seconds_is_refused_as_import_csv_refuses_it(
    sim, tmp_path, capsys
) -> None:
    """The --imu CSV of a CAN-log import gets the unit checks of ``import --format csv``:
    times in ms under a layout in s (a 1000x slow IMU) refused in one line, nothing written."""
    imu, _, _ = streams(sim)
    csv = tmp_path / "imu.csv"
    table = imu[["gx", "gy", "gz", "ax", "ay", "az"]].rename(
        columns={"gx": "wx", "gy": "wy", "gz": "wz"}
    )
    table.insert(0, "time", (imu["t_ns"] - imu["t_ns"].iloc[0]).to_numpy() / 1e6)  # ms
    table.to_csv(csv, index=False)
    log = can_log_from_recording(sim, tmp_path / "run.blf")
    out = tmp_path / "x.mcap"
    capsys.readouterr()
    assert _import(str(log), "--imu", str(csv), "-o", str(out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(csv) in err[0] and "times in ms" in err[0], err
    assert not out.exists()


def _imu_csv_between(sim: Path, path: Path, start_s: float, end_s: float) -> np.ndarray:
    """An IMU CSV (epoch seconds, 9 decimals) of the run's samples from ``start_s`` to
    ``end_s`` s, as an IMU logger started late or stopped early writes it; its times [ns]."""
    imu, _, _ = streams(sim)
    ns = imu["t_ns"].to_numpy()
    keep = (ns - ns[0] >= start_s * 1e9) & (ns - ns[0] < end_s * 1e9)
    table = imu[["gx", "gy", "gz", "ax", "ay", "az"]].rename(
        columns={"gx": "wx", "gy": "wy", "gz": "wz"}
    )[keep]
    table.insert(0, "time", [f"{t // 10**9}.{t % 10**9:09d}" for t in ns[keep].tolist()])
    table.to_csv(path, index=False, float_format="%.17g")
    return ns[keep]


@pytest.mark.parametrize(("start_s", "end_s", "cut_s"), [(0.0, 8.0, 12.0), (12.0, 99.0, 12.0)])
def test_imu_much_shorter_than_its_can_log_imports_the_overlap_of_both(
    sim, tmp_path, capsys, start_s, end_s, cut_s
) -> None:
    # the IMU logger stopped after 8 s or started 12 s late: the motor data without IMU
    # (no window can use it) is left out too, frames and samples, and the warning says so
    imu_ns = _imu_csv_between(sim, tmp_path / "imu.csv", start_s, end_s)
    log = can_log_from_recording(sim, tmp_path / "run.log")
    out = tmp_path / "x.mcap"
    assert _import(str(log), "--imu", str(tmp_path / "imu.csv"), "-o", str(out)) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"tracksense import: warning: {log}: ")
    assert "IMU without motor data" not in err
    motor_cut = float(err.split(" s of motor data without IMU left out")[0].split()[-1])
    assert motor_cut == pytest.approx(cut_s, abs=0.1)
    got_imu, got_motors, _ = streams(out)
    np.testing.assert_array_equal(got_imu["t_ns"].to_numpy(), imu_ns)
    ref = streams(sim)[1]["t_ns"].to_numpy()
    # the missing side cut at the IMU's span; the other (ms apart) kept whole
    kept = ref >= imu_ns[0] if start_s > 0 else ref <= imu_ns[-1]
    m = got_motors["t_ns"].to_numpy()
    assert len(m) == kept.sum() and abs(m - ref[kept]).max() < 1000  # candump: us times
    raw = read_raw_can(out).t_ns
    if start_s > 0:
        assert raw[0] >= imu_ns[0] and raw[0] - imu_ns[0] < 0.1e9
    else:
        assert raw[-1] <= imu_ns[-1] and imu_ns[-1] - raw[-1] < 0.1e9
    assert f"their overlap ({min(imu_ns[0], m[0]) / 1e9:.3f}-" in err


def test_label_drops_the_bags_own_labels(sim, tmp_path, capsys) -> None:
    # --label labels the whole run: the bag's label messages ('sand' at 0) are left out
    bag = bag_from_recording(sim, tmp_path / "bag", kind="mcap")
    assert [lab for _, lab in streams(sim)[2] if lab] == ["sand"]
    out = tmp_path / "lab.mcap"
    assert _import(str(bag), "-o", str(out), "--label", "gravel") == 0
    labels = read_recording(out).labels
    assert labels["label"].tolist() == ["gravel"]
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--label gravel labels the run" in err
    assert "1 label messages ('sand') left out" in err


def test_output_that_is_not_mcap_is_refused_before_the_work(sim, tmp_path, capsys) -> None:
    bag = bag_from_recording(sim, tmp_path / "run.bag", kind="ros1")
    out = tmp_path / "out.txt"
    assert _import(str(bag), "-o", str(out)) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"-o {out}: the output must end in .mcap" in err
    assert not out.exists() and not list(tmp_path.glob("out.txt*"))


def test_can_log_of_two_buses_imports_can_channels_frames(sim, reference, tmp_path, capsys):
    import can

    from tracksense.drivers.recording.canlog import read_can_frames

    raw = read_raw_can(sim)
    other = [  # a second bus: the same ids, other bytes, 0.1 ms later
        can.Message(timestamp=t / 1e9 + 1e-4, arbitration_id=int(a), data=bytes(8), channel="can1")
        for t, a in zip(raw.t_ns.tolist(), raw.arbitration_id.tolist(), strict=True)
    ]
    log = write_can_log(tmp_path / "two.log", raw, other)  # the motors on can0
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    assert len(read_can_frames(log).frames) == 2 * len(raw)
    # the default vehicle's can.channel 'tracksense0' is neither: refused, nothing written
    out = tmp_path / "x.mcap"
    assert _import(str(log), "--imu", str(imu), "-o", str(out)) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "2 channels (can0, can1)" in err and not out.exists()
    toml = tmp_path / "can0.toml"
    text = load_vehicle_config().toml_text.replace('channel = "tracksense0"', 'channel = "can0"')
    assert 'channel = "can0"' in text
    toml.write_text(text)
    assert _import(str(log), "--imu", str(imu), "-o", str(out), "--vehicle", str(toml)) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"read the {len(raw)} frames of can.channel 'can0' only" in err
    assert f"left out: frames {len(raw)} of can1" in err
    assert len(read_raw_can(out)) == len(raw)
    got = extract_recording(out)
    cols = [c for c in _numeric(reference) if c.startswith("current")]
    assert cols
    np.testing.assert_allclose(got[cols].to_numpy(), reference[cols].to_numpy(), rtol=1e-4)


def test_undecodable_motor_frames_are_said_at_import(sim, tmp_path, capsys) -> None:
    from tracksense.drivers.samples import CanFrameBlock

    raw = read_raw_can(sim)
    first = raw.arbitration_id == raw.arbitration_id[0]
    few = first & (np.cumsum(first) <= 7)  # 7 frames of one motor message cut to 2 bytes
    short = CanFrameBlock(
        raw.t_ns, raw.arbitration_id, raw.is_extended,
        np.where(few, 2, raw.dlc).astype(np.uint8), raw.data,
    )  # fmt: skip
    log = write_can_log(tmp_path / "short.log", short)
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "x.mcap"
    assert _import(str(log), "--imu", str(imu), "-o", str(out)) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "7 frames of the DBC's motor messages undecodable" in err
    assert read_recording(out).metadata["can_decode_errors"] == "7"
    # a whole message undecodable: refused, naming it
    cut = CanFrameBlock(
        raw.t_ns, raw.arbitration_id, raw.is_extended,
        np.where(first, 2, raw.dlc).astype(np.uint8), raw.data,
    )  # fmt: skip
    log = write_can_log(tmp_path / "cut.log", cut)
    assert _import(str(log), "--imu", str(imu), "-o", str(tmp_path / "y.mcap")) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"has {int(first.sum())} frames, all undecodable" in err


def test_track_speeds_far_over_the_no_load_speed_are_said(sim, tmp_path, capsys) -> None:
    # the same frames against a vehicle file whose motor constants give a 20x lower
    # no-load speed: the decoded speeds are implausible for it, said in one warning
    text = load_vehicle_config().toml_text
    old = "torque_constant_nm_per_a = 0.0273"
    assert old in text
    toml = tmp_path / "slow.toml"
    toml.write_text(text.replace(old, "torque_constant_nm_per_a = 0.6"))
    log = can_log_from_recording(sim, tmp_path / "run.log")
    imu = bag_from_recording(sim, tmp_path / "imu", kind="mcap", imu_only=True)
    out = tmp_path / "x.mcap"
    assert _import(str(log), "--imu", str(imu), "-o", str(out), "--vehicle", str(toml)) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "track speed" in err and "over 3x the no-load speed" in err
    assert read_recording(out).metadata["can_speed_implausible"] == "left"
