"""The forward model of a window as the features measure it: its speed from the encoders (the
tracks', not the body's), its mean current over all its samples (stops included), and the
speeds of its turns and straights, which the window's means leave unknown.

Mutation checks (replace the line in classifiers/terramechanics.py, run this file, restore;
measured 2026-12-17):
- ``_GROUND_STEPS = 1`` (the encoders' speed taken as the body's) ->
  test_encoder_speed_is_the_tracks_not_the_bodys fails;
- in ``forward``'s ``channels`` the current ``share * turn + (1 - share) * straight`` (the
  stops drawing the straights' current, as before), or ``held = rest * 0.0`` (no holding
  current on a grade) -> test_a_windows_stops_draw_no_current fails;
- ``SPLIT_NODES = 1`` -> test_a_mixed_windows_unknown_split_widens_its_prediction fails;
- the earlier body-speed update ``v_g - (s_bar - V)`` without the slip limits, or the
  resistance's direction recomputed at every step -> test_a_slip_the_soil_cannot_carry_
  saturates_instead_of_diverging fails;
- ``ahead = 1.0`` in ``operating_inputs`` -> test_backing_up_a_slope_climbs_it fails.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import BANK, VEHICLE, inputs

from tracksense.classifiers import terramechanics as tm
from tracksense.config import load_vehicle_config
from tracksense.plausibility import no_load_speed_m_s


def shares(U, turn, straight):
    n = len(U["speed_mean"])
    return {**U, "turning_fraction": np.full(n, turn), "straight_fraction": np.full(n, straight)}


def test_encoder_speed_is_the_tracks_not_the_bodys():
    """speed_mean is the encoders' mean track speed: on sand with a payload the tracks slip
    ~7 % in a straight, the body moves slower, and the internal resistance f1 v is paid at
    the track speed measured, not at it over (1 - i)."""
    h = BANK["sand"]
    gear = tm.RunningGear(f0=0.0, f1=0.3)
    d = VEHICLE.drivetrain
    V, payload = 0.5, 20.0
    W_s = (VEHICLE.vehicle.mass_kg + payload) * tm.G / 2
    rho = tm.ground_resistance(h, np.array([2 * W_s]), VEHICLE)[0]
    per_newton = d.sprocket_radius_m / (d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a)
    expected = d.no_load_current_a + per_newton * W_s * (rho + gear.f1 * V)
    got = tm.forward(h, inputs(V, 0.0, payload=payload), VEHICLE, gear)["current_mean"][0][0]
    assert got == pytest.approx(expected, abs=0.02)


def test_a_windows_stops_draw_no_current():
    """A window stopped for 40 % of its time draws, on level ground, 60 % of the current of
    the same straight driven all the time (the motors turn nothing at a stop)."""
    h, gear = BANK["gravel"], tm.RunningGear()
    full = tm.forward(h, shares(inputs(0.5, 0.0), 0.0, 1.0), VEHICLE, gear)["current_mean"][0]
    part = tm.forward(h, shares(inputs(0.3, 0.0), 0.0, 0.6), VEHICLE, gear)["current_mean"][0]
    assert part[0] == pytest.approx(0.6 * full[0], rel=1e-6)
    # on a grade the stopped motors hold it: more than nothing
    up = shares(inputs(0.3, 0.0, pitch=0.1, f_x=tm.G * np.sin(0.1)), 0.0, 0.6)
    hill = shares(inputs(0.5, 0.0, pitch=0.1, f_x=tm.G * np.sin(0.1)), 0.0, 1.0)
    held = tm.forward(h, up, VEHICLE, gear)["current_mean"][0][0]
    assert held > 0.6 * tm.forward(h, hill, VEHICLE, gear)["current_mean"][0][0]


def test_split_speeds_keep_the_windows_mean_speed_inside_the_motors_limit():
    """Each node's straight and turn speeds give the window's mean speed back, are >= 0,
    keep every track under the motors' no-load speed; a window of one kind has one node
    value (its speed over its moving share)."""
    U = shares(inputs([0.4, 0.4, 0.3], [0.2, 0.0, 0.5]), 0.5, 0.45)
    U["turning_fraction"] = np.array([0.5, 0.0, 1.0])
    U["straight_fraction"] = np.array([0.45, 0.9, 0.0])
    x = tm.operating_inputs(U, VEHICLE)
    w_t = np.where(x["turn_share"] > 0.05, x["w"] / np.maximum(x["turn_share"], 0.05), x["w"])
    nodes = tm.split_speeds(x, w_t, VEHICLE)
    assert len(nodes) == tm.SPLIT_NODES
    v_max = no_load_speed_m_s(VEHICLE)
    half_b = VEHICLE.vehicle.gauge_m / 2
    for v_s, v_t in nodes:
        mean = x["straight_share"][0] * v_s[0] + x["turn_share"][0] * v_t[0]
        assert mean == pytest.approx(0.4, rel=1e-9)
        assert 0 <= v_s[0] <= v_max and v_t[0] >= 0 and v_t[0] + w_t[0] * half_b <= v_max + 1e-9
        assert v_s[1] == pytest.approx(0.4 / 0.9) and v_t[2] == pytest.approx(0.3)
    assert len({round(float(v_s[0]), 6) for v_s, _ in nodes}) == tm.SPLIT_NODES


def test_a_mixed_windows_unknown_split_widens_its_prediction():
    """A window half straight, half turning: its current and equivalent track carry the
    spread of the unknown split on top of the hypothesis's own; a pure turn does not."""
    h = BANK["mud"]
    mixed = shares(inputs(0.3, 0.25), 0.5, 0.5)
    pivot = shares(inputs(0.1, 0.5), 1.0, 0.0)
    own = {c: blend for c, blend in zip(tm.CHANNELS, h.sigma, strict=True)}
    got = tm.forward(h, mixed, VEHICLE)
    pure = tm.forward(h, pivot, VEHICLE)
    assert got["current_mean"][1][0] > 1.05 * pure["current_mean"][1][0]
    assert np.isfinite(got["equivalent_track"][0][0])
    assert pure["current_mean"][1][0] == pytest.approx(h.sigma_turn[1] ** 2 if h.sigma_turn
                                                       else own["current_mean"] ** 2)  # fmt: skip


