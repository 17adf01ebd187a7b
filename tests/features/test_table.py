"""The feature-table column contract."""

from __future__ import annotations

import pandas as pd
import pytest

from tracksense.errors import FeatureError
from tracksense.features.table import (
    CONTRACT_COLUMNS,
    FEATURE_COLUMNS,
    META_COLUMNS,
    PAPER_FEATURES,
    rows_to_frame,
    validate_table,
)

CORE = [
    "recording",
    "label",
    "t_start",
    "t_end",
    "maneuver",
    "valid",
    "current_mean",
    "current_std",
    "current_psd_db",
    "equivalent_track",
    "equivalent_track_var",
    "mu_r",
    "acc_h1_hz",
    "acc_h1_db",
    "acc_h3_hz",
    "acc_h3_db",
    "acc_h5_hz",
    "acc_h5_db",
    "acc_h7_hz",
    "acc_h7_db",
]
REQUIRED = [
    "speed_mean",
    "yaw_rate_mean",
    "yaw_rate_abs_mean",
    "dv_mean",
    "pitch_mean",
    "roll_mean",
    "acc_x_mean",
    "current_rms",
    "current_peak_rate",
    "current_peak_height",
    "current_crest",
    "current_skew",
    "current_kurtosis",
    "current_asym",
    "current_left_mean",
    "current_right_mean",
    "acc_z_std",
    "ax_std",
    "ay_std",
    "gx_std",
    "gy_std",
    "gz_std",
    "invalid_reason",
]


def test_contract_order_and_content() -> None:
    assert list(CONTRACT_COLUMNS[: len(CORE)]) == CORE
    assert len(set(CONTRACT_COLUMNS)) == len(CONTRACT_COLUMNS)
    assert set(REQUIRED) <= set(CONTRACT_COLUMNS)
    assert any(c.startswith("acc_bp_") and c.endswith("_db") for c in CONTRACT_COLUMNS)
    assert sum(c.startswith("imu_gz_bp_") for c in CONTRACT_COLUMNS) >= 4
    assert PAPER_FEATURES == ("equivalent_track", "current_mean", "acc_h1_db", "current_psd_db")
    assert set(PAPER_FEATURES) <= set(FEATURE_COLUMNS)
    assert not set(FEATURE_COLUMNS) & set(META_COLUMNS)
    assert "t_start" not in FEATURE_COLUMNS and "invalid_reason" not in FEATURE_COLUMNS


def test_empty_frame_keeps_columns_and_validates() -> None:
    df = rows_to_frame([])
    assert list(df.columns) == list(CONTRACT_COLUMNS) and len(df) == 0
    validate_table(df)
    assert all(pd.api.types.is_float_dtype(df[c]) for c in FEATURE_COLUMNS)


def test_validate_names_missing_columns() -> None:
    df = rows_to_frame([]).drop(columns=["mu_r", "acc_h1_db"])
    with pytest.raises(FeatureError, match="mu_r, acc_h1_db") as info:
        validate_table(df)
    assert "\n" not in str(info.value)
    with pytest.raises(FeatureError, match="list"):
        validate_table([1, 2])


def _settings(**kw):
    from tracksense.features.table import TableSettings

    base = {"window_s": 1.7, "hop_s": 0.85, "context_windows": 3, "vehicle": "husky"}
    return TableSettings(**(base | kw))


def test_settings_round_trip_through_parquet_and_row_selections(tmp_path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tracksense.features.table import (
        attach_settings,
        read_table_settings,
        settings_metadata,
        table_settings,
        table_windowing,
    )

    s = _settings(config_digest="abc", version="0.1.0")
    df = attach_settings(pd.DataFrame({"recording": ["a", "a"], "t_start": [0.0, 9.0]}), s)
    df["t_end"] = df["t_start"] + 1.7  # rows that would infer another hop and context
    kept = df[df["t_start"] > 1].reset_index(drop=True).drop(columns=["recording"])
    assert table_settings(kept) == s
    assert table_windowing(kept) == {"window_s": 1.7, "hop_s": 0.85, "context_windows": 3}
    # rows whose windows are not the settings' length: refused, not read as 1.7 s
    with pytest.raises(FeatureError, match=r"has windows of \(t_end - t_start: 1 windows of 100 s"):
        table_windowing(kept.assign(t_end=kept["t_start"] + 100.0))
    arrow = pa.Table.from_pandas(df, preserve_index=False)
    path = tmp_path / "t.parquet"
    pq.write_table(arrow.replace_schema_metadata(settings_metadata(s)), path)
    assert read_table_settings(path) == s
    assert read_table_settings(tmp_path / "t.csv") is None  # CSV carries none
    pq.write_table(arrow.replace_schema_metadata({b"tracksense": b"{not json"}), path)
    with pytest.raises(FeatureError, match="not JSON"):
        read_table_settings(path)


def test_settings_refuse_bad_values_and_mixed_windowing() -> None:
    from tracksense.features.table import TableSettings, merge_settings

    with pytest.raises(FeatureError, match="window_s must be > 0"):
        TableSettings.from_dict({"window_s": 0, "hop_s": 1, "context_windows": 0})
    with pytest.raises(FeatureError, match="malformed"):
        TableSettings.from_dict({"window_s": 1.0})
    a, b = _settings(config_digest="d1"), _settings(vehicle="other", config_digest="d2")
    merged = merge_settings([a, b])
    assert merged.vehicle == "husky, other" and merged.config_digest == "d1, d2"
    assert merge_settings([a, None]) is None
    with pytest.raises(FeatureError, match=r"windowed differently: r1 1\.7 s") as info:
        merge_settings([a, _settings(window_s=10.0)], ["r1", "r2"])
    assert "\n" not in str(info.value)
