"""The valid windows of a small simulated campaign, for tests that train a model on one."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def campaign_table(
    folder: Path,
    *,
    runs_per_terrain: int,
    duration_s: float,
    seed: int,
    window_s: float,
    hop_s: float,
    workers: int = 1,
) -> Any:
    """Simulate a labelled campaign into ``folder``, extract it at ``window_s`` / ``hop_s``
    and keep the valid windows (a DataFrame, index reset)."""
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign

    runs = simulate_campaign(
        folder, runs_per_terrain=runs_per_terrain, duration_s=duration_s, seed=seed,
        workers=workers, progress=False,
    )  # fmt: skip
    paths = [r.path for r in runs]
    table = extract_files(paths, window_s=window_s, hop_s=hop_s, workers=workers, progress=False)
    return table.table[table.table["valid"]].reset_index(drop=True)
