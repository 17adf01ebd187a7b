"""The simulator sinks and shears the ground over ``tracks.ground_length_m``, as the physics
bank models it: a vehicle on short tyre patches compacts soft soil more than one on a
track as long as its wheelbase."""

from __future__ import annotations

import dataclasses

from tracksense.config import load_vehicle_config
from tracksense.pipeline.simulate.dynamics import simulate_run


def _mu_ground(config, terrain: str) -> float:
    run = simulate_run(config, terrain, 20.0, seed=5)
    return float(run.params["true_mu_ground"][terrain])


def test_short_ground_contact_compacts_soft_soil_more() -> None:
    track = load_vehicle_config()
    assert track.tracks.ground_contact_length_m is None  # the bundled track: unchanged
    patches = dataclasses.replace(
        track, tracks=dataclasses.replace(track.tracks, ground_contact_length_m=0.15)
    )
    # Bekker: at one load, sinkage and compaction grow as the contact shortens
    assert _mu_ground(patches, "mud") > _mu_ground(track, "mud") + 0.001  # mm of sinkage at 40 kg
    # a rigid surface does not compact: the same resistance either way
    assert abs(_mu_ground(patches, "asphalt") - _mu_ground(track, "asphalt")) < 1e-3
