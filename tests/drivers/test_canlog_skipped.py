"""Lines of a CAN log python-can reads no frame from are counted, never dropped unsaid:
event records (TRC records of a type python-can does not read, which it logs at INFO; ASC
bus statistics and chip status, which it passes over by design) as events, holding no CAN
frame; an ASC line shaped like a frame record that python-can's pattern does not match
(it passes over it silently) as a skipped line: data left out. Logs written by python-can's
own writers, the extra lines through the writers' ``log_event``."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from tracksense.drivers.recording.canlog import read_can_frames
from tracksense.errors import RecordingError

T0 = 1_700_000_000.0
N = 40
ASC_EVENT = "CAN 1 Status:chip status error active"  # a CANoe status event line
TRC_STATUS = "      7     48990.000 ST 1         - Rx -  4    00 00 00 08"  # PEAK status record


def _log(path: Path, *, frames: int = N, extra_every: int = 0, extras: int = 0) -> Path:
    """``frames`` frames of id 0x100; an extra (non-frame) line after every
    ``extra_every``-th frame, ``extras`` of them, through the writer's ``log_event``."""
    writer = {".asc": can.ASCWriter, ".trc": can.TRCWriter}[path.suffix]
    written = 0
    with writer(str(path)) as w:
        for i in range(frames):
            t = T0 + i * 0.01
            w.on_message_received(can.Message(timestamp=t, arbitration_id=0x100, data=bytes(8)))
            if extra_every and (i + 1) % extra_every == 0 and written < extras:
                w.log_event(ASC_EVENT if path.suffix == ".asc" else TRC_STATUS, t)
                written += 1
        if not frames:
            for _ in range(extras):
                w.log_event(ASC_EVENT if path.suffix == ".asc" else TRC_STATUS, T0)
    return path


def _line_of(path: Path, text: str) -> int:
    return next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if text.strip() in ln)


@pytest.mark.parametrize("suffix", [".asc", ".trc"])
def test_a_clean_log_skips_no_line(tmp_path, suffix) -> None:
    got = read_can_frames(_log(tmp_path / f"clean{suffix}"))
    assert len(got.frames) == N and got.skipped_lines.count == 0


@pytest.mark.parametrize("suffix", [".asc", ".trc"])
def test_event_records_are_counted_as_events_not_as_lost_lines(tmp_path, suffix) -> None:
    path = _log(tmp_path / f"events{suffix}", extra_every=10, extras=3)
    got = read_can_frames(path)
    assert len(got.frames) == N  # every frame still read
    assert got.skipped_lines.events == 3 and got.skipped_lines.count == 0


def test_an_asc_frame_record_python_can_passes_over_is_a_skipped_line(tmp_path) -> None:
    """A frame record with a whole-second time stamp (no decimals: python-can's
    ``ASC_MESSAGE_REGEX`` wants them) is not read by python-can and not said by it."""
    path = _log(tmp_path / "frames.asc")
    lines = path.read_text().splitlines(keepends=True)
    at = next(i for i, ln in enumerate(lines) if " Rx " in ln) + 5  # the 6th frame record
    stamp = lines[at].split()[0]
    lines[at] = lines[at].replace(stamp, stamp.split(".")[0], 1)
    path.write_text("".join(lines))
    got = read_can_frames(path)
    assert len(got.frames) == N - 1
    skipped = got.skipped_lines
    assert skipped.count == 1 and skipped.first_line == at + 1 and skipped.events == 0
    text = skipped.describe()
    assert text.startswith("1 line python-can reads no CAN frame from skipped")
    assert f"line {at + 1}:" in text and "\n" not in text


@pytest.mark.parametrize("suffix", [".asc", ".trc"])
def test_a_log_of_nothing_but_event_records_is_refused_in_one_line(tmp_path, suffix) -> None:
    path = _log(tmp_path / f"only{suffix}", frames=0, extras=4)
    with pytest.raises(RecordingError) as err:
        read_can_frames(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and "holds no CAN data frame" in text
    assert "4 event records" in text and "\n" not in text
