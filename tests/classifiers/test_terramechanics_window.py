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
- ``SPLIT_NODES = 1`` -> test_a_mixed_windows_unknown_split_widens_its_prediction fails.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_physics import BANK, VEHICLE, inputs

from tracksense.classifiers import terramechanics as tm
from tracksense.config import load_vehicle_config
from tracksense.plausibility import no_load_speed_m_s, traction_current_limit_a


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


HUSKY = load_vehicle_config(Path(__file__).resolve().parents[2] / "tracksense/vehicles/husky.toml")


def steady(h, U, vehicle, gear=None):
    """The steady motion of the windows of ``U`` (one kind each): body speed, B_s, current."""
    x = tm.operating_inputs(U, vehicle)
    out = tm._steady(
        h, x, x["V"], x["w"], vehicle, gear or tm.RunningGear(), ("sinkage", "thrust", "turning")
    )
    return out["v_g"], out["d_s"] / np.where(x["w"] > 0, x["w"], np.nan), out["current"]


@pytest.mark.parametrize(
    ("vehicle", "terrain", "V", "w", "pitch", "payload"),
    [
        ("maxxii", "mud", 0.5, 0.0, 0.25, 40.0),  # slip 0.95 on the grade
        ("maxxii", "mud", 0.5, 0.0, 0.3, 40.0),
        ("husky", "gravel", 0.4, 0.3, 0.0, 0.0),  # pivot: the turning moment beats the thrust
        ("husky", "mud", 0.4, 0.3, 0.0, 0.0),
        ("husky", "snow", 0.4, 0.0, 0.0, 0.0),
    ],
)
def test_a_track_slipping_beyond_half_keeps_a_physical_prediction(
    vehicle, terrain, V, w, pitch, payload
):
    """Slip > 0.5 (mud up a grade with a payload on the maXXII; the Husky's pivots on gravel
    and mud, its straights on snow): the body speed stays in [0, V], the sprockets within
    the motors' no-load speed, B_s finite and below that speed's reach, and the current
    below what the drive can carry (plausibility.py). Mutations (2026-12-17): the old fixed
    point ``v_g = v_g - (mean(s) - V)``, 2 steps, in place of ``_body_speed`` fails both
    maXXII mud cases (body -0.11 m/s) and the Husky snow straight (1.2 m/s > V = 0.4);
    dropping the no-load clip of the sprocket speeds fails the Husky pivots (B_s 11.4 m)."""
    veh = VEHICLE if vehicle == "maxxii" else HUSKY
    U = inputs(V, w, pitch=pitch, f_x=tm.G * np.sin(pitch), payload=payload)
    v_g, B_s, current = steady(BANK[terrain], U, veh)
    assert 0.0 <= v_g[0] <= V
    assert np.isfinite(current[0]) and 0.0 < current[0] < traction_current_limit_a(veh)
    if w:
        assert np.isfinite(B_s[0])
        assert veh.vehicle.gauge_m <= B_s[0] <= 2.0 * no_load_speed_m_s(veh) / w
    out = tm.forward(BANK[terrain], shares(U, float(w > 0), float(w == 0)), veh)
    assert all(np.isfinite(out[c][0][0]) for c in ("mu_r", "current_mean"))


def test_backing_up_a_grade_is_climbing_it():
    """Reverse driving: nose down (pitch < 0) at a negative speed climbs the grade the nose
    points away from; grade and acceleration take the travel's sign, so it costs what the
    same climb forward costs (and backing down costs what driving down does)."""
    h, gear = BANK["gravel"], tm.RunningGear()
    for pitch in (0.1, -0.1):
        ahead = inputs(0.4, 0.0, pitch=pitch, f_x=tm.G * np.sin(pitch))
        back = inputs(-0.4, 0.0, pitch=-pitch, f_x=-tm.G * np.sin(pitch))
        a, b = tm.forward(h, ahead, VEHICLE, gear), tm.forward(h, back, VEHICLE, gear)
        for c in ("mu_r", "current_mean"):
            assert b[c][0][0] == pytest.approx(a[c][0][0], rel=1e-9)
    up = tm.forward(h, inputs(-0.4, 0.0, pitch=-0.1, f_x=-tm.G * np.sin(0.1)), VEHICLE, gear)
    down = tm.forward(h, inputs(-0.4, 0.0, pitch=0.1, f_x=tm.G * np.sin(0.1)), VEHICLE, gear)
    assert up["current_mean"][0][0] > down["current_mean"][0][0]
