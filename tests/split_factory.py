"""A simulated recorder run written whole and in splits of one run id, as the recorder
rotates its files: the shared case of the extract and replay split tests."""

from __future__ import annotations

from pathlib import Path

from tracksense.drivers.logger import StreamLogger, open_recording
from tracksense.drivers.recording.writer import META_RUN_ID, META_SPLIT_INDEX
from tracksense.pipeline.simulate.dynamics import simulate_run
from tracksense.pipeline.simulate.hardware import hardware_streams

SPLIT_S = 4.0  # a 13 s run in 4 s splits crosses each boundary with 2 s windows


def write_items(path: Path, config, items, meta: dict[str, str]) -> Path:
    """Raw CAN frames and serial reads through the logger into one recording."""
    logger = StreamLogger(open_recording(str(path), config, label="sand", metadata=meta), config)
    for item in items:
        (logger.on_can_frame if hasattr(item, "arbitration_id") else logger.on_serial_chunk)(item)
    logger.close()
    return path


def whole_and_splits(
    folder: Path, vehicle, *, whole_id: str = "w" * 32, run_id: str = "r" * 32
) -> tuple[Path, list[Path]]:
    """One 13 s simulated sand run written whole (run id ``whole_id``), and the same items
    in SPLIT_S splits of run id ``run_id`` (a new split at the first item SPLIT_S after the
    split's first, as the recorder rotates)."""
    sim = simulate_run(vehicle, "sand", 13.0, seed=4, start_ns=1_700_000_000_000_000_000)
    items = list(hardware_streams(vehicle, sim, seed=4).merged())
    whole = write_items(folder / "whole.mcap", vehicle, items, {META_RUN_ID: whole_id})
    parts: list[list] = [[]]
    start = items[0].t_ns
    for item in items:
        if item.t_ns - start >= SPLIT_S * 1e9:
            parts.append([])
            start = item.t_ns
        parts[-1].append(item)
    splits = [
        write_items(
            folder / f"run_{i:04d}.mcap",
            vehicle,
            p,
            {META_RUN_ID: run_id, META_SPLIT_INDEX: str(i)},
        )
        for i, p in enumerate(parts)
    ]
    return whole, splits
