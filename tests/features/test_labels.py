"""Window labels from label messages: the covering label, its fraction, windows across a
change marked."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracksense.features.labels import (
    LABEL_COLUMNS,
    assign_labels,
    drop_label_columns,
    label_windows,
    mixed_mask,
    window_labels,
)
from tracksense.features.table import FEATURE_COLUMNS, META_COLUMNS


def _windows(starts, length):
    a = np.asarray(starts, dtype=float)
    return pd.DataFrame({"t_start": a, "t_end": a + length})


def test_windows_inside_one_segment_get_it_whole_and_across_a_change_are_marked():
    table = _windows([0, 2, 4, 6, 8], 2.0)
    labels = pd.DataFrame({"t": [0.0, 5.0, 9.5], "label": ["sand", "mud", ""]})
    out = assign_labels(table, labels, None)
    assert list(out["label"]) == ["sand", "sand", "sand", "mud", "mud"]
    assert list(out["label_fraction"]) == [1.0, 1.0, 0.5, 1.0, 0.75]
    assert list(out["label_mixed"]) == [False, False, True, False, True]


def test_a_change_at_a_window_edge_does_not_mix_it():
    # [0, 2) ends where mud begins: wholly sand; [2, 4) begins there: wholly mud
    out = window_labels([0.0, 2.0], [2.0, 4.0], [0.0, 2.0], ["sand", "mud"])
    assert list(out.label) == ["sand", "mud"] and not out.mixed.any()


def test_a_gap_marker_leaves_its_windows_unlabelled():
    out = window_labels([0.0, 3.0], [1.0, 4.0], [0.0, 2.0], ["sand", ""])
    assert list(out.label) == ["sand", ""] and not out.mixed.any()


def test_repeated_label_is_no_change_and_messages_may_come_in_any_order():
    out = window_labels([0.0], [4.0], [3.0, 0.0, 2.0], ["mud", "sand", "sand"])
    assert out.label[0] == "sand" and out.fraction[0] == 0.75 and out.mixed[0]
    out = window_labels([0.0], [4.0], [0.0, 2.0], ["sand", "sand"])
    assert out.label[0] == "sand" and out.fraction[0] == 1.0 and not out.mixed[0]


def test_before_the_first_message_the_fallback_holds():
    out = window_labels([0.0, 2.0], [1.0, 3.0], [1.5], ["mud"], fallback="sand")
    assert list(out.label) == ["sand", "mud"] and not out.mixed.any()
    assert list(
        label_windows(_windows([0.0], 1.0), pd.DataFrame({"t": [], "label": []}), None)
    ) == [""]


def test_a_tie_goes_to_the_earlier_label():
    out = window_labels([0.0], [2.0], [0.0, 1.0], ["sand", "mud"])
    assert out.label[0] == "sand" and out.fraction[0] == 0.5 and out.mixed[0]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=8),
    st.lists(st.sampled_from(["a", "b", ""]), min_size=8, max_size=8),
    st.floats(0, 100, allow_nan=False),
    st.floats(0.01, 20, allow_nan=False),
)
def test_fraction_is_the_share_of_the_window_under_its_label(times, names, start, length):
    """Against a brute-force sampling of the step function (1e4 points in the window)."""
    names = names[: len(times)]
    out = window_labels([start], [start + length], times, names)
    grid = start + (np.arange(10_000) + 0.5) * length / 10_000
    order = np.argsort(times, kind="stable")
    t, n = np.asarray(times)[order], np.asarray(names, dtype=object)[order]
    # the last message at a time holds; before the first message: no label
    idx = np.searchsorted(t, grid, side="right") - 1
    at = np.where(idx >= 0, n[np.clip(idx, 0, None)], "")
    share = np.mean(at == out.label[0])
    assert share == pytest.approx(out.fraction[0], abs=2e-3)
    if len(set(at)) > 1:  # two labels seen in the window: it spans a change
        assert out.mixed[0]
    if not out.mixed[0]:
        assert share == 1.0


def test_label_columns_are_bookkeeping_never_features():
    assert set(LABEL_COLUMNS) <= set(META_COLUMNS)
    assert not set(LABEL_COLUMNS) & set(FEATURE_COLUMNS)


def test_mixed_mask_reads_old_and_concatenated_tables():
    assert not mixed_mask(_windows([0, 1], 1.0)).any()  # no column: none marked
    a = assign_labels(
        _windows([0], 2.0), pd.DataFrame({"t": [0.0, 1.0], "label": ["x", "y"]}), None
    )
    joined = pd.concat([a, _windows([5], 1.0)], ignore_index=True)  # NaN in the second row
    assert list(mixed_mask(joined)) == [True, False]
    assert list(drop_label_columns(a).columns) == ["t_start", "t_end", "label"]
