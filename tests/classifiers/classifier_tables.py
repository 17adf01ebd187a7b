"""Synthetic feature tables for the classifier tests: class-dependent Gaussians with NaNs.

Imported by name (``from classifier_tables import make_table``): a bare ``conftest`` import
gets whichever conftest pytest loaded last, another folder's when several are collected.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

# Per-class means of the paper's four features (Galati & Reina 2019 tables 1-4).
PAPER_MEANS = {
    "asphalt": (1.159, 21.23, 10.67, -15.8),
    "gravel": (1.252, 21.77, 1.797, -15.15),
    "mud": (1.329, 24.01, -6.794, -13.22),
    "sand": (1.269, 26.17, 10.37, -14.23),
}
PAPER_STD = (0.03, 0.8, 2.0, 0.5)


def make_table(
    n_windows: int = 400,
    *,
    n_extra: int = 6,
    windows_per_recording: int = 20,
    nan_fraction: float = 0.2,
    seed: int = 0,
) -> pd.DataFrame:
    """Feature table with paper features, ``n_extra`` noise/weak features and NaNs.

    Each recording has one label; ``equivalent_track`` is NaN on straight windows.
    """
    rng = np.random.default_rng(seed)
    labels = list(PAPER_MEANS)
    n_rec = max(n_windows // windows_per_recording, 1)
    rec_label = [labels[i % len(labels)] for i in range(n_rec)]
    rows = []
    for r in range(n_rec):
        for w in range(windows_per_recording):
            rows.append((f"run{r:03d}", rec_label[r], 5.0 * w))
    df = pd.DataFrame(rows[:n_windows], columns=["recording", "label", "t_start"])
    df["t_end"] = df["t_start"] + 10.0
    df["maneuver"] = np.where(rng.random(len(df)) < 0.5, "turn", "straight")
    df["valid"] = True
    means = np.array([PAPER_MEANS[lab] for lab in df["label"]])
    X = means + rng.normal(size=means.shape) * np.array(PAPER_STD)
    for j, name in enumerate(("equivalent_track", "current_mean", "acc_h1_db", "current_psd_db")):
        df[name] = X[:, j]
    df.loc[df["maneuver"] == "straight", "equivalent_track"] = np.nan
    cls_idx = df["label"].map({lab: i for i, lab in enumerate(labels)}).to_numpy()
    for k in range(n_extra):
        weak = 0.3 * cls_idx if k % 2 == 0 else 0.0
        col = rng.normal(size=len(df)) + weak
        col[rng.random(len(df)) < nan_fraction] = np.nan
        df[f"extra_{k}"] = col
    df["invalid_reason"] = ""
    return df
