"""One window's row through the live loop's model: class probabilities of a valid window.

A compiled runtime model (:mod:`tracksense.classifiers.runtime`) reads the row as a float
vector in its own column order; a model kind it does not support (physics) predicts on a
1-row feature table, as offline, built from the model's features and every numeric
feature of the row.
"""

from __future__ import annotations

import contextlib
import math
import operator
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tracksense.features.table import FEATURE_COLUMNS

__all__ = ["WindowModel"]


class WindowModel:
    """A fitted model or its runtime (``runtime``, None: the estimator on a 1-row table),
    reading the ``features`` of a window's row."""

    def __init__(self, model: Any, runtime: Any, features: Sequence[str]) -> None:
        self.model = model
        self.runtime = runtime
        self.features = list(features)
        # every model column of a row at once (the first twice: a getter of one returns
        # the value itself, of two a tuple; row_vector reads as many values as columns)
        self._x_getter: Callable[[dict[str, Any]], Any] = (
            operator.itemgetter(*self.features, *self.features[:1])
            if self.features
            else lambda _row: ()
        )
        # the 1-row table holds the model's features and every numeric feature of the row
        # (the physics classifier reads its motion inputs from the table, as offline)
        self._x_names = list(dict.fromkeys([*self.features, *FEATURE_COLUMNS]))
        self._columns: Any = None  # pandas Index of _x_names, built on first use

    def row_vector(self, row: dict[str, Any]) -> np.ndarray:
        """The window's features in the runtime model's order (NaN where the row has none):
        one C-level lookup of every column (a window's row holds them all), not ~100
        Python-level ``get`` calls."""
        try:
            values = self._x_getter(row)
        except KeyError:
            values = (row.get(c, math.nan) for c in self.features)
        return np.fromiter(values, float, len(self.features))

    def classify(self, row: dict[str, Any], x: np.ndarray | None) -> tuple[list[float], Any]:
        """Class probabilities of a valid window, and the 1-row table (None at runtime);
        ``x`` is the row in the runtime model's column order."""
        if self.runtime is not None and x is not None:
            return [math.exp(v) for v in self.runtime.log_proba_row(x)], None
        import pandas as pd

        if self._columns is None:
            self._columns = pd.Index(self._x_names)
        # one float row; built from an ndarray (a list of lists costs ~50x more)
        x = np.fromiter((row.get(c, math.nan) for c in self._x_names), float, len(self._x_names))
        X = pd.DataFrame(x[None, :], columns=self._columns, copy=False)
        return np.asarray(self.model.predict_proba(X), dtype=float)[0].tolist(), X

    def warm_table(self) -> None:
        """The estimator's first call on an all-NaN 1-row table (nothing at runtime), so
        that the first window does not pay for pandas' and the model's first-call costs."""
        if self.runtime is not None:
            return
        import pandas as pd

        self._columns = pd.Index(self._x_names)
        X = pd.DataFrame(np.full((1, len(self._x_names)), math.nan), columns=self._columns)
        # warm-up only: a model that rejects this row fails on real windows with the reason
        with contextlib.suppress(Exception):
            self.model.predict_proba(X)
