"""``tracksense simulate`` writes a run id as the recorder does: derived from the run's
inputs, so a seed still gives identical bytes, and another seed another id."""

from __future__ import annotations

import re

from tracksense.config import load_vehicle_config
from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.writer import META_RUN_ID
from tracksense.pipeline.runs import recording_meta, split_of
from tracksense.pipeline.simulate.run import simulate_recording


def test_simulated_runs_carry_a_run_id(tmp_path) -> None:
    vehicle = load_vehicle_config()
    a = simulate_recording(vehicle, "mud", 2.0, tmp_path / "a.mcap", seed=3)
    b = simulate_recording(vehicle, "mud", 2.0, tmp_path / "b.mcap", seed=3)
    c = simulate_recording(vehicle, "mud", 2.0, tmp_path / "c.mcap", seed=4)
    ids = [read_recording(p).metadata[META_RUN_ID] for p in (a, b, c)]
    assert all(re.fullmatch(r"[0-9a-f]{32}", i) for i in ids)
    assert ids[0] == ids[1] != ids[2]
    assert split_of(recording_meta(a)) == (ids[0], None)  # as extract reads it
