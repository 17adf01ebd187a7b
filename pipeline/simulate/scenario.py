"""Motion primitives and schedules of a simulated run.

A run is a list of :class:`Segment` (stop, straight, turn) rendered into command arrays at
the simulation rate. ``"paper"`` repeats the primitives of Galati & Reina 2019 (straight at
0.75 m/s, then a steady 45 deg/s turn, with stops between); ``"random"`` draws speeds, turn
rates, directions and durations, the way a free-driving campaign would.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from tracksense.errors import ConfigError

__all__ = [
    "PAPER_SPEED_M_S",
    "PAPER_TURN_RATE_RAD_S",
    "PHASE_CODES",
    "SCENARIOS",
    "Segment",
    "crossing_weights",
    "paper_schedule",
    "random_schedule",
    "render_schedule",
    "terrain_schedule",
]

PAPER_SPEED_M_S = 0.75  # straight-line primitive of the paper
PAPER_TURN_RATE_RAD_S = float(np.radians(45.0))  # steering primitive of the paper
PAPER_TURN_SPEED_M_S = 0.0  # the turn is made on the spot (track speeds +/- w B_s / 2)
PAPER_STRAIGHT_S = 40.0  # paper: 40 s straight runs, steady after 30 s
PAPER_TURN_S = 10.0  # paper: equivalent track over 10 s turns
PAPER_STOP_S = 2.0

STOP, STRAIGHT, TURN = "stop", "straight", "turn"
PHASE_CODES = {STOP: 0, STRAIGHT: 1, TURN: 2}
SCENARIOS = ("paper", "random")
# B_s / 2 of the seed-002 vehicle in a turn (~1.3 m / 2): turn rate from an outer track speed
_HALF_EQUIVALENT_TRACK_M = 0.65
_MAX_TURN_RATE = 0.9  # rad/s, the fastest turn of the default draws


@dataclass(frozen=True)
class Segment:
    """One motion primitive: ``speed`` mean track speed [m/s], ``yaw_rate`` [rad/s]."""

    kind: str
    duration_s: float
    speed: float = 0.0
    yaw_rate: float = 0.0


def paper_schedule(duration_s: float) -> list[Segment]:
    """Stop, straight 0.75 m/s, stop, 45 deg/s turn (alternating direction), ... to fill."""
    segments: list[Segment] = []
    t = 0.0
    direction = 1.0
    while t < duration_s:
        for seg in (
            Segment(STOP, PAPER_STOP_S),
            Segment(STRAIGHT, PAPER_STRAIGHT_S, PAPER_SPEED_M_S),
            Segment(STOP, PAPER_STOP_S),
            Segment(TURN, PAPER_TURN_S, PAPER_TURN_SPEED_M_S, direction * PAPER_TURN_RATE_RAD_S),
        ):
            segments.append(seg)
            t += seg.duration_s
        direction = -direction
    return segments


def random_schedule(
    duration_s: float,
    rng: np.random.Generator,
    *,
    speed_range: tuple[float, float] | None = None,
) -> list[Segment]:
    """Random straights, turns and stops.

    Default: straights at 0.3-0.8 m/s for 5-30 s, turns at 0.3-0.9 rad/s for 3-12 s.
    ``speed_range = (low, high)`` [m/s] draws instead the track speed of each primitive in
    that range: a straight's speed, and in a turn the outer track's ground speed
    ``|V| + |w_z| B_s / 2`` (the turn share ``|w_z| B_s / 2`` 50-100 % of it, at most
    0.9 rad/s as by default), so that an operating-point study can keep every track below
    or above a speed.
    """
    if speed_range is not None:
        lo, hi = (float(v) for v in speed_range)
        if not (0.0 < lo <= hi):
            raise ConfigError(f"speed_range = {speed_range!r}: need 0 < low <= high")
    segments: list[Segment] = [Segment(STOP, float(rng.uniform(0.5, 2.0)))]
    t = segments[0].duration_s
    while t < duration_s:
        pick = rng.uniform()
        if pick < 0.5:
            length = float(rng.uniform(5, 30))  # drawn first, as the default campaign's seeds
            v = rng.uniform(0.3, 0.8) if speed_range is None else rng.uniform(lo, hi)
            seg = Segment(STRAIGHT, length, float(v))
        elif pick < 0.85:
            if speed_range is None:  # draws in the order of the default campaign's seeds
                rate = float(rng.uniform(0.3, 0.9)) * float(rng.choice([-1.0, 1.0]))
                # keep the outer track below ~0.85 m/s: speed + |w| * (B_s / 2 ~ 0.7)
                speed = float(rng.uniform(0.0, max(0.0, min(0.3, 0.85 - 0.7 * abs(rate)))))
            else:
                sign = float(rng.choice([-1.0, 1.0]))
                outer = float(rng.uniform(lo, hi))
                share = float(rng.uniform(0.5, 1.0))
                # turns no faster than the default ones
                rate = sign * min(share * outer / _HALF_EQUIVALENT_TRACK_M, _MAX_TURN_RATE)
                speed = outer - abs(rate) * _HALF_EQUIVALENT_TRACK_M
            seg = Segment(TURN, float(rng.uniform(3, 12)), speed, rate)
        else:
            seg = Segment(STOP, float(rng.uniform(0.5, 3.0)))
        segments.append(seg)
        t += seg.duration_s
    return segments


def render_schedule(
    segments: Sequence[Segment], duration_s: float, *, fs: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]:
    """Command arrays at rate ``fs``: speed [m/s], yaw rate [rad/s], phase code (int8)."""
    n = round(duration_s * fs)
    speed = np.zeros(n)
    yaw = np.zeros(n)
    phase = np.zeros(n, dtype=np.int8)
    edges = np.round(np.cumsum([0.0, *[s.duration_s for s in segments]]) * fs).astype(int)
    for seg, a, b in zip(segments, edges[:-1], edges[1:], strict=True):
        a, b = min(a, n), min(b, n)
        speed[a:b] = seg.speed
        yaw[a:b] = seg.yaw_rate
        phase[a:b] = PHASE_CODES[seg.kind]
    return speed, yaw, phase


def terrain_schedule(
    terrain: str | Sequence[tuple[str, float]], duration_s: float, *, fs: float
) -> tuple[NDArray[np.int16], list[str]]:
    """Per-sample terrain index at rate ``fs`` and the list of names it indexes.

    A single name covers the run; a schedule [(name, seconds), ...] is laid end to end and
    its last terrain extends to ``duration_s``.
    """
    items = [(terrain, duration_s)] if isinstance(terrain, str) else list(terrain)
    if not items:
        raise ConfigError("terrain schedule is empty")
    names: list[str] = []
    n = round(duration_s * fs)
    index = np.zeros(n, dtype=np.int16)
    a = 0
    for k, item in enumerate(items):
        try:
            name, seconds = item
            seconds = float(seconds)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"terrain schedule entry {k}: expected (name, seconds)") from err
        if not isinstance(name, str) or not np.isfinite(seconds) or seconds <= 0:
            raise ConfigError(f"terrain schedule entry {k}: expected (name, seconds > 0)")
        if name not in names:
            names.append(name)
        b = n if k == len(items) - 1 else min(n, a + round(seconds * fs))
        index[a:b] = names.index(name)
        a = b
    return index, names


def crossing_weights(
    tidx: NDArray[np.int16], n_terrains: int, travel_m: NDArray[np.float64], length_m: float
) -> NDArray[np.float64]:
    """Share of the track contact patch on each terrain per sample, (n_terrains, n).

    A vehicle does not change terrain in one sample: from a change of ``tidx`` on, the new
    terrain's share grows with the track travel ``travel_m`` [m] (cumulative) over the
    contact length ``length_m``, the rest keeping the mix of the sample before (a change
    within the previous crossing starts from its mix). Samples before a change are pure:
    a window labelled one terrain holds that terrain's physics only.
    """
    n = tidx.size
    w = np.zeros((n_terrains, n))
    if n == 0:
        return w
    changes = [*(np.flatnonzero(np.diff(tidx)) + 1).tolist(), n]
    w[int(tidx[0])] = 1.0
    for a, b in pairwise(changes):
        before = w[:, a - 1].copy()
        share = np.clip((travel_m[a:b] - travel_m[a - 1]) / length_m, 0.0, 1.0)
        w[:, a:b] = before[:, None] * (1.0 - share)[None, :]
        w[int(tidx[a]), a:b] += share
    return w
