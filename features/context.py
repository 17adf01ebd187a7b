"""Causal temporal context: each window also sees the mean of its recent past.

A live system has the previous windows of its own run anyway; averaging a feature over the
last ``k`` windows (the current one included) cuts the window-to-window noise that limits a
single 1.7 s window. Only the past is used, so the context of a window is exactly what the
vehicle knew when it decided, and run-grouped cross-validation stays honest.

The batch function and the streaming class share one arithmetic (NaN-skipping mean over a
stack of at most ``k`` rows, summed in row order), so they give bit-identical columns.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["CausalContext", "add_causal_context", "context_columns", "infer_context_windows"]

PREFIX = "ctx_"


def context_columns(columns: Sequence[str]) -> list[str]:
    """Names of the context columns of ``columns``."""
    return [f"{PREFIX}{c}" for c in columns]


def _nanmean_rows(stack: np.ndarray) -> np.ndarray:
    """Mean over axis 0 ignoring NaN; NaN where a column has no finite value."""
    finite = np.isfinite(stack)
    total = np.where(finite, stack, 0.0)
    acc = np.zeros(stack.shape[1:])
    for row in total:  # row order, so batch and streaming sum identically
        acc = acc + row
    count = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, acc / np.maximum(count, 1), np.nan)


def add_causal_context(
    table: Any,
    *,
    columns: Sequence[str],
    windows: int,
    group: str = "recording",
    order: str = "t_start",
) -> Any:
    """Return ``table`` with ``ctx_<col>`` = mean of ``col`` over the last ``windows`` windows.

    Parameters
    ----------
    table : pandas.DataFrame
        Feature table; rows of one ``group`` are taken in ``order`` (the table's row order
        is kept in the result).
    columns : sequence of str
        Numeric features to average. Invalid windows (``valid`` False) contribute nothing.
    windows : int
        Context length k >= 1, in windows, the current window included.
    """
    import pandas as pd

    if windows < 1:
        raise ValueError(f"windows must be >= 1 (got {windows})")
    out = table.copy()
    names = context_columns(columns)
    if len(table) == 0:
        for n in names:
            out[n] = pd.Series(dtype=float)
        return _with_context_setting(out, table, windows)
    values = table[list(columns)].to_numpy(dtype=float, copy=True)
    if "valid" in table.columns:
        values[~table["valid"].to_numpy(dtype=bool)] = np.nan
    result = np.full_like(values, np.nan)
    keys = table[group].to_numpy() if group in table.columns else np.zeros(len(table))
    t = table[order].to_numpy(dtype=float)
    for key in pd.unique(keys):
        idx = np.flatnonzero(keys == key)
        idx = idx[np.argsort(t[idx], kind="stable")]
        for j in range(len(idx)):
            lo = max(0, j - windows + 1)
            result[idx[j]] = _nanmean_rows(values[idx[lo : j + 1]])
    ctx = pd.DataFrame(result, columns=names, index=out.index)
    return _with_context_setting(pd.concat([out, ctx], axis=1), table, windows)


def _with_context_setting(out: Any, table: Any, windows: int) -> Any:
    """The settings ``table`` carries, with the context length just computed."""
    import dataclasses

    from tracksense.features.table import attach_settings, table_settings

    settings = table_settings(table)
    if settings is not None:
        attach_settings(out, dataclasses.replace(settings, context_windows=windows))
    return out


# Longest context searched for by infer_context_windows, in windows.
MAX_INFERRED_CONTEXT = 64
# Fraction of rows whose ctx_ value must match a causal mean of k windows for k to be taken.
_MATCH_FRACTION = 0.5


def infer_context_windows(
    table: Any,
    *,
    group: str = "recording",
    order: str = "t_start",
    max_windows: int = MAX_INFERRED_CONTEXT,
) -> int | None:
    """The context length k that a table's ``ctx_`` columns were computed with.

    Only for a table that carries no settings (a CSV table, or one extracted before the
    settings were stored): a table from ``extract`` says its k
    (:class:`~tracksense.features.table.TableSettings`), and
    :func:`~tracksense.features.table.table_windowing` reads that instead.
    Each ``ctx_<col>`` is compared with the causal mean of ``col`` over the last k windows
    of its recording, for k = 1 ... ``max_windows``; the k matching the most rows is taken.
    Rows dropped after extraction (invalid or unlabelled windows) only shift the windows
    that follow them, so a majority of rows still identifies k.

    Returns
    -------
    int or None
        0 when the table has no context column; None when no k explains it.
    """
    import pandas as pd

    pairs = [c[len(PREFIX) :] for c in table.columns if str(c).startswith(PREFIX)]
    pairs = [c for c in pairs if c in table.columns]
    if not pairs:
        return 0
    # the column with the most finite values identifies k best
    col = max(pairs, key=lambda c: int(np.isfinite(table[c].to_numpy(dtype=float)).sum()))
    if order in table.columns:
        table = table.sort_values(order, kind="stable")
    values = pd.Series(table[col].to_numpy(dtype=float))
    if "valid" in table.columns:
        values[~table["valid"].to_numpy(dtype=bool)] = np.nan
    ctx = table[PREFIX + col].to_numpy(dtype=float)
    keys = table[group].to_numpy() if group in table.columns else np.zeros(len(table))
    by_run = values.groupby(keys, sort=False)
    scale = max(float(np.nanmax(np.abs(ctx), initial=0.0)), 1.0)
    best, best_fraction = None, _MATCH_FRACTION
    for k in range(1, max_windows + 1):
        # rolling(min_periods=1).mean() skips NaN: the same NaN-skipping mean as the context
        mean = by_run.rolling(k, min_periods=1).mean().reset_index(level=0, drop=True)
        mean = mean.sort_index().to_numpy()
        match = np.isclose(mean, ctx, rtol=1e-9, atol=1e-9 * scale, equal_nan=True)
        fraction = float(match.mean()) if match.size else 0.0
        if fraction > best_fraction:
            best, best_fraction = k, fraction
        if fraction == 1.0:
            break
    return best


class CausalContext:
    """Streaming twin of :func:`add_causal_context` for one recording (the live loop)."""

    def __init__(self, columns: Sequence[str], windows: int) -> None:
        if windows < 1:
            raise ValueError(f"windows must be >= 1 (got {windows})")
        self.columns = list(columns)
        self.names = context_columns(columns)
        self._rows: deque[np.ndarray] = deque(maxlen=windows)

    def update(self, row: dict[str, Any]) -> dict[str, float]:
        """Add a finished window row; return its context columns."""
        values = np.array([row.get(c, np.nan) for c in self.columns], dtype=float)
        if not row.get("valid", True):
            values[:] = np.nan
        self._rows.append(values)
        mean = _nanmean_rows(np.stack(self._rows))
        return dict(zip(self.names, mean.tolist(), strict=True))
