"""Write imported streams (whole arrays) as a tracksense recording, block by block.

Every importer (CSV layouts, ROS bags, CAN logs) ends here, so an imported recording is
laid out as the recorder lays out its own: 0.5 s column blocks (or the caller's block
length), streams interleaved in time order, raw CAN frames beside the motor samples they
were decoded into, labels at their times. The file is written under ``<name>.part`` and
renamed when finished, so no half-written recording ever carries the final name.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrameBlock, ImuBlock, MotorBlock

__all__ = ["BLOCK_S", "ImportedRun", "block_slices", "slice_block", "write_imported"]

BLOCK_S = 0.5  # the recorder's block length (drivers.logger)
B = TypeVar("B", ImuBlock, MotorBlock, CanFrameBlock)


@dataclass
class ImportedRun:
    """Everything one importer read for one recording (times in int ns, SI units)."""

    imu: ImuBlock | None = None
    motors: MotorBlock | None = None
    can: CanFrameBlock | None = None
    labels: list[tuple[int, str, str]] = field(default_factory=list)  # t_ns, label, source
    metadata: dict[str, str] = field(default_factory=dict)

    def start_ns(self) -> int | None:
        starts = [int(s.t_ns[0]) for s in (self.imu, self.motors) if s is not None and len(s)]
        return min(starts) if starts else None


def block_slices(t_ns: np.ndarray, block_ns: int) -> list[slice]:
    """Consecutive slices of sorted ``t_ns``, each spanning less than ``block_ns``."""
    if len(t_ns) == 0:
        return []
    index = (t_ns - t_ns[0]) // block_ns
    cuts = np.flatnonzero(np.diff(index)) + 1
    edges = [0, *cuts.tolist(), len(t_ns)]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def slice_block(block: B, s: slice) -> B:
    """Rows ``s`` of a column block (columns shorter than the block, i.e. absent, stay so)."""
    n = len(block)
    if isinstance(block, CanFrameBlock):
        return CanFrameBlock(
            block.t_ns[s],
            block.arbitration_id[s],
            block.is_extended[s],
            block.dlc[s],
            block.data[s],
            channel=block.channel,
        )
    kwargs = {}
    for name in block.__slots__:
        value = getattr(block, name)
        kwargs[name] = value[s] if isinstance(value, np.ndarray) and len(value) == n else value
    return type(block)(**kwargs)


def write_imported(
    run: ImportedRun,
    out_path: str | Path,
    *,
    vehicle: VehicleConfig | None,
    label: str | None = None,
    dbc_name: str | None = None,
    dbc_digest: str | None = None,
    block_s: float = BLOCK_S,
) -> Path:
    """Write ``run`` to ``out_path`` (through ``<name>.part``); returns the path."""
    from tracksense.drivers.recording.writer import RecordingWriter

    out = Path(out_path)
    block_ns = round(block_s * 1e9)
    pieces: list[tuple[int, int, ImuBlock | MotorBlock | CanFrameBlock]] = []
    for order, stream in enumerate((run.can, run.motors, run.imu)):
        if stream is None or len(stream) == 0:
            continue
        for s in block_slices(stream.t_ns, block_ns):
            pieces.append((int(stream.t_ns[s.start]), order, slice_block(stream, s)))
    pieces.sort(key=lambda p: (p[0], p[1]))  # interleave the streams in time order
    labels = sorted(run.labels)
    tmp = out.with_name(out.name + ".part")
    try:
        with RecordingWriter(
            tmp,
            vehicle=vehicle,
            label=label,
            dbc_name=dbc_name,
            dbc_digest=dbc_digest,
            metadata=run.metadata,
        ) as w:
            li = 0
            for t0, _, piece in pieces:
                while li < len(labels) and labels[li][0] <= t0:
                    w.write_label(*labels[li])
                    li += 1
                if isinstance(piece, CanFrameBlock):
                    w.write_can_block(piece)
                elif isinstance(piece, MotorBlock):
                    w.write_motor_block(piece)
                else:
                    w.write_imu_block(piece)
            for item in labels[li:]:
                w.write_label(*item)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
