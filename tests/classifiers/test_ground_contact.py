"""Wheels bear on the ground in short tyre patches, not over the wheelbase: the soil's shear,
sinkage and cohesion area use ``tracks.ground_length_m``, the turning arm the wheelbase."""

from __future__ import annotations

import dataclasses

import numpy as np

from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.soil_priors import literature_hypotheses
from tracksense.config import load_vehicle_config


def _soil() -> tm.Hypothesis:
    # the most cohesive soil of the bank (a cohesionless sand shows no area)
    return max((h for h in literature_hypotheses("wheeled") if h.kind == "soil"),
               key=lambda h: h.params["c"])  # fmt: skip


def _inputs() -> dict[str, np.ndarray]:
    one = np.ones(1)
    return {
        "speed_mean": 0.5 * one, "yaw_rate_abs_mean": 0.0 * one, "pitch_mean": 0.0 * one,
        "roll_mean": 0.0 * one, "acc_x_mean": 0.0 * one,
    }  # fmt: skip


def test_a_track_bears_over_its_contact_length() -> None:
    tracked = load_vehicle_config()
    assert tracked.tracks.ground_contact_length_m is None
    assert tracked.tracks.ground_length_m == tracked.tracks.contact_length_m


def test_wheels_take_the_cohesion_over_their_patches_and_turn_on_the_wheelbase() -> None:
    husky = load_vehicle_config("husky")
    t = husky.tracks
    assert t.ground_length_m < t.contact_length_m  # two patches, shorter than the wheelbase
    # over the wheelbase, as before the patches were told apart
    spread = dataclasses.replace(husky, tracks=dataclasses.replace(t, ground_contact_length_m=None))
    h = _soil()
    dp_patch, _ = tm.traversability(h, _inputs(), husky)
    dp_spread, _ = tm.traversability(h, _inputs(), spread)
    W = husky.vehicle.mass_kg * tm.G
    # DP/W's cohesion term A c / W, A = 2 b L: the difference is the area left out
    cohesion = 2 * t.width_m * (t.contact_length_m - t.ground_length_m) * h.params["c"] * 1e3 / W
    rho = tm.ground_resistance(h, np.array([W]), husky) - tm.ground_resistance(
        h, np.array([W]), spread
    )
    assert np.isclose(float(dp_spread[0] - dp_patch[0]), cohesion + float(rho[0]), rtol=1e-9)
    assert cohesion > 0.1  # the wheelbase overstated DP/W by more than 0.1 of the weight
    # the turning arm still spans the wheelbase
    assert tm.turning_arm(husky) == tm.turning_arm(spread) == t.contact_length_m / 2
