"""replay streams the recording as extract does: damaged chunks, far-future stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from recording_factory import HALF_S, T0, chunk_offsets, flip, twenty_chunks, write_blocks

W, H = 1.0, 0.5


@pytest.fixture(scope="module")
def model(vehicle, tmp_path_factory):
    """A small gbm fitted on windows of two labelled synthetic recordings."""
    from threadpoolctl import threadpool_limits

    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.extract_recording import extract_recording

    folder = tmp_path_factory.mktemp("train")
    tables = []
    for i, label in enumerate(("mud", "sand")):
        path = folder / f"{label}.mcap"
        write_blocks(path, vehicle, [T0 + (b + 40 * i) * HALF_S for b in range(12)], label=label)
        tables.append(extract_recording(path, window_s=W, hop_s=H))
    table = pd.concat(tables, ignore_index=True)
    table = table[table["valid"]].reset_index(drop=True)
    cols = [c for c in FEATURE_COLUMNS if np.isfinite(table[c].to_numpy(float)).any()]
    with threadpool_limits(1):
        return GradientBoostingReference(features=cols, max_iter=5).fit(table, table["label"])


def _replay_rows(path: Path, model) -> tuple[pd.DataFrame, list]:
    from tracksense.features.table import rows_to_frame
    from tracksense.pipeline.replay import replay_recording

    rows: list[dict] = []
    decisions = replay_recording(path, model, window_s=W, hop_s=H, on_row=rows.append)
    return rows_to_frame(rows), decisions


def _same_rows(replayed: pd.DataFrame, path: Path) -> None:
    from tracksense.features.labels import LABEL_COLUMNS
    from tracksense.pipeline.extract_recording import extract_recording

    offline = extract_recording(path, window_s=W, hop_s=H)
    # the label columns come from the label messages (offline), not from the windows
    cols = [c for c in offline.columns if c not in ("recording", "label", *LABEL_COLUMNS)]
    pd.testing.assert_frame_equal(
        replayed[cols].reset_index(drop=True), offline[cols].reset_index(drop=True)
    )


def test_replay_skips_a_damaged_chunk_as_extract_does(tmp_path: Path, vehicle, model):
    path = tmp_path / "damaged.mcap"
    twenty_chunks(path, vehicle)
    start, length = chunk_offsets(path)[2]
    flip(path, start + length // 2)
    rows, decisions = _replay_rows(path, model)
    _same_rows(rows, path)
    assert len(decisions) == len(rows) >= 0.95 * 39  # 39 windows of 1 s every 0.5 s in 20 s
    assert not rows[(rows["t_start"] > 1.0) & (rows["t_start"] < 3.0)]["valid"].all()


def test_replay_of_a_far_future_block_follows_the_data(tmp_path: Path, vehicle, model):
    import tracemalloc

    path = tmp_path / "future.mcap"
    years30 = 30 * 365 * 86400 * 10**9
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(8)] + [T0 + years30])
    tracemalloc.start()
    try:
        rows, decisions = _replay_rows(path, model)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    _same_rows(rows, path)
    assert 7 <= len(decisions) <= 11 and rows["t_start"].max() > 9e8
    assert peak < 64 * 2**20  # pieces of hop / 50 over the span alone would be 3.8e10


def test_raw_replay_in_blocks_equals_frame_by_frame(tmp_path: Path, vehicle, model, monkeypatch):
    """The raw frames decoded in blocks (numpy) give the decisions and rows of the frames fed
    one by one through the StreamLogger: in recorded order (the path once a stream steps
    back) and through the acquisition engine (the --realtime path, paced at 100x)."""
    import dataclasses

    from tracksense.pipeline import replay
    from tracksense.pipeline.simulate.run import simulate_recording

    path = simulate_recording(
        vehicle, [("gravel", 12.0), ("mud", 12.0)], 24.0, tmp_path / "run.mcap", seed=3
    )
    # timing, and the latency bookkeeping of how the data came (blocks or frames)
    timing = {"compute_s", "compute_cpu_s", "features_s", "features_cpu_s"}
    timing |= {"closed_ns", "pushed_wall_ns"}

    def run(**options) -> tuple[list, list]:
        rows: list[dict] = []
        got = replay.replay_recording(
            path, model, window_s=W, hop_s=H, on_row=rows.append, **options
        )
        kept = [{k: v for k, v in dataclasses.asdict(d).items() if k not in timing} for d in got]
        return kept, rows

    blocks, block_rows = run()
    engine, engine_rows = run(realtime=True, speed=100.0)
    monkeypatch.setattr(replay._RawBatch, "add", lambda self, can, serial: False)
    frames, frame_rows = run()
    assert len(blocks) >= 40 and sum(d["valid"] for d in blocks) >= 30
    assert repr(blocks) == repr(frames)  # repr: NaN equals NaN
    assert repr(block_rows) == repr(frame_rows)
    assert repr(blocks) == repr(engine) and repr(block_rows) == repr(engine_rows)


def test_replay_of_a_recording_shorter_than_a_window_is_refused_as_extract_does(
    tmp_path: Path, vehicle, model
):
    from tracksense.errors import TracksenseError
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.replay import replay_recording

    path = tmp_path / "short.mcap"
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(3)])  # 1.5 s < 2 s windows
    with pytest.raises(TracksenseError, match=r"short.mcap: 0 windows: 1\.500 s of data, shorter"):
        replay_recording(path, model, window_s=2.0, hop_s=1.0)
    assert main(["extract", str(path), "-o", str(tmp_path / "f.csv"), "--window", "2"]) == 1


def test_a_model_of_another_vehicle_is_named_before_its_windowing(tmp_path: Path, vehicle, model):
    """A maXXII model with 1 s windows replayed as a Husky run (its 1.7 s default windows):
    the line names both vehicles and windowings first, then the first check that failed."""
    from tracksense.config import load_vehicle_config
    from tracksense.errors import FeatureError
    from tracksense.features.table import TableSettings
    from tracksense.pipeline.replay import replay_recording

    husky = load_vehicle_config("husky")
    path = tmp_path / "run.mcap"
    twenty_chunks(path, vehicle)
    settings = TableSettings.of_extraction(vehicle, W, H)
    with pytest.raises(FeatureError) as err:
        replay_recording(
            path, model, config=husky, trained_settings=settings,
            trained_windowing={"window_s": W, "hop_s": H},
        )  # fmt: skip
    line = str(err.value)
    assert line.startswith(
        f"the model was trained on vehicle {vehicle.name!r} with {W:g} s windows, this run is "
        f"vehicle {husky.name!r} with {husky.features.window_s:g} s windows"
    ), line
    assert "first difference: the model was trained on a window of" in line
    # the same vehicle: the windowing alone, as before
    with pytest.raises(FeatureError, match=r"^the model was trained on a window of 1 s"):
        replay_recording(
            path, model, trained_settings=settings, window_s=2.0,
            trained_windowing={"window_s": W, "hop_s": H},
        )  # fmt: skip


def test_replay_rate_warnings_name_the_file(tmp_path: Path, vehicle, model, caplog):
    """Replayed as a Husky run (nominal rates far below the recorded 400/100 Hz)."""
    import logging

    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.replay import replay_recording

    path = tmp_path / "rates.mcap"
    twenty_chunks(path, vehicle)
    with caplog.at_level(logging.WARNING):
        replay_recording(path, model, config=load_vehicle_config("husky"), window_s=W, hop_s=H)
    lines = [r.getMessage() for r in caplog.records if "stream measured at" in r.getMessage()]
    assert lines and all(line.startswith(f"{path}: ") for line in lines), lines


def test_another_vehicles_config_is_named_and_raw_frames_it_cannot_decode_refused(
    tmp_path: Path, vehicle, model, caplog
):
    """QA res 8: --config of another vehicle warns as extract does; one whose DBC roles
    cannot decode the raw frames is refused up front, naming the way out."""
    import logging
    import shutil

    from tracksense.config import load_vehicle_config
    from tracksense.errors import TracksenseError
    from tracksense.pipeline.replay import replay_recording

    husky = load_vehicle_config("husky")
    path = tmp_path / "rates.mcap"
    twenty_chunks(path, vehicle)  # decoded streams only
    with caplog.at_level(logging.WARNING):
        replay_recording(path, model, config=husky, window_s=W, hop_s=H)
    other = [r.getMessage() for r in caplog.records if "recorded with vehicle" in r.getMessage()]
    assert len(other) == 1 and f"replayed with --config vehicle {husky.name!r}" in other[0]
    raw = tmp_path / "raw.mcap"  # the repository's sample run: raw CAN + serial kept
    shutil.copy(Path(__file__).resolve().parents[2] / "recordings" / "asphalt.mcap", raw)
    with pytest.raises(TracksenseError, match=r"cannot decode this recording's raw CAN frames"):
        replay_recording(raw, model, config=husky, window_s=W, hop_s=H, source="raw")
