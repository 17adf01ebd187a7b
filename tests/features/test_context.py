from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from tracksense.features.context import (
    CausalContext,
    add_causal_context,
    infer_context_windows,
)


def _table() -> pd.DataFrame:
    rng = np.random.default_rng(0)
    n = 12
    df = pd.DataFrame(
        {
            "recording": ["a"] * 6 + ["b"] * 6,
            "t_start": np.r_[np.arange(6.0)[::-1], np.arange(6.0)],  # run a given out of order
            "valid": [True] * 11 + [False],
            "x": rng.normal(size=n),
            "y": rng.normal(size=n),
        }
    )
    df.loc[2, "y"] = np.nan
    return df


def test_context_is_causal_mean_within_each_run():
    df = _table()
    out = add_causal_context(df, columns=["x", "y"], windows=3)
    a = df[df.recording == "a"].sort_values("t_start")
    expected = a["x"].rolling(3, min_periods=1).mean()
    np.testing.assert_allclose(out.loc[expected.index, "ctx_x"], expected)
    # first window of run b sees only itself, not the end of run a
    first_b = df.index[(df.recording == "b") & (df.t_start == 0)][0]
    assert out.loc[first_b, "ctx_x"] == pytest.approx(df.loc[first_b, "x"])
    # an invalid window contributes nothing; NaN values are skipped, not zero-filled
    last = df.index[-1]
    assert out.loc[last, "ctx_x"] == pytest.approx(df.loc[last - 2 : last - 1, "x"].mean())


def test_streaming_twin_is_bit_identical():
    df = _table()
    out = add_causal_context(df, columns=["x", "y"], windows=4)
    for rec, rows in df.groupby("recording"):
        ctx = CausalContext(["x", "y"], 4)
        for idx, row in rows.sort_values("t_start").iterrows():
            got = ctx.update(row.to_dict())
            for name in ("ctx_x", "ctx_y"):
                assert got[name] == out.loc[idx, name] or (
                    np.isnan(got[name]) and np.isnan(out.loc[idx, name])
                ), (rec, idx, name)


def test_extractor_adds_context_identically_in_batch_and_stream(vehicle):
    from tracksense.features.windows import StreamingExtractor, extract_windows

    cfg = dataclasses.replace(
        vehicle, features=dataclasses.replace(vehicle.features, context_windows=3)
    )
    rng = np.random.default_rng(1)
    ti = np.arange(0, 40, 1 / 400)
    tm = np.arange(0, 40, 1 / 100)
    imu = pd.DataFrame(
        {
            "t": ti,
            **{c: rng.normal(size=ti.size) for c in ("ax", "ay", "gx", "gy", "gz")},
            "az": 9.81 + rng.normal(size=ti.size),
        }
    )
    mot = pd.DataFrame(
        {
            "t": tm,
            "current_left": 20 + rng.normal(size=tm.size),
            "current_right": 20 + rng.normal(size=tm.size),
            "speed_left": np.full(tm.size, 0.75),
            "speed_right": np.full(tm.size, 0.75),
        }
    )
    batch = extract_windows(imu, mot, cfg)
    assert "ctx_current_mean" in batch.columns
    ex = StreamingExtractor(cfg)
    rows = []
    for a in range(0, ti.size, 1000):
        rows += ex.push_imu(
            *(imu[c].to_numpy()[a : a + 1000] for c in ("t", "ax", "ay", "az", "gx", "gy", "gz"))
        )
        b = a // 4
        rows += ex.push_motors(*(mot[c].to_numpy()[b : b + 250] for c in mot.columns))
    rows += ex.flush()
    stream = pd.DataFrame(rows)
    assert len(stream) == len(batch)
    np.testing.assert_array_equal(
        stream["ctx_current_mean"].to_numpy(), batch["ctx_current_mean"].to_numpy()
    )


@pytest.mark.parametrize("k", [1, 2, 3, 7])
def test_context_length_is_recovered_from_the_table(k):
    rng = np.random.default_rng(k)
    n = 60
    df = pd.DataFrame(
        {
            "recording": np.repeat(["a", "b", "c"], n // 3),
            "t_start": np.tile(np.arange(n // 3, dtype=float), 3),
            "valid": rng.random(n) > 0.05,
            "x": rng.normal(size=n),
            "y": rng.normal(size=n),
        }
    )
    out = add_causal_context(df, columns=["x", "y"], windows=k)
    assert infer_context_windows(out) == k
    # shuffled rows, and windows dropped after extraction (invalid ones): still k
    kept = out[out["valid"]].sample(frac=1.0, random_state=0)
    assert infer_context_windows(kept) == k
    assert infer_context_windows(df) == 0  # no context column
    out["ctx_x"] = rng.normal(size=n)
    out["ctx_y"] = rng.normal(size=n)
    assert infer_context_windows(out) is None  # no causal mean explains them
