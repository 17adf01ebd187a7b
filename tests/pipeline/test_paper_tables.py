"""The extractor, run on simulated recordings, reproduces Tables 1, 2 and 4 of the paper."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tracksense.pipeline.extract_recording import extract_recording
from tracksense.pipeline.simulate.run import simulate_recording

# Runs differ (payload, battery, tension, moisture): B_s spreads by ~0.1 m on mud, so the
# table means need several runs, as the paper's 100 campaigns did.
RUNS = 6
TABLE1_BS = {"sand": 1.269, "gravel": 1.252, "mud": 1.329, "asphalt": 1.159}
TABLE2_CURRENT = {"sand": 26.17, "gravel": 21.77, "mud": 24.01, "asphalt": 21.23}
TABLE4_HZ = {
    "sand": (10.6, 30.06, 50.05, 70.04),
    "gravel": (9.997, 29.99, 49.98, 69.98),
    "mud": (7.316, 29.89, 49.87, 69.85),
    "asphalt": (10.29, 29.74, 49.72, 70.29),
}


@pytest.fixture(scope="module")
def tables(tmp_path_factory, vehicle) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("paper")
    frames = []
    for k, terrain in enumerate(TABLE1_BS):
        for seed in range(RUNS):
            path = simulate_recording(
                vehicle,
                terrain,
                56.0,
                out / f"{terrain}_{seed}.mcap",
                seed=500 + 10 * k + seed,
                keep_raw=False,
            )
            frames.append(extract_recording(path))
    return pd.concat(frames, ignore_index=True)


@pytest.mark.parametrize("terrain", list(TABLE2_CURRENT))
def test_mean_straight_current_within_5_percent_of_table_2(tables, terrain):
    rows = tables[(tables.label == terrain) & (tables.maneuver == "straight") & tables.valid]
    steady = rows[(rows.speed_mean - 0.75).abs() < 0.03]
    assert len(steady) >= 5
    got = steady["current_mean"].mean()
    assert got == pytest.approx(TABLE2_CURRENT[terrain], rel=0.05)


@pytest.mark.parametrize("terrain", list(TABLE1_BS))
def test_equivalent_track_within_3_percent_of_table_1(tables, terrain):
    rows = tables[(tables.label == terrain) & tables.equivalent_track.notna()]
    assert len(rows) >= 3
    # Table 1 gives means over the campaign
    assert rows["equivalent_track"].mean() == pytest.approx(TABLE1_BS[terrain], rel=0.03)


@pytest.mark.parametrize("terrain", list(TABLE4_HZ))
def test_harmonic_frequencies_within_half_hertz_of_table_4(tables, terrain):
    rows = tables[(tables.label == terrain) & (tables.maneuver == "straight") & tables.valid]
    steady = rows[(rows.speed_mean - 0.75).abs() < 0.03]
    got = [float(np.nanmedian(steady[f"acc_h{k}_hz"])) for k in (1, 3, 5, 7)]
    np.testing.assert_allclose(got, TABLE4_HZ[terrain], atol=0.5)
