"""Small real recordings for the reader tests: RecordingWriter blocks, byte surgery."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from tracksense.drivers.recording.writer import RecordingWriter
from tracksense.drivers.samples import ImuBlock, MotorBlock

T0 = 1_700_000_000_000_000_000
HALF_S = 500_000_000
IMU_N, MOTOR_N = 200, 50  # samples per 0.5 s block: 400 Hz, 100 Hz


def write_blocks(
    path: Path,
    vehicle,
    block_starts_ns: list[int],
    *,
    label: str = "sand",
    imu_times: Callable[[int, np.ndarray], np.ndarray] | None = None,
) -> None:
    """IMU and motor blocks of 0.5 s starting at each of ``block_starts_ns``; block ``b``'s
    IMU times passed through ``imu_times(b, t)`` when given."""
    rng = np.random.default_rng(0)
    with RecordingWriter(path, vehicle=vehicle, label=label) as w:
        for b, start in enumerate(block_starts_ns):
            ti = start + np.arange(IMU_N) * 2_500_000
            ti = ti if imu_times is None else imu_times(b, ti)
            acc = rng.normal(size=(IMU_N, 3)) + np.array([0, 0, 9.81])
            w.write_imu_block(ImuBlock(t_ns=ti, acc=acc, gyro=acc * 0.01))
            tm = start + np.arange(MOTOR_N) * 10_000_000
            cur = rng.normal(20, 1, size=MOTOR_N)
            sp = np.full(MOTOR_N, 6.8)
            w.write_motor_block(MotorBlock(tm, cur, cur, sp, sp, sp * 0.11, sp * 0.11, sp + 5))


def twenty_chunks(path: Path, vehicle) -> None:
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(40)])


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    idx = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return [(c.chunk_start_offset, c.chunk_length) for c in idx]


def flip(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x5A
    path.write_bytes(bytes(data))


def rewrite_summary(src: Path, dst: Path, edit) -> None:
    """``src`` with its summary records replaced by ``edit(records)`` (the data section
    byte for byte the same): mcap's own records and writer for a lying summary."""
    import io

    from mcap import records as rec
    from mcap.data_stream import RecordBuilder
    from mcap.stream_reader import StreamReader

    raw = src.read_bytes()
    records = list(StreamReader(io.BytesIO(raw), emit_chunks=True).records)
    summary_start = next(r for r in records if isinstance(r, rec.Footer)).summary_start
    summary = []
    for r in StreamReader(io.BytesIO(raw[summary_start:]), skip_magic=True).records:
        if isinstance(r, rec.Footer):
            break
        if not isinstance(r, rec.SummaryOffset):
            summary.append(r)
    out = RecordBuilder()
    for r in edit(summary):
        r.write(out)
    rec.Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(out)
    dst.write_bytes(raw[:summary_start] + out.end() + b"\x89MCAP0\r\n")
