"""The writer's time check (QA dmg 4): a time an MCAP log time cannot hold (u64 ns) is one
RecordingError naming the stream and the time, never mcap's struct.error; and an error in
flight is not followed by a second one from ``__exit__``."""

from __future__ import annotations

import io

import numpy as np
import pytest

from tracksense.drivers.recording import topics
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock
from tracksense.errors import RecordingError

T0 = 1_700_000_000 * 10**9


def _imu(t0: int) -> ImuBlock:
    t = t0 + np.arange(40, dtype=np.int64) * 2_500_000
    acc = np.ones((40, 3))
    return ImuBlock(t_ns=t, acc=acc, gyro=acc * 0.01)


@pytest.mark.parametrize("t0", [-1, -(10**18)])
def test_a_time_before_zero_is_one_recording_error_naming_stream_and_time(tmp_path, t0) -> None:
    path = tmp_path / "r.mcap"
    with pytest.raises(RecordingError) as caught, RecordingWriter(path) as w:
        w.write_imu_block(_imu(T0))
        w.write_imu_block(_imu(t0))
    text = str(caught.value)
    assert topics.TOPIC_IMU in text and f"time {t0} ns" in text, text
    assert caught.value.__context__ is None  # not a struct.error turned into this one
    assert len(read_recording(path).imu) == 40  # the block before it is in the closed file


def test_a_label_past_u64_is_refused(tmp_path) -> None:
    with RecordingWriter(tmp_path / "l.mcap") as w, pytest.raises(RecordingError) as caught:
        w.write_label(1 << 64, "sand")
    assert topics.TOPIC_LABEL in str(caught.value) and str(1 << 64) in str(caught.value)


def test_an_error_in_flight_is_the_only_one(tmp_path) -> None:
    stream = io.BytesIO()
    with pytest.raises(ValueError) as caught, RecordingWriter(stream) as w:
        w.write_imu_block(_imu(T0))
        stream.close()  # finishing the file now fails too
        raise ValueError("the first error")
    assert str(caught.value) == "the first error"
    assert caught.value.__context__ is None