HUSKY = load_vehicle_config(resources.files("tracksense") / "vehicles" / "husky.toml")


@pytest.mark.parametrize(
    ("vehicle", "name", "U"),
    [  # mud, 40 kg up a 0.25 rad grade: slip beyond 0.5 on the maXXII
        (VEHICLE, "mud", inputs(0.5, 0.0, pitch=0.25, f_x=tm.G * np.sin(0.25), payload=40.0)),
        (HUSKY, "gravel", inputs(0.4, 0.3)),  # a wheeled turn: the moment beats the thrust
        (HUSKY, "mud", inputs(0.02, 0.8)),  # a pivot
        (HUSKY, "snow", inputs(0.4, 0.0)),  # a straight the snow cannot carry
    ],
)
def test_a_slip_the_soil_cannot_carry_saturates_instead_of_diverging(vehicle, name, U, monkeypatch):
    """Where the thrust law needs more than the soil gives, the tracks spin at most
    1 / (1 - MAX_SLIP) faster than the ground: B_s stays within that of the gauge, the
    current finite, and the solve has converged (3 steps give what 30 give)."""
    h, gear = BANK[name], tm.RunningGear()
    turn = float(U["yaw_rate_abs_mean"][0] > 0)
    U = shares(U, turn, 1.0 - turn)
    out = tm.forward(h, U, vehicle, gear)
    monkeypatch.setattr(tm, "_GROUND_STEPS", 30)
    ref = tm.forward(h, U, vehicle, gear)
    current = out["current_mean"][0][0]
    assert np.isfinite(current) and 0.0 < current < 60.0
    assert current == pytest.approx(ref["current_mean"][0][0], rel=0.02)
    B_s = out["equivalent_track"][0][0]
    if np.isfinite(B_s):
        assert B_s <= vehicle.vehicle.gauge_m / (1.0 - tm.MAX_SLIP) * 1.05
        assert B_s == pytest.approx(ref["equivalent_track"][0][0], rel=0.02)


def test_backing_up_a_slope_climbs_it():
    """Driving up a 0.1 rad grade and backing up it (nose down, speed < 0) draw the same
    current: grade and inertia act along the direction of travel."""
    h, gear = BANK["gravel"], tm.RunningGear()
    up = inputs(0.4, 0.0, pitch=0.1, f_x=tm.G * np.sin(0.1))
    back = inputs(-0.4, 0.0, pitch=-0.1, f_x=tm.G * np.sin(-0.1))
    down = inputs(0.4, 0.0, pitch=-0.1, f_x=tm.G * np.sin(-0.1))
    i_up, i_back, i_down = (
        tm.forward(h, U, VEHICLE, gear)["current_mean"][0][0] for U in (up, back, down)
    )
    assert i_back == pytest.approx(i_up, rel=1e-9)
    assert i_down < i_up - 2.0
