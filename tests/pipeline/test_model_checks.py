"""pipeline.model_checks: a model that does not fit the run is refused in one line."""

from __future__ import annotations

import pytest

from tracksense.config import load_vehicle_config
from tracksense.errors import FeatureError
from tracksense.features.context import PREFIX
from tracksense.pipeline.model_checks import check_features, check_windowing, uses_context


@pytest.fixture(scope="module")
def config():
    return load_vehicle_config()


def test_unknown_features_are_named(config):
    with pytest.raises(FeatureError, match="nope_a, nope_b") as info:
        check_features(["current_mean", "nope_a", "nope_b"], config)
    assert "\n" not in str(info.value)
    check_features(["current_mean", "acc_h1_db"], config)


def test_window_length_must_match_and_hop_only_with_context(config):
    plain = ["current_mean"]
    with pytest.raises(FeatureError, match="--window 10"):
        check_windowing(plain, config, {"window_s": 10.0}, window_s=5.0, hop_s=5.0)
    # another hop changes nothing for a model without context columns
    check_windowing(plain, config, {"window_s": 10.0, "hop_s": 5.0}, window_s=10.0, hop_s=2.0)
    ctx = [f"{PREFIX}current_mean"]
    assert uses_context(ctx) and not uses_context(plain)
    with pytest.raises(FeatureError, match="--hop 5"):
        check_windowing(ctx, config, {"window_s": 10.0, "hop_s": 5.0}, window_s=10.0, hop_s=2.0)


def test_a_husky_context_model_on_maxxii_names_the_vehicles_first(config):
    """The QA case: a Husky/BorealTC 1.7 s model with ctx_ columns on a maXXII run."""
    from tracksense.features.table import TableSettings
    from tracksense.pipeline.model_checks import check_model

    husky = load_vehicle_config("husky")
    trained = TableSettings.of_extraction(husky, 1.7, 1.7)
    features = ["current_mean", f"{PREFIX}current_mean"]
    with pytest.raises(FeatureError) as info:
        check_model(features, config, {"window_s": 1.7, "hop_s": 1.7}, trained,
                    window_s=10.0, hop_s=5.0)  # fmt: skip
    line = str(info.value)
    assert (
        line.startswith(
            f"the model was trained on vehicle {husky.name!r} with 1.7 s windows, this run is "
            f"vehicle {config.name!r} with 10 s windows: use a model trained on {config.name}"
        )
        and "\n" not in line
    )
