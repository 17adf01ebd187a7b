"""The network's inner folds on a table of a few short runs (the bundled samples: one run
per terrain, 2 windows each): fewer folds than ``inner_folds`` rather than scikit-learn's
"n_splits=4 cannot be greater than the number of members in each class"."""

from __future__ import annotations

import numpy as np

from tracksense.classifiers.bayesnet_selection import inner_splits


def test_one_run_per_class_of_two_windows_gives_two_grouped_folds():
    y_idx = np.repeat(np.arange(4), 2)
    groups = np.repeat(np.array(["asphalt", "gravel", "mud", "sand"]), 2)
    splits = inner_splits(y_idx, groups, folds=4)
    assert len(splits) == 2
    held = np.sort(np.concatenate([te for _, te in splits]))
    assert held.tolist() == list(range(8))  # each window held out once
    for tr, te in splits:  # grouped: a run is never on both sides
        assert not set(groups[tr]) & set(groups[te])


def test_enough_windows_keep_the_folds_asked_for():
    y_idx = np.repeat(np.arange(3), 20)
    groups = np.repeat(np.arange(6), 10).astype(str)  # 2 runs a class
    assert len(inner_splits(y_idx, groups, folds=4)) == 4
    assert inner_splits(np.arange(3), None, folds=4) == []  # no class of 2 windows
