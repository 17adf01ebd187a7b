"""Write imported streams (whole arrays) as a tracksense recording, block by block.

Every importer (CSV layouts, ROS bags, CAN logs) ends here, so an imported recording is
laid out as the recorder lays out its own: 0.5 s column blocks (or the caller's block
length), streams interleaved in time order, raw CAN frames beside the motor samples they
were decoded into, labels at their times. The file is written under ``<name>.part`` and
renamed when finished, so no half-written recording ever carries the final name.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrameBlock, ImuBlock, MotorBlock

__all__ = [
    "BLOCK_S",
    "ImportedRun",
    "WriteStats",
    "concat_runs",
    "grid_cut",
    "slice_block",
    "write_imported",
    "write_pieces",
]

BLOCK_S = 0.5  # the recorder's block length (drivers.logger)
B = TypeVar("B", ImuBlock, MotorBlock, CanFrameBlock)
END_NS = 2**62  # after any sample time (int64 ns reach 2**63)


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


def grid_cut(t0: int, horizon: int | None, block_ns: int) -> int:
    """The block-grid time (``t0 + k * block_ns``) at or below ``horizon``; None: the end."""
    if horizon is None:
        return END_NS
    return t0 + ((horizon - t0) // block_ns) * block_ns


def _concat(blocks: list[B]) -> B | None:
    if not blocks:
        return None
    if len(blocks) == 1:
        return blocks[0]
    first = blocks[0]
    if isinstance(first, CanFrameBlock):
        return CanFrameBlock(
            np.concatenate([b.t_ns for b in blocks]),
            np.concatenate([b.arbitration_id for b in blocks]),
            np.concatenate([b.is_extended for b in blocks]),
            np.concatenate([b.dlc for b in blocks]),
            np.concatenate([b.data for b in blocks]),
            channel=first.channel,
        )
    kwargs = {}
    for name in first.__slots__:
        parts = [getattr(b, name) for b in blocks]
        if not isinstance(parts[0], np.ndarray):
            kwargs[name] = sum(parts) if name == "dropped" else parts[0]
        elif all(len(p) == len(b) for p, b in zip(parts, blocks, strict=True)):
            kwargs[name] = np.concatenate(parts)
        else:  # a column absent from some pieces is absent from the whole
            kwargs[name] = parts[0][:0]
    return type(first)(**kwargs)


def concat_runs(pieces: list[ImportedRun]) -> ImportedRun:
    """One run of consecutive pieces (rounds of a streamed source)."""
    return ImportedRun(
        imu=_concat([p.imu for p in pieces if p.imu is not None and len(p.imu)]),
        motors=_concat([p.motors for p in pieces if p.motors is not None and len(p.motors)]),
        can=_concat([p.can for p in pieces if p.can is not None and len(p.can)]),
        labels=[lab for p in pieces for lab in p.labels],
    )


@dataclass
class WriteStats:
    """What :func:`write_pieces` wrote, per stream: samples, first and last time [ns]."""

    samples: dict[str, int] = field(default_factory=dict)
    first_ns: dict[str, int] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)

    def add(self, stream: str, t: np.ndarray) -> None:
        self.samples[stream] = self.samples.get(stream, 0) + len(t)
        self.first_ns.setdefault(stream, int(t[0]))
        self.last_ns[stream] = int(t[-1])

    def span(self, streams: tuple[str, ...] = ("imu", "motors")) -> tuple[int, int] | None:
        """(origin, end) over ``streams`` [ns]: the first sample, and the end of the data,
        each stream's last sample plus one mean sample period (as ``tracksense label`` and
        :func:`~tracksense.drivers.recording.segments.recording_span` take it)."""
        from tracksense.drivers.recording.segments import stream_end_ns

        have = [s for s in streams if s in self.first_ns]
        if not have:
            return None
        end = max(stream_end_ns(self.first_ns[s], self.last_ns[s], self.samples[s]) for s in have)
        return min(self.first_ns[s] for s in have), end


_STREAMS = (("can", 0), ("motors", 1), ("imu", 2))


def write_pieces(
    pieces: Iterable[ImportedRun],
    out_path: str | Path,
    *,
    vehicle: VehicleConfig | None,
    metadata: dict[str, str],
    label: str | None = None,
    dbc_name: str | None = None,
    dbc_digest: str | None = None,
    block_s: float = BLOCK_S,
    finish: Callable[[WriteStats], list[tuple[int, str, str]]] | None = None,
) -> WriteStats:
    """Write consecutive pieces (in time order) to ``out_path`` through ``<name>.part``.

    Each stream is cut into blocks on its own grid (``block_s`` from its first sample),
    the blocks of a piece are interleaved in time order, and a piece's labels are written
    among them. ``finish(stats)`` runs after the last piece: it may refuse the whole
    (raise; nothing is left under either name) or return more labels to write.
    """
    from tracksense.drivers.recording.writer import RecordingWriter

    out = Path(out_path)
    block_ns = round(block_s * 1e9)
    tmp = out.with_name(out.name + ".part")
    stats = WriteStats()
    t0: dict[str, int] = {}
    try:
        with RecordingWriter(
            tmp,
            vehicle=vehicle,
            label=label,
            dbc_name=dbc_name,
            dbc_digest=dbc_digest,
            metadata=metadata,
        ) as w:
            for piece in pieces:
                _write_piece(w, piece, t0, block_ns, stats)
            extra = finish(stats) if finish is not None else []
            for item in sorted(extra):
                w.write_label(*item)
        tmp.replace(out)  # no half-written recording under the final name
    finally:
        tmp.unlink(missing_ok=True)
    return stats


def _write_piece(
    w: Any, piece: ImportedRun, t0: dict[str, int], block_ns: int, stats: WriteStats
) -> None:
    blocks: list[tuple[int, int, Any]] = []
    for name, order in _STREAMS:
        stream = getattr(piece, name)
        if stream is None or len(stream) == 0:
            continue
        stats.add(name, stream.t_ns)
        start = t0.setdefault(name, int(stream.t_ns[0]))
        index = (stream.t_ns - start) // block_ns
        cuts = np.flatnonzero(np.diff(index)) + 1
        for a, b in itertools.pairwise([0, *cuts.tolist(), len(stream)]):
            blocks.append((int(stream.t_ns[a]), order, slice_block(stream, slice(a, b))))
    blocks.sort(key=lambda p: (p[0], p[1]))
    labels = sorted(piece.labels)
    li = 0
    for t_first, _, block in blocks:
        while li < len(labels) and labels[li][0] <= t_first:
            w.write_label(*labels[li])
            li += 1
        if isinstance(block, CanFrameBlock):
            w.write_can_block(block)
        elif isinstance(block, MotorBlock):
            w.write_motor_block(block)
        else:
            w.write_imu_block(block)
    for item in labels[li:]:
        w.write_label(*item)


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
    """Write one whole ``run`` to ``out_path`` (through ``<name>.part``); returns the path."""
    write_pieces(
        [run],
        out_path,
        vehicle=vehicle,
        metadata=run.metadata,
        label=label,
        dbc_name=dbc_name,
        dbc_digest=dbc_digest,
        block_s=block_s,
    )
    return Path(out_path)
