"""Fixtures of the robustness tests (test_robustness*.py): one OpenMP thread for their
fits, and the valid corpus (recording, tables, model) they damage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_corpus import make_table


@pytest.fixture(scope="module")
def one_openmp_thread():
    """Fits on one OpenMP thread: on a loaded 2-core machine OpenMP's spinning threads
    turn a 0.5 s boosting fit of 36 windows into 90 s (measured)."""
    import sklearn.ensemble  # noqa: F401  (loads the OpenMP runtime the limit applies to)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="openmp"):
        yield


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.config import load_vehicle_config
    from tracksense.features.table import FEATURE_COLUMNS, PAPER_FEATURES
    from tracksense.pipeline.extract import write_table
    from tracksense.pipeline.simulate.run import simulate_recording

    root = tmp_path_factory.mktemp("corpus")
    rec = simulate_recording(load_vehicle_config(), "sand", 3.0, root / "rec.mcap", seed=2)
    table = make_table(np.random.default_rng(0))
    write_table(table, root / "table.parquet")
    # the damaged-file corpus: the paper's four features keep each fit of a table that
    # survives its damage short
    small = table[[c for c in table.columns if c not in FEATURE_COLUMNS or c in PAPER_FEATURES]]
    write_table(small, root / "small.parquet")
    write_table(small, root / "small.csv")
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    save_model(model, root / "model.tsm", training_table=table)
    return {
        "root": root,
        "rec": rec,
        "table": root / "table.parquet",
        "small": root / "small.parquet",
        "csv": root / "small.csv",
        "model": root / "model.tsm",
    }
