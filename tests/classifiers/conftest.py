"""Fixtures of the classifier tests (tables from :mod:`classifier_tables`)."""

from __future__ import annotations

import pandas as pd
import pytest
from classifier_tables import make_table


@pytest.fixture(scope="session")
def table() -> pd.DataFrame:
    return make_table()
