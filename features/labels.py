"""Terrain labels of feature windows, from a recording's label messages.

The label messages of a recording are a step function of time: a message ``(t, name)`` says
the terrain is ``name`` from ``t`` until the next message; the empty name ``""`` is a gap
marker (no terrain known from ``t`` on, see :mod:`tracksense.drivers.recording.segments`).
Before the first message the fallback applies (the recording's metadata label), else none.

Each window ``[t_start, t_end)`` gets three columns:

- ``label``: the label that covers most of the window (``""``: none; ties go to the earlier);
- ``label_fraction``: the share of the window under that label (1.0 inside one segment);
- ``label_mixed``: True when the window spans a change, i.e. two labels (a gap counts as
  one) each cover part of it. Such a window is neither terrain: training and scoring leave
  it out (:func:`mixed_mask`), however small the minority part, rather than give it one label.

Consecutive messages with the same name are one segment (no change between them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "LABEL_COLUMNS",
    "WindowLabels",
    "assign_labels",
    "drop_label_columns",
    "label_windows",
    "mixed_mask",
    "window_labels",
]

# Bookkeeping columns of a labelled feature table: never features (a model learning them
# learns the labelling, not the terrain).
LABEL_COLUMNS: tuple[str, ...] = ("label_fraction", "label_mixed")


@dataclass(frozen=True)
class WindowLabels:
    """Per-window ``label`` (object array), ``fraction`` (float) and ``mixed`` (bool)."""

    label: np.ndarray
    fraction: np.ndarray
    mixed: np.ndarray


def _steps(times: Any, names: Any, fallback: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Change times (from -inf) and the names in force after each, without repeats."""
    t = np.asarray(times, dtype=float)
    n = np.asarray(names, dtype=object)
    order = np.argsort(t, kind="stable")
    t, n = t[order], n[order]
    if t.size:  # several messages at one time: the last one written holds
        last = np.append(t[1:] != t[:-1], True)
        t, n = t[last], n[last]
    starts = np.concatenate(([-np.inf], t))
    labels = np.concatenate(([fallback or ""], [str(x) for x in n])).astype(object)
    change = np.concatenate(([True], labels[1:] != labels[:-1]))
    return starts[change], labels[change]


def window_labels(
    t_start: Any, t_end: Any, times: Any, names: Any, fallback: str | None = None
) -> WindowLabels:
    """Label, fraction and mixed flag of windows ``[t_start, t_end)`` [s].

    Parameters
    ----------
    t_start, t_end : array-like
        Window bounds [s], on the same time base as ``times``.
    times, names : array-like
        The label messages: time [s] and label (``""`` a gap marker), in any order.
    fallback : str, optional
        The label before the first message (the recording's metadata label).
    """
    a = np.asarray(t_start, dtype=float)
    b = np.maximum(np.asarray(t_end, dtype=float), a)
    starts, labels = _steps(times, names, fallback)
    i_a = np.searchsorted(starts, a, side="right") - 1  # the segment holding t_start
    i_b = np.maximum(np.searchsorted(starts, b, side="left") - 1, i_a)  # ... just before t_end
    label = labels[i_a].astype(object)
    fraction = np.ones(a.size)
    mixed = i_b > i_a
    ends = np.append(starts[1:], np.inf)
    for w in np.flatnonzero(mixed):  # few: only the windows across a change
        k = np.arange(i_a[w], i_b[w] + 1)
        cover = np.minimum(b[w], ends[k]) - np.maximum(a[w], starts[k])
        by_name: dict[str, float] = {}
        for name, c in zip(labels[k], cover, strict=True):
            by_name[name] = by_name.get(name, 0.0) + float(c)
        best = max(by_name, key=lambda x: by_name[x])  # first of the largest: the earlier
        label[w] = best
        fraction[w] = by_name[best] / (b[w] - a[w])
    return WindowLabels(label, fraction, mixed)


def label_windows(table: Any, labels: Any, fallback: str | None) -> np.ndarray:
    """Label of each window of ``table`` (``t_start``, ``t_end``) from ``labels`` (``t``,
    ``label``): the label covering most of the window (see :func:`window_labels`)."""
    return _of_table(table, labels, fallback).label


def _of_table(table: Any, labels: Any, fallback: str | None) -> WindowLabels:
    times = labels["t"].to_numpy(float) if len(labels) else np.zeros(0)
    names = labels["label"].to_numpy(object) if len(labels) else np.zeros(0, dtype=object)
    return window_labels(
        table["t_start"].to_numpy(float), table["t_end"].to_numpy(float), times, names, fallback
    )


def assign_labels(table: Any, labels: Any, fallback: str | None) -> Any:
    """``table`` with its ``label``, ``label_fraction`` and ``label_mixed`` columns set from
    the label messages ``labels`` (a frame of ``t`` [s, the table's time base], ``label``)."""
    out = _of_table(table, labels, fallback)
    table = table.copy()  # consolidated: three inserts into a frame of 100 columns
    table["label"] = out.label
    table["label_fraction"] = out.fraction
    table["label_mixed"] = out.mixed
    return table


def mixed_mask(table: Any) -> np.ndarray:
    """Windows marked as spanning a label change (none in a table without the column)."""
    if "label_mixed" not in getattr(table, "columns", ()):
        return np.zeros(len(table), dtype=bool)
    col = table["label_mixed"]
    # a table concatenated with one lacking the column has NaN there: not marked
    return np.asarray(col.fillna(False).astype(bool).to_numpy(), dtype=bool)


def drop_label_columns(table: Any) -> Any:
    """``table`` without the label bookkeeping columns (:data:`LABEL_COLUMNS`)."""
    present = [c for c in LABEL_COLUMNS if c in table.columns]
    return table.drop(columns=present) if present else table
