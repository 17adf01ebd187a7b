"""Damaged CAN logs (written by python-can's writers, then cut or corrupted) are one error
naming the file and the line or byte, never frames read up to the damage."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.recording.canlog import read_can_frames
from tracksense.drivers.samples import CanFrameBlock
from tracksense.errors import RecordingError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import CAN_WRITERS, write_can_log

N = 300  # 100 Hz cycles, two frames each


@pytest.fixture(scope="module")
def frames() -> CanFrameBlock:
    t = (np.arange(N) * 10_000_000 + 1_700_000_000 * 10**9).astype(np.int64)
    rng = np.random.default_rng(2)
    cur, speed = rng.normal(10, 2, N), rng.normal(5, 0.5, N)
    return CanFrameBlock.from_frames(
        encode_motor_frames(
            load_vehicle_config(),
            t_ns=t,
            current_left=cur,
            current_right=cur,
            sprocket_speed_left=speed,
            sprocket_speed_right=speed,
            encoder_left=np.arange(N),
            encoder_right=np.arange(N),
            voltage=np.full(N, 12.0),
        )
    )


@pytest.mark.parametrize("suffix", list(CAN_WRITERS))
def test_log_cut_in_the_middle_is_refused(tmp_path, frames, suffix) -> None:
    whole = write_can_log(tmp_path / f"whole{suffix}", frames)
    assert len(read_can_frames(whole)[0]) == 2 * N
    data = whole.read_bytes()
    cut = len(data) // 2
    if suffix != ".blf":  # cut inside a record, after a character of it
        while data[cut - 1 : cut].isspace() or data[cut : cut + 1] in (b"\n", b"\r"):
            cut += 1
    half = tmp_path / f"half{suffix}"
    half.write_bytes(data[:cut])
    with pytest.raises(RecordingError) as err:
        read_can_frames(half)
    text = str(err.value)
    assert str(half) in text and "\n" not in text
    if suffix == ".blf":
        assert f"truncated at byte {cut}: its header gives {len(data)} bytes" in text
    else:
        line = data[:cut].count(b"\n") + 1
        assert f"line {line} (the last) is cut short at byte {cut}" in text


@pytest.mark.parametrize(
    ("suffix", "garbage", "what"),
    [
        (".log", "garbage", "not enough values to unpack"),
        (".trc", "    102       510.144 DT  1     0101", "Failed to parse message"),
    ],
)
def test_garbage_line_is_named_by_its_number(tmp_path, frames, suffix, garbage, what) -> None:
    whole = write_can_log(tmp_path / f"whole{suffix}", frames)
    lines = whole.read_text().splitlines(keepends=True)
    at = len(lines) // 2
    bad = tmp_path / f"bad{suffix}"
    bad.write_text("".join([*lines[:at], garbage + "\n", *lines[at:]]))
    with pytest.raises(RecordingError, match=rf"line {at + 1}: .*{what}") as err:
        read_can_frames(bad)
    assert str(bad) in str(err.value) and "\n" not in str(err.value)


def test_trc_warning_is_not_printed(tmp_path, frames, capsys) -> None:
    whole = write_can_log(tmp_path / "whole.trc", frames)
    lines = whole.read_text().splitlines(keepends=True)
    bad = tmp_path / "bad.trc"
    bad.write_text("".join([*lines[:40], "    7   1.0 DT  1\n", *lines[40:]]))
    with pytest.raises(RecordingError):
        read_can_frames(bad)
    assert "TRCReader" not in capsys.readouterr().err
    # python-can's own logging is left as it was found
    assert logging.getLogger("can").propagate and not logging.getLogger("can").handlers
    assert len(read_can_frames(whole)[0]) == 2 * N


def test_candump_record_cut_in_its_data_is_refused(tmp_path, frames) -> None:
    # the last record still parses (fewer data bytes): shorter than its id's frames before
    whole = write_can_log(tmp_path / "whole.log", frames)
    text = whole.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    cut = text.rstrip("\n")[: -(len(last) - last.index("#") - 5)]
    half = tmp_path / "half.log"
    half.write_text(cut)
    with pytest.raises(RecordingError, match=r"line \d+ \(the last\) is cut short"):
        read_can_frames(half)


def _variable_dlc_log(path: Path) -> Path:
    """A python-can writer's log whose last frame is an id's shorter frame (0x7E8 answers
    of 8 and 3 bytes), with no end of line after it."""
    import can

    t = 1_700_000_000.0
    writer = {".trc": can.TRCWriter, ".asc": can.ASCWriter, ".log": can.CanutilsLogWriter}
    with writer[path.suffix](str(path)) as w:
        for i in range(50):
            w.on_message_received(
                can.Message(
                    timestamp=t + i * 0.01, arbitration_id=0x7E8, data=bytes(8 - 5 * (i % 2))
                )
            )
    path.write_bytes(path.read_bytes().rstrip(b"\r\n"))
    return path


@pytest.mark.parametrize("suffix", [".trc", ".asc"])
def test_last_frame_shorter_than_before_without_eol_is_complete(tmp_path, suffix) -> None:
    # TRC and ASC give each frame's DLC: a whole 3-byte frame after 8-byte ones is not cut
    block = read_can_frames(_variable_dlc_log(tmp_path / f"v{suffix}"))[0]
    assert len(block) == 50 and int(block.dlc[-1]) == 3


def test_trc_frame_cut_in_its_data_is_refused(tmp_path) -> None:
    # fewer data bytes than the line's DLC
    log = _variable_dlc_log(tmp_path / "v.trc")
    text = log.read_text()
    log.write_text(text[:-3])
    assert text.endswith(" 00 00 00")  # the last frame: 3 bytes, cut to 2
    with pytest.raises(RecordingError, match=r"line \d+ \(the last\) is cut short"):
        read_can_frames(log)


@pytest.mark.parametrize(
    "last",
    [
        "     13     48990.000 ST 1         - Rx -  4    00 00 00 08",  # a status line
        "     13     48990.000 EC 1         - Rx -  4    00 00 00 08",  # error counters
    ],
)
def test_trc_ending_in_a_status_line_without_eol_is_complete(tmp_path, frames, last) -> None:
    # PEAK's own sample ends without an end of line; a status record is no frame, not a cut
    whole = write_can_log(tmp_path / "whole.trc", frames)
    text = whole.read_text()
    assert "2.1" in text.splitlines()[0]
    log = tmp_path / "st.trc"
    log.write_text(text.rstrip("\r\n") + "\n" + last)
    assert len(read_can_frames(log)[0]) == 2 * N
