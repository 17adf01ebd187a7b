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


def shared_campaign_table(tmp_path_factory: Any, **params: Any) -> Any:
    """:func:`campaign_table`, simulated once per test session: the modules (and xdist
    workers) that ask for the same campaign read one Parquet file, written by the first
    (the others wait on its lock)."""
    import fcntl
    import hashlib
    import json
    import os

    from tracksense.pipeline.extract import read_table, write_table

    base = tmp_path_factory.getbasetemp()
    # xdist workers' folders share the session's; without xdist the parent is shared by
    # every session, which must not see one another's tables
    cache = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "campaigns"
    cache.mkdir(exist_ok=True)
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]
    path = cache / f"{key}.parquet"
    with open(cache / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            table = campaign_table(tmp_path_factory.mktemp("campaign"), **params)
            write_table(table, path)
    return read_table(path)
