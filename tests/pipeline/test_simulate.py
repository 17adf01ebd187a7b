"""The simulated vehicle speaks real protocols, through the real decoders, deterministically."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from tracksense.drivers.recording.reader import read_raw_can, read_raw_serial, read_recording
from tracksense.drivers.xbus import Mid, XbusParser
from tracksense.pipeline.cli import main
from tracksense.pipeline.simulate.run import simulate_recording


@pytest.fixture(scope="module")
def sand(tmp_path_factory, vehicle) -> Path:
    out = tmp_path_factory.mktemp("sim") / "sand.mcap"
    return simulate_recording(vehicle, "sand", 12.0, out, seed=7)


def test_can_frames_decode_with_the_dbc(sand: Path, vehicle):
    db = cantools.database.load_file(str(vehicle.dbc_path()))
    raw = read_raw_can(sand)
    rec = read_recording(sand)
    assert len(raw) == 2 * len(rec.motors)  # one left + one right frame per cycle
    left = [
        f for f in raw.frames() if f.arbitration_id == db.get_message_by_name("MotorLeft").frame_id
    ]
    decoded = np.array([db.decode_message(f.arbitration_id, f.data)["Current_L"] for f in left])
    np.testing.assert_allclose(decoded, rec.motors["current_left"].to_numpy(), atol=0.005)


def test_imu_bytes_are_valid_xbus_frames(sand: Path):
    parser = XbusParser()
    messages = parser.feed(read_raw_serial(sand).data)
    assert parser.checksum_errors == 0 and parser.garbage_bytes == 0
    assert all(m.mid == Mid.MTDATA2 for m in messages)
    assert len(messages) == len(read_recording(sand).imu)


def test_decoded_streams_have_sensor_rates_and_label(sand: Path, vehicle):
    rec = read_recording(sand)
    dt_imu = np.diff(rec.imu["t"].to_numpy())
    dt_mot = np.diff(rec.motors["t"].to_numpy())
    assert np.median(dt_imu) == pytest.approx(1 / vehicle.sensors.imu_rate_hz, rel=1e-3)
    assert np.median(dt_mot) == pytest.approx(1 / vehicle.sensors.motor_rate_hz, rel=0.05)
    assert (dt_imu > 0).all()  # device-time alignment keeps IMU samples strictly ordered
    assert rec.label == "sand" and rec.metadata["source"] == "simulator"
    assert abs(rec.imu["az"].mean() - 9.81) < 0.5  # gravity, z up


def test_same_seed_same_bytes_other_seed_differs(tmp_path: Path, vehicle):
    a = simulate_recording(vehicle, "mud", 4.0, tmp_path / "a.mcap", seed=3)
    b = simulate_recording(vehicle, "mud", 4.0, tmp_path / "b.mcap", seed=3)
    c = simulate_recording(vehicle, "mud", 4.0, tmp_path / "c.mcap", seed=4)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_schedule_writes_terrain_labels(tmp_path: Path, vehicle):
    path = simulate_recording(
        vehicle, [("asphalt", 3.0), ("sand", 3.0)], 6.0, tmp_path / "s.mcap", seed=1
    )
    rec = read_recording(path)
    assert rec.labels["label"].tolist() == ["asphalt", "sand"]
    assert rec.labels["t"].tolist() == pytest.approx([0.0, 3.0], abs=0.02)


def test_simulate_cli_single_and_campaign(tmp_path: Path, capsys):
    assert (
        main(["simulate", "--terrain", "gravel", "--duration", "3", "-o", str(tmp_path / "g.mcap")])
        == 0
    )
    assert (
        main(
            [
                "simulate",
                "--campaign",
                "--runs-per-terrain",
                "1",
                "--duration",
                "2",
                "--out-dir",
                str(tmp_path / "c"),
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "c").glob("*.mcap")) == [
        "asphalt_00.mcap",
        "gravel_00.mcap",
        "mud_00.mcap",
        "sand_00.mcap",
    ]
    assert main(["simulate", "--terrain", "sand"]) == 2  # no -o: a one-line usage error
    assert "needs --terrain NAME and -o FILE" in capsys.readouterr().err


def test_a_campaign_does_not_mix_with_one_already_in_its_folder(tmp_path: Path, capsys):
    out = tmp_path / "c"
    run = ["simulate", "--campaign", "--runs-per-terrain", "1", "--duration", "2"]
    assert main([*run, "--out-dir", str(out)]) == 0
    (out / "mud_00.mcap").rename(out / "mud_07.mcap")  # an older, larger campaign's run
    (out / "sand_0000.mcap").write_bytes(b"a recorder's split: its metadata is not the sim's")
    (out / "notes.mcap").write_bytes(b"not a campaign name: left alone")
    capsys.readouterr()
    assert main([*run, "--out-dir", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert "already holds 4 campaign run(s) (e.g. asphalt_00.mcap)" in err and "\n" not in err
    assert (out / "mud_07.mcap").exists() and not (out / "mud_00.mcap").exists()  # nothing done
    assert main([*run, "--out-dir", str(out), "--overwrite"]) == 0
    names = sorted(p.name for p in out.glob("*.mcap"))
    assert names == [
        "asphalt_00.mcap", "gravel_00.mcap", "mud_00.mcap", "notes.mcap", "sand_00.mcap",
        "sand_0000.mcap",
    ]  # fmt: skip
    # a file of another origin where the campaign writes is never replaced
    (out / "gravel_00.mcap").write_bytes(b"someone's own recording")
    capsys.readouterr()
    assert main([*run, "--out-dir", str(out), "--overwrite"]) == 1
    assert "gravel_00.mcap is not a simulated run" in capsys.readouterr().err
    assert (out / "gravel_00.mcap").read_bytes() == b"someone's own recording"
