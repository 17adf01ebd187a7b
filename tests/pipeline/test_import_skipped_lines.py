"""``tracksense import`` of a CAN log with lines python-can reads no frame from: frame
records it passes over are one warning line on stderr naming the file and how many lines
were left out (and the count in the recording's metadata); event records (bus statistics,
chip status) are counted in the metadata without a warning, as they hold no frame; a log of
nothing but events is refused in one line. Logs written by python-can's writers (the extra
lines by their ``log_event``), the IMU as a bag written by rosbags, the source a simulated
run."""

from __future__ import annotations

import sys
from pathlib import Path

import can
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.recording.reader import read_raw_can, read_recording
from tracksense.pipeline.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import bag_from_recording

EVENTS = {
    ".asc": "CAN 1 Status:chip status error active",  # CANoe: no ASC frame python-can reads
    ".trc": "      7     48990.000 ST 1         - Rx -  4    00 00 00 08",  # PEAK status
}
EVERY = 100  # an extra line after every 100th frame


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tracksense.pipeline.simulate.run import simulate_recording

    out = tmp_path_factory.mktemp("sim") / "sand.mcap"
    return simulate_recording(load_vehicle_config(), "sand", 4.0, out, seed=5)


@pytest.fixture(scope="module")
def imu(sim: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return bag_from_recording(sim, tmp_path_factory.mktemp("imu") / "imu", imu_only=True)


def _log_with_events(sim: Path, out: Path, *, keep_frames: bool = True) -> tuple[Path, int]:
    """The run's raw frames written by python-can's writer for ``out``'s suffix, an event
    line after every EVERY-th frame; (path, events written)."""
    raw = read_raw_can(sim)
    writer = {".asc": can.ASCWriter, ".trc": can.TRCWriter}[out.suffix]
    events = 0
    with writer(str(out)) as w:
        for i, f in enumerate(raw.frames()):
            t = f.t_ns / 1e9
            if keep_frames:
                msg = can.Message(
                    timestamp=t,
                    arbitration_id=f.arbitration_id,
                    is_extended_id=f.is_extended,
                    data=f.data,
                    channel="can0",
                )
                w.on_message_received(msg)
            if i % EVERY == EVERY - 1:
                w.log_event(EVENTS[out.suffix], t)
                events += 1
    return out, events


@pytest.mark.parametrize("suffix", [".asc", ".trc"])
def test_event_records_are_counted_without_a_warning(sim, imu, tmp_path, capsys, suffix) -> None:
    log, events = _log_with_events(sim, tmp_path / f"run{suffix}")
    assert events >= 5
    out = tmp_path / "x.mcap"
    assert main(["import", str(log), "--imu", str(imu), "-o", str(out), "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err
    rec = read_recording(out)
    assert rec.metadata["can_event_lines"] == str(events)
    assert "can_skipped_lines" not in rec.metadata
    assert len(read_raw_can(out)) == len(read_raw_can(sim))  # no frame lost beside them


def test_frame_records_python_can_passes_over_are_one_warning(sim, imu, tmp_path, capsys) -> None:
    """Frame records with whole-second stamps (python-can's pattern wants decimals): left
    out by python-can without a word, said here with their count."""
    log, _ = _log_with_events(sim, tmp_path / "run.asc")
    lines = log.read_text().splitlines(keepends=True)
    frames = [i for i, ln in enumerate(lines) if " Rx " in ln]
    cut = frames[10::200]
    for i in cut:
        stamp = lines[i].split()[0]
        lines[i] = lines[i].replace(stamp, stamp.split(".")[0], 1)
    log.write_text("".join(lines))
    out = tmp_path / "x.mcap"
    assert main(["import", str(log), "--imu", str(imu), "-o", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"tracksense import: warning: {log}: ")
    assert f"{len(cut)} lines python-can reads no CAN frame from skipped" in err
    rec = read_recording(out)
    assert rec.metadata["can_skipped_lines"] == str(len(cut))
    assert len(read_raw_can(out)) == len(read_raw_can(sim)) - len(cut)


def test_a_log_of_only_event_records_is_refused_in_one_line(sim, imu, tmp_path, capsys) -> None:
    log, events = _log_with_events(sim, tmp_path / "empty.trc", keep_frames=False)
    out = tmp_path / "x.mcap"
    assert main(["import", str(log), "--imu", str(imu), "-o", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(log) in err and "holds no CAN data frame" in err
    assert f"{events} event records" in err
    assert not out.exists()
