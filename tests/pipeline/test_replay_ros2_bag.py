"""replay reads a ROS 2 bag in MCAP storage in place, as extract does; a bag folder is
refused in one line that says how to import it (extract's own refusal)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tracksense.config import load_vehicle_config
from tracksense.errors import TracksenseError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bag_factory import bag_from_recording

pytest.importorskip("rosbags")
DURATION_S = 25.0  # 4 windows of the bundled vehicle (10 s, hop 5 s)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tracksense.pipeline.simulate.run import simulate_recording

    folder = tmp_path_factory.mktemp("bag")
    sim = simulate_recording(load_vehicle_config(), "gravel", DURATION_S, folder / "g.mcap", seed=5)
    return bag_from_recording(sim, folder / "g_bag", kind="mcap")


@pytest.fixture(scope="module")
def model(bag: Path):
    from threadpoolctl import threadpool_limits

    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.extract_recording import extract_recording

    table = extract_recording(next(bag.glob("*.mcap")), config=load_vehicle_config())
    table = pd.concat([table.assign(label="gravel"), table.assign(label="sand")])
    cols = [c for c in FEATURE_COLUMNS if np.isfinite(table[c].to_numpy(float)).any()]
    with threadpool_limits(1):
        return GradientBoostingReference(features=cols, max_iter=3).fit(table, table["label"])


def test_replay_of_a_ros2_mcap_bag_gives_extracts_rows(bag: Path, model) -> None:
    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline.extract_recording import extract_recording
    from tracksense.pipeline.replay import replay_recording

    path = next(bag.glob("*.mcap"))
    config = load_vehicle_config()
    rows: list[dict] = []
    decisions = replay_recording(path, model, config=config, on_row=rows.append)
    replayed = rows_to_frame(rows)
    offline = extract_recording(path, config=config)
    assert len(decisions) == len(replayed) == len(offline) >= 3
    feats = list(model.features)
    np.testing.assert_allclose(
        replayed[feats].to_numpy(float), offline[feats].to_numpy(float), rtol=1e-9, atol=1e-12
    )
    assert replayed["valid"].tolist() == offline["valid"].tolist()


def test_replay_of_a_bag_folder_says_to_import_it(bag: Path, model) -> None:
    from tracksense.pipeline.replay import replay_paths

    with pytest.raises(TracksenseError, match="ROS 2 bag folder; run `tracksense import"):
        replay_paths(bag)


def test_replay_of_a_bag_refuses_raw_source(bag: Path, model) -> None:
    from tracksense.pipeline.replay import replay_recording

    with pytest.raises(TracksenseError, match="no raw CAN"):
        replay_recording(next(bag.glob("*.mcap")), model, source="raw")
