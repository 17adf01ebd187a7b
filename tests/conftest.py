"""Shared fixtures: the default vehicle, the real-data folder (skipped when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# OpenMP pools of one thread per core spin against each other on a busy 2-core CI box
# (a 0.5 s boosting fit took 87 s there); the suite's models are small, one thread each.
os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
BOREALTC = REPO.parent / "shared" / "datasets" / "borealtc"


@pytest.fixture(scope="session")
def vehicle():
    from tracksense.config import load_vehicle_config

    return load_vehicle_config()


@pytest.fixture(scope="session")
def borealtc_dir() -> Path:
    if not BOREALTC.is_dir():
        pytest.skip(f"real data not present at {BOREALTC}")
    return BOREALTC


@pytest.fixture
def small_cli_gbm(monkeypatch):
    """The command line's boosting with 20 rounds instead of 200, for tests of its
    behaviour (files, errors, reports, settings), not of the model's accuracy: whatever
    the table's size, each fit of the default 800 trees costs about a second."""
    from tracksense.classifiers.reference import GradientBoostingReference

    monkeypatch.setitem(GradientBoostingReference.__init__.__kwdefaults__, "max_iter", 20)
