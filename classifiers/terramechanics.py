"""Terramechanics forward models of the physics-hypothesis classifier (physics-hypotheses.md).

A :class:`Hypothesis` is one terrain's physical model: a rigid surface (rolling resistance
``f_r``, exponential thrust-slip ``mu (1 - exp(-i / i0))``) or a deformable soil (Bekker
pressure-sinkage ``n, k_c, k_phi``, Mohr-Coulomb / Janosi-Hanamoto shear ``c, phi, K``, and
``f_s``, the external resistance the compaction term does not capture: grouser shearing,
bulldozing, surface hysteresis), both with Wong's lateral-resistance coefficient ``mu_t`` of
skid steering. Every parameter has a literature value and a literature range
(:data:`RANGES`; the default bank: soil_priors.py); a fit moves it inside that range only.

The running gear (:class:`RunningGear`: internal track resistance ``f0 + f1 v`` per unit
load, a drivetrain current offset) belongs to the vehicle, not to a terrain: it is
calibrated once, on a rigid surface, and shared by every hypothesis.

:func:`forward` predicts, from a window's operating point (track speed ``V``, yaw rate
``w_z``, pitch, roll, longitudinal specific force ``f_x``, payload), what the vehicle
measures: ``mu_r`` (the motion-resistance coefficient the currents give, features/
resistance.py), ``current_mean`` (mean |motor current| of the two sides),
``equivalent_track`` (sprocket-speed difference per yaw rate in a turn) and ``acc_h1_db``
(level of the first track-pitch harmonic; physics_vibration.py). As the features measure
them: the speed is the encoders' (the tracks', the body slower by the slip), the current the
mean over all of a window's samples (its stops draw none), and a window that mixes turns
and straights is predicted over the speeds its means leave possible (:func:`split_speeds`),
their spread part of the channel's variance. Units as in Wong's table: k_c kN/m^(n+1),
k_phi kN/m^(n+2), c kPa, phi deg, K m.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from tracksense.classifiers.operating_point import blend_variance, operating_point

# the vibration channel's model, re-exported: part of the forward model
from tracksense.classifiers.physics_vibration import (
    VIB_ORDERS,
    VIB_RANGES,
    harmonic_level,
    mode_gain_db,
)
from tracksense.config import VehicleConfig

__all__ = [
    "CHANNELS",
    "INPUT_COLUMNS",
    "LOAD_COLUMN",
    "NO_HARMONICS_DB",
    "RANGES",
    "SHARE_COLUMNS",
    "VIB_HARMONICS_DB",
    "VIB_ORDERS",
    "VIB_RANGES",
    "Hypothesis",
    "RunningGear",
    "as_rigid",
    "compaction_resistance",
    "forward",
    "ground_resistance",
    "harmonic_level",
    "janosi_hanamoto_thrust",
    "mode_gain_db",
    "operating_inputs",
    "rigid_thrust",
    "sinkage",
    "skid_share",
    "split_speeds",
    "sprocket_speed",
    "traversability",
    "turning_arm",
    "with_params",
]

G = 9.80665  # standard gravity [m/s^2]
CHANNELS = ("mu_r", "current_mean", "equivalent_track", "acc_h1_db")
INPUT_COLUMNS = ("speed_mean", "yaw_rate_abs_mean", "pitch_mean", "roll_mean", "acc_x_mean")
# Optional: the window's time shares of turning and of straight motion (a window mixes
# segments; without them a window is one steady operating point).
SHARE_COLUMNS = ("turning_fraction", "straight_fraction")
LOAD_COLUMN = "payload_kg"  # optional: declared load on top of the vehicle mass [kg]
MAX_SLIP = 0.95  # a track asked for more than its maximum thrust spins at this slip
_BISECTION_STEPS = 14  # 0.95 / 2^14 ~ 6e-5: far below any slip that matters
_V_MIN = 0.05  # m/s: regularises the slip velocity near zero track speed
_CREEP_M_S = 0.01  # m/s: lateral sliding speed at which Coulomb friction is fully engaged
_GROUND_STEPS = 3  # ratio steps of the body speed from the track speed (slip)
# 3rd, 5th, 7th track-pitch harmonics over the 1st [dB] at the paper's speed: the mean over
# seed 002's four terrains (table 4: -7.7..-11.5, -10.5..-15.0, -11.6..-16.8 dB), the prior
# of a terrain without a measurement of its own.
VIB_HARMONICS_DB = (-10.0, -12.8, -14.6)
# A tyre has no links: no measured harmonic content of its lug-pass line, the first only.
NO_HARMONICS_DB = (-120.0, -120.0, -120.0)

# Literature ranges: Wong, Theory of Ground Vehicles, tables 2.2-2.4 (as quoted in
# physics-hypotheses.md section 4) for the soils, extended to the firm frictional soils
# (gravel: c 0-2 kPa, phi 30-46 deg, large k_phi); Wong's empirical coefficients for the
# rest (rolling resistance of rubber tracks or tyres 0.005-0.06 on pavement; lateral
# resistance of skid steering 0.2-1.2; motion resistance of tracks on soft ground beyond
# compaction 0-0.5). Shear modulus K: 0.6-5 cm for mineral soils, to 7 cm in snow.
RANGES: dict[str, tuple[float, float]] = {
    "f_r": (0.005, 0.06),
    "mu": (0.05, 1.0),
    "i0": (0.02, 0.4),
    "mu_t": (0.2, 1.2),
    "n": (0.1, 1.8),
    "k_c": (0.5, 110.0),
    "k_phi": (50.0, 10000.0),
    "c": (0.0, 25.0),
    "phi_deg": (4.0, 46.0),
    "K": (0.005, 0.07),
    "f_s": (0.0, 0.5),
}
RIGID_PARAMS = ("f_r", "mu", "i0", "mu_t")
SOIL_PARAMS = ("n", "k_c", "k_phi", "c", "phi_deg", "K", "f_s", "mu_t")
# Parameters a calibration may move (n and k_c are not identifiable from a light vehicle's
# window means: they stay at their literature values).
FREE = {"rigid": ("f_r", "mu_t", "i0"), "soil": ("k_phi", "c", "phi_deg", "K", "f_s", "mu_t")}


@dataclass(frozen=True)
class RunningGear:
    """Internal resistance of the running gear and the drivetrain's current offset.

    ``f0`` + ``f1`` |v| per unit normal load [-, s/m] (Wong: track internal resistance
    grows with speed), ``current_offset`` [A] beyond the config's no-load current.
    ``sigma``: measurement noise of each of :data:`CHANNELS` on the rigid reference,
    straight and turning (the spread the terrain does not cause: sensors, temperature,
    tension), ``run_sd_mu``: run-to-run spread of the mu_r residual there [-].
    """

    f0: float = 0.10
    f1: float = 0.05
    current_offset: float = 0.0
    sigma: tuple[float, float, float, float] = (0.03, 1.0, 0.03, 4.0)
    sigma_turn: tuple[float, float, float, float] = (0.05, 1.5, 0.05, 5.0)
    run_sd_mu: float = 0.03
    calibrated_on: str = ""

    def internal(self, v: Any) -> Any:
        """Internal resistance per unit normal load at track speed ``v`` [m/s]."""
        return self.f0 + self.f1 * np.abs(np.asarray(v, dtype=float))


@dataclass(frozen=True)
class Hypothesis:
    """One terrain's physical model; ``params`` in Wong's units (module docstring).

    ``ranges``: literature range of each parameter (the bounds of a fit); ``param_sd``:
    posterior spread of the fitted parameters (0 = not fitted). Vibration
    (:func:`harmonic_level`): ``vib_db`` level of the first track-pitch harmonic at the
    reference speed [dB], ``vib_exponent`` its growth in dB per dB of track speed (2 for
    a chordal amplitude ~ v), ``vib_fc`` [Hz] and ``vib_zeta`` [-] the hull's bounce mode
    on this terrain, ``vib_turn`` change at a pivot [dB], ``vib_harmonics_db`` the 3rd, 5th
    and 7th harmonics' levels over the 1st at the reference speed [dB] (the feature is the
    PSD peak in the fundamental band, a higher harmonic at a low speed).
    ``sigma``/``sigma_turn``: model spread of each channel in straight motion / a pivot
    (terrain variability). ``discrepancy``: per channel ``(b0, b1, b2)``, the forward
    model's systematic error ``b0 + b1 s + b2 tau`` on the operating point (s, tau) of
    :func:`~.operating_point.operating_point`, calibrated on the terrain's windows (Kennedy
    and O'Hagan's model discrepancy); empty = none (the literature bank, zero-shot).
    """

    name: str
    terrain: str
    kind: str
    params: dict[str, float]
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    param_sd: dict[str, float] = field(default_factory=dict)
    vib_db: float = 0.0
    vib_exponent: float = 2.0
    vib_fc: float = 12.0
    vib_zeta: float = 0.2
    vib_turn: float = 0.0
    vib_harmonics_db: tuple[float, float, float] = VIB_HARMONICS_DB
    sigma: tuple[float, float, float, float] = (0.05, 1.5, 0.05, 6.0)
    sigma_turn: tuple[float, float, float, float] | None = None
    source: str = ""
    discrepancy: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        need = RIGID_PARAMS if self.kind == "rigid" else SOIL_PARAMS
        if self.kind not in ("rigid", "soil") or set(need) - set(self.params):
            raise ValueError(f"hypothesis {self.name!r}: kind rigid/soil with {need}")

    @property
    def free(self) -> tuple[str, ...]:
        return FREE[self.kind]

    def range_of(self, p: str) -> tuple[float, float]:
        return tuple(self.ranges.get(p, RANGES[p]))  # type: ignore[return-value]


def as_rigid(h: Hypothesis) -> Hypothesis:
    """The same terrain without Bekker or Janosi-Hanamoto: a rigid-surface law whose
    rolling resistance and friction stand in for compaction and shear (the ablation)."""
    if h.kind == "rigid":
        return h
    p = h.params
    mu = float(np.tan(np.radians(p["phi_deg"])))
    return Hypothesis(
        h.name, h.terrain, "rigid",
        {"f_r": min(p["f_s"] + 0.01, 0.6), "mu": min(mu + 0.1, 1.0), "i0": 0.1,
         "mu_t": p["mu_t"]},
        ranges={"f_r": (0.005, 0.6)}, vib_db=h.vib_db, source=h.source + " (as rigid)",
    )  # fmt: skip


def with_params(h: Hypothesis, **values: float) -> Hypothesis:
    """A copy of ``h`` with some physical parameters replaced."""
    return dataclasses.replace(h, params={**h.params, **values})


# -- the laws ----------------------------------------------------------------------------
def sinkage(p: Any, *, b: float, n: float, k_c: float, k_phi: float) -> Any:
    """Bekker sinkage z = (p / (k_c/b + k_phi))^(1/n) [m]; p [Pa], k_c, k_phi in kN units."""
    k = (k_c / b + k_phi) * 1e3
    return (np.maximum(np.asarray(p, dtype=float), 0.0) / k) ** (1.0 / n)


def compaction_resistance(
    W_s: Any, *, b: float, L: float, n: float, k_c: float, k_phi: float
) -> Any:
    """Compaction resistance of one track R_c = b (k_c/b + k_phi) z^(n+1) / (n+1) [N]."""
    z = sinkage(np.asarray(W_s) / (b * L), b=b, n=n, k_c=k_c, k_phi=k_phi)
    return b * (k_c / b + k_phi) * 1e3 * z ** (n + 1.0) / (n + 1.0)


def janosi_hanamoto_thrust(
    i: Any, *, W_s: Any, b: float, L: float, c: float, phi_deg: float, K: float
) -> Any:
    """Thrust of one track H(i) = (b L c + W_s tan phi)(1 - K/(iL)(1 - e^(-iL/K))) [N]."""
    h_max = b * L * c * 1e3 + np.asarray(W_s) * np.tan(np.radians(phi_deg))
    return h_max * _shear_developed(np.maximum(np.asarray(i, dtype=float), 1e-9), L, K)


def _shear_developed(i: Any, L: float, K: float) -> Any:
    """Janosi-Hanamoto: the share of the maximum thrust developed at slip i > 0."""
    return 1.0 - K / (i * L) * (1.0 - np.exp(-i * L / K))


def rigid_thrust(i: Any, *, W_s: Any, mu: float, i0: float) -> Any:
    """Thrust of one track on a rigid surface mu W_s (1 - exp(-i/i0)) [N]."""
    return mu * np.asarray(W_s) * _friction_developed(np.asarray(i, dtype=float), i0)


def _friction_developed(i: Any, i0: float) -> Any:
    return 1.0 - np.exp(-i / i0)


def skid_share(i: Any, u: Any, v_lat: Any) -> Any:
    """Longitudinal share of the shear of a track that also slides sideways (Wong's
    skid-steering theory): dv / sqrt(dv^2 + v_lat^2), dv = i max(|u|, v_min) / (1 - i)."""
    i = np.asarray(i, dtype=float)
    dv = i * np.maximum(np.abs(u), _V_MIN) / (1.0 - np.minimum(i, 0.99))
    return _longitudinal_share(dv, np.asarray(v_lat) ** 2)


def _longitudinal_share(dv: Any, v_lat2: Any) -> Any:
    return dv / np.sqrt(dv * dv + v_lat2 + 1e-6)


def _slip_for(
    h: Hypothesis, F: Any, W_s: Any, u: Any, v_lat: Any, vehicle: VehicleConfig
) -> np.ndarray:
    """Slip at which one track's longitudinal thrust equals |F| (bisection: monotone).

    :func:`janosi_hanamoto_thrust` (or :func:`rigid_thrust`) times :func:`skid_share`,
    with what does not depend on the slip computed once: the bisection runs inside every
    least-squares step of the bank's fit. The slip stays within [MAX_SLIP / 2^steps,
    MAX_SLIP], where the laws' clips of i are no-ops.
    """
    target = np.abs(np.asarray(F, dtype=float))
    W_s, u, v_lat = np.broadcast_arrays(W_s, u, v_lat)
    p = h.params
    if h.kind == "rigid":
        scale = p["mu"] * W_s
        developed = partial(_friction_developed, i0=p["i0"])
    else:
        t = vehicle.tracks
        scale = t.width_m * t.ground_length_m * p["c"] * 1e3 + W_s * np.tan(
            np.radians(p["phi_deg"])
        )
        developed = partial(_shear_developed, L=t.ground_length_m, K=p["K"])
    speed = np.maximum(np.abs(u), _V_MIN)
    v_lat2 = v_lat**2
    lo = np.zeros_like(target)
    hi = np.full_like(target, MAX_SLIP)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        share = _longitudinal_share(mid * speed / (1.0 - mid), v_lat2)
        short = scale * developed(mid) * share < target
        lo = np.where(short, mid, lo)
        hi = np.where(short, hi, mid)
    return 0.5 * (lo + hi)


def ground_resistance(h: Hypothesis, W_n: Any, vehicle: VehicleConfig) -> Any:
    """External motion resistance per unit normal load, both tracks [-]: f_r on a rigid
    surface; Bekker compaction of each track plus ``f_s`` on soil."""
    W_n = np.asarray(W_n, dtype=float)
    p = h.params
    if h.kind == "rigid":
        return np.full_like(W_n, p["f_r"])
    t = vehicle.tracks
    R_c = compaction_resistance(
        W_n / 2.0, b=t.width_m, L=t.ground_length_m, n=p["n"], k_c=p["k_c"], k_phi=p["k_phi"]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        return 2.0 * R_c / W_n + p["f_s"]


def operating_inputs(
    inputs: dict[str, np.ndarray], vehicle: VehicleConfig
) -> dict[str, np.ndarray]:
    """Window inputs in model form: ``V``, ``w`` (magnitudes), ``pitch``, ``cos`` (cos pitch
    cos roll), ``f_x``, true mass ``m`` (payload included) and nominal mass ``m_nom``."""
    V = np.asarray(inputs["speed_mean"], dtype=float)
    # grade and inertia in the direction of travel: backing up a slope climbs it
    ahead = np.where(V < 0.0, -1.0, 1.0)
    payload = inputs.get(LOAD_COLUMN)
    payload = np.zeros_like(V) if payload is None else np.nan_to_num(np.asarray(payload, float))
    m_nom = vehicle.vehicle.mass_kg
    pitch = np.asarray(inputs["pitch_mean"], dtype=float)
    roll = np.asarray(inputs["roll_mean"], dtype=float)
    return {
        "V": np.abs(V),
        "w": np.abs(np.asarray(inputs["yaw_rate_abs_mean"], dtype=float)),
        "pitch": ahead * pitch,
        "cos": np.cos(pitch) * np.cos(roll),
        "f_x": ahead * np.asarray(inputs["acc_x_mean"], dtype=float),
        "m": m_nom + payload,
        "m_nom": np.full_like(V, m_nom),
        "turn_share": _optional(inputs, "turning_fraction", V),
        "straight_share": _optional(inputs, "straight_fraction", V),
    }


def _optional(inputs: dict[str, np.ndarray], name: str, like: np.ndarray) -> np.ndarray:
    v = inputs.get(name)
    return np.full_like(like, np.nan) if v is None else np.asarray(v, dtype=float)


def turning_arm(vehicle: VehicleConfig) -> float:
    """Lever arm of the lateral resistance in a skid turn [m]: L / 4 for a track (uniform
    pressure along its contact), L / 2 for wheels (the load at the axles, L/2 apart from
    the centre)."""
    L = vehicle.tracks.contact_length_m
    return L / 2.0 if vehicle.vehicle.kind == "wheeled" else L / 4.0


def _smooth_sign(x: np.ndarray, x0: float) -> np.ndarray:
    return np.tanh(x / x0)


def _side_currents(
    S: np.ndarray, u: np.ndarray, gear: RunningGear, vehicle: VehicleConfig
) -> np.ndarray:
    """|motor current| of one side carrying sprocket force ``S`` at track speed ``u``:
    I = I_0 sign(u) + S r / (eta^(+-1) N k_t), eta against the flow of power."""
    d = vehicle.drivetrain
    per_newton = d.sprocket_radius_m / (d.gear_ratio * d.torque_constant_nm_per_a)
    eff = np.where(S * u >= 0, 1.0 / d.efficiency, d.efficiency)
    sgn = _smooth_sign(u, max(vehicle.segmentation.stop_speed_m_s, 1e-3))
    return np.abs((d.no_load_current_a + gear.current_offset) * sgn + per_newton * eff * S)


def _steady(
    h: Hypothesis,
    x: dict[str, np.ndarray],
    V: np.ndarray,
    w: np.ndarray,
    vehicle: VehicleConfig,
    gear: RunningGear,
    parts: Sequence[str],
) -> dict[str, np.ndarray]:
    """Steady motion at mean track (encoder) speed ``V`` and yaw rate ``w``: measured mu_r,
    mean |current| and the sprocket-speed difference ``d_s`` (B_s = d_s / w)."""
    B = vehicle.vehicle.gauge_m
    m = x["m"]
    W_n = m * G * x["cos"]
    W_s = W_n / 2.0
    if "sinkage" in parts or h.kind == "rigid":
        rho = ground_resistance(h, W_n, vehicle)
    else:  # compaction removed: only the surface term is left
        rho = np.full_like(W_n, h.params["f_s"])
    # Wong's turning-resistance moment M_r = mu_t W L / 4 of a track's uniform pressure;
    # a wheeled skid-steer carries its load at the wheels, L/2 from the centre: L / 2.
    # Coulomb sliding: the full moment as soon as the contact slides sideways faster than a
    # creep speed (any turn rate a segmenter would still call straight).
    arm = turning_arm(vehicle)
    engaged = np.tanh(w * arm / _CREEP_M_S)
    M_r = h.params["mu_t"] * W_n * arm * engaged if "turning" in parts else np.zeros_like(W_n)
    stop = max(vehicle.segmentation.stop_speed_m_s, 1e-3)
    push = m * x["f_x"] / 2.0  # inertia and grade, per track [N]
    # ``V`` is the encoders' mean track (sprocket) speed, not the body's: the ground moves
    # slower by the slip. The body speed v_g is solved so that the sprockets' mean speed
    # is V, by the ratio update v_g V / s_bar from v_g = V: exact in one step where the
    # slip does not depend on speed (a straight, s = u / (1 - i)), and kept within the
    # slip limit (1 - MAX_SLIP) V <= v_g <= V / (1 - MAX_SLIP), so a hypothesis that cannot
    # carry the force saturates instead of diverging. The resistance's direction is taken
    # once, from the motion the encoders show: a saturated slip must not stop the body and
    # so switch its resistance off (the cycle that gave no fixed point). The gyro's yaw
    # rate is the body's.
    v_g = np.asarray(V, dtype=float)
    v_lo, v_hi = (1.0 - MAX_SLIP) * v_g, v_g / (1.0 - MAX_SLIP)
    sg_o, sg_i = _smooth_sign(v_g + w * B / 2.0, stop), _smooth_sign(v_g - w * B / 2.0, stop)
    for _ in range(_GROUND_STEPS):
        u_o, u_i = v_g + w * B / 2.0, v_g - w * B / 2.0  # ground speed of each track [m/s]
        F_o = W_s * rho * sg_o + push + M_r / B
        F_i = W_s * rho * sg_i + push - M_r / B
        # sprocket speeds s = u + sign(F) i |u| / (1 - i) from the slip the thrust law needs
        if "thrust" in parts:
            v_lat = w * arm  # mean lateral sliding speed of the contact
            # both tracks in one bisection (half its per-step overhead)
            pair = [np.broadcast_arrays(F, W_s, u, v_lat) for F, u in ((F_o, u_o), (F_i, u_i))]
            F2, W2, u2, v2 = (np.stack(c) for c in zip(*pair, strict=True))
            i_o, i_i = _slip_for(h, F2, W2, u2, v2, vehicle)
        else:
            i_o = i_i = np.zeros_like(W_n)
        s_o, s_i = sprocket_speed(u_o, F_o, i_o), sprocket_speed(u_i, F_i, i_i)
        s_bar = 0.5 * (s_o + s_i)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(s_bar > 1e-9, V / s_bar, 1.0)
        v_g = np.clip(v_g * ratio, v_lo, v_hi)
    # The sprocket also pays the internal resistance, against its own motion; the motor's
    # no-load current and the direction of its power flow follow the sprocket, which a
    # pushing inner track spins backwards while its ground speed is still forwards.
    S_o = F_o + gear.internal(s_o) * W_s * _smooth_sign(s_o, stop)
    S_i = F_i + gear.internal(s_i) * W_s * _smooth_sign(s_i, stop)
    current = 0.5 * (
        _side_currents(S_o, s_o, gear, vehicle) + _side_currents(S_i, s_i, gear, vehicle)
    )
    # mu_r as features/resistance.py computes it: nominal mass, f_x removed.
    m_nom = x["m_nom"]
    mu_r = (m / m_nom) * (rho + gear.internal(V)) + (m - m_nom) / m_nom * x["f_x"] / (G * x["cos"])
    return {
        "mu_r": mu_r,
        "current": current,
        "d_s": s_o - s_i,
    }


def _holding_current(x: dict[str, np.ndarray], vehicle: VehicleConfig) -> np.ndarray:
    """Mean |motor current| of a vehicle at standstill: each side holds half the grade
    force m g sin(pitch) through the gearbox (no motion, so no no-load current and no
    efficiency either way); 0 on level ground."""
    d = vehicle.drivetrain
    per_newton = d.sprocket_radius_m / (d.gear_ratio * d.torque_constant_nm_per_a)
    return np.abs(per_newton * 0.5 * x["m"] * G * np.sin(x["pitch"]))


def sprocket_speed(u: Any, F: Any, slip: Any) -> Any:
    """Track (sprocket) speed of a track with ground speed ``u`` [m/s] delivering ``F``.

    Slip is relative to the track's own direction of travel (Wong): a track whose force
    points along its motion drives and runs ahead of the ground, ``s = u + sign(F) i
    max(|u|, v_min) / (1 - i)``; one whose force opposes it brakes and lags,
    ``s = u (1 - i)``. In a pivot turn the inner track moves backwards and pushes
    backwards: it drives, and spins faster than the ground like the outer one.
    """
    u = np.asarray(u, dtype=float)
    F = np.asarray(F, dtype=float)
    i = np.asarray(slip, dtype=float)
    ahead = u + np.sign(F) * i * np.maximum(np.abs(u), _V_MIN) / (1.0 - i)
    return np.where(F * u >= 0.0, ahead, u * (1.0 - i))


SPLIT_NODES = 3  # nodes over a mixed window's unknown split of speed (midpoint rule)


def split_speeds(
    x: dict[str, np.ndarray], w_turn: np.ndarray, vehicle: VehicleConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Body speeds ``(v_straight, v_turn)`` of a window's straights and turns, as nodes
    over what the window's means leave unknown.

    The window measures its mean speed ``V = f_s v_s + f_t v_t`` (stops at 0) and its yaw
    rate, not the two speeds apart. Every ``v_s`` that keeps both speeds >= 0 and every
    track at most at the motors' no-load speed (the vehicle file's V / k_t / N r) is as
    possible as another: :data:`SPLIT_NODES` midpoints over that interval, each with its
    ``v_t = (V - f_s v_s) / f_t``. A window of one kind has one speed, ``V`` over its
    share of moving time. ``x``: :func:`operating_inputs`.
    """
    from tracksense.plausibility import no_load_speed_m_s

    V, f_t, f_s = x["V"], x["turn_share"], x["straight_share"]
    half_b = vehicle.vehicle.gauge_m / 2.0
    split = np.isfinite(f_t) & np.isfinite(f_s)
    ft, fs = np.nan_to_num(f_t), np.nan_to_num(f_s)
    moving = np.clip(ft + fs, 0.05, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        one = np.where(split, V / moving, V)
        mixed = split & (ft > 0.05) & (fs > 0.05)
        v_max = no_load_speed_m_s(vehicle)
        lo = np.clip((V - ft * (v_max - w_turn * half_b)) / np.maximum(fs, 0.05), 0.0, None)
        hi = np.minimum(V / np.maximum(fs, 0.05), v_max)
        ok = mixed & (hi >= lo)
        out = []
        for k in range(SPLIT_NODES):
            v_s = lo + (k + 0.5) / SPLIT_NODES * (hi - lo)
            v_t = np.clip((V - fs * v_s) / np.maximum(ft, 0.05), 0.0, None)
            out.append((np.where(ok, v_s, one), np.where(ok, v_t, one)))
    return out


def forward(
    h: Hypothesis,
    inputs: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    gear: RunningGear | None = None,
    *,
    parts: Sequence[str] = ("sinkage", "thrust", "turning"),
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Predicted mean and model variance of each channel in :data:`CHANNELS`.

    Parameters
    ----------
    h : Hypothesis
    inputs : dict of arrays
        ``speed_mean`` [m/s], ``yaw_rate_abs_mean`` [rad/s], ``pitch_mean``, ``roll_mean``
        [rad], ``acc_x_mean`` (specific force ``a_x + g sin(pitch)``) [m/s^2], optionally
        ``payload_kg`` [kg]. A NaN input makes that window's predictions NaN.
    vehicle : VehicleConfig
    gear : RunningGear or None
        The vehicle's running gear (None: the uncalibrated default).
    parts : sequence of str
        Terramechanics switched on (tests switch them off to see that they matter):
        "sinkage" (Bekker compaction), "thrust" (slip from the thrust law), "turning"
        (the lateral-resistance moment M_r = mu_t W L / 4).

    Returns
    -------
    dict channel -> (mean, variance); ``equivalent_track`` is NaN without a turn. The
    variance is the hypothesis's spread plus, for a mixed window, the spread of the
    prediction over its unknown split of speed.
    """
    gear = gear or RunningGear()
    x = operating_inputs(inputs, vehicle)
    V, w = x["V"], x["w"]
    # A window mixes segments (turning_fraction, straight_fraction of its time, when
    # known): the turns carry its yaw, w_t = w / f_t; their speeds: split_speeds.
    f_t, f_s = x["turn_share"], x["straight_share"]
    split = np.isfinite(f_t) & np.isfinite(f_s)
    w_turn = np.where(split & (f_t > 0.05), w / np.maximum(np.nan_to_num(f_t), 0.05), w)
    # a window without a turn segment keeps its small yaw rate: skid steering pays the
    # lateral friction at any rate that slides the contact
    w_straight = np.where(split & (f_t < 0.05), w, 0.0)
    # The window's mean |current| is over all its samples: the turns', the straights' and
    # the rest's (the segmenter's stops, where the speeds count the body still: the motors
    # then only hold the grade, no no-load current), each by its time share.
    share = np.where(split, np.clip(f_t, 0.0, 1.0), (w > vehicle.segmentation.turn_rate_rad_s))
    f_line = np.where(split, np.clip(f_s, 0.0, 1.0 - share), 1.0 - share)
    rest = np.clip(1.0 - share - f_line, 0.0, 1.0)
    held = rest * _holding_current(x, vehicle)
    turning = w_turn > vehicle.segmentation.turn_rate_rad_s

    def channels(v_s: np.ndarray, v_t: np.ndarray, r: Any) -> np.ndarray:
        """mu_r, current, B_s at one node, for rows ``r`` (a slice or an index)."""
        xr = {k: v[r] for k, v in x.items()}
        line = _steady(h, xr, v_s[r], w_straight[r], vehicle, gear, parts)
        turn = _steady(h, xr, v_t[r], w_turn[r], vehicle, gear, parts)
        current = share[r] * turn["current"] + f_line[r] * line["current"] + held[r]
        with np.errstate(divide="ignore", invalid="ignore"):
            B_s = np.where(turning[r], turn["d_s"] / w_turn[r], np.nan)
        sp = split[r]
        return np.array(
            [np.where(sp, line["mu_r"], turn["mu_r"]), np.where(sp, current, turn["current"]), B_s]
        )

    speeds = split_speeds(x, w_turn, vehicle)
    first = channels(*speeds[0], slice(None))
    nodes = [first]
    for v_s, v_t in speeds[1:]:  # only the windows whose split is unknown differ
        differs = (v_s != speeds[0][0]) | (v_t != speeds[0][1])
        r = np.flatnonzero(differs & np.isfinite(v_s) & np.isfinite(v_t))  # NaN: NaN anyway
        node = first.copy()
        if len(r):
            node[:, r] = channels(v_s, v_t, r)
        nodes.append(node)
    # the speeds of a window's turns and straights are not measured apart: each channel is
    # the mean over the nodes of that unknown, its spread over them part of its variance
    stack = np.array(nodes)
    node_mean, node_var = stack.mean(axis=0), stack.var(axis=0)
    s_speed, tau = operating_point(inputs, vehicle)
    bad = ~(
        np.isfinite(V) & np.isfinite(w) & np.isfinite(x["pitch"]) & np.isfinite(x["cos"])
        & np.isfinite(x["f_x"])
    )  # fmt: skip
    out = {
        "mu_r": node_mean[0],
        "current_mean": node_mean[1],
        "equivalent_track": node_mean[2],
        "acc_h1_db": harmonic_level(h, s_speed, tau, vehicle),
    }
    extra = (*node_var, np.zeros_like(V))
    sig_turn = h.sigma if h.sigma_turn is None else h.sigma_turn
    result = {}
    for k, (name, mean) in enumerate(out.items()):
        mean = np.where(bad, np.nan, np.asarray(mean, dtype=float))
        if h.discrepancy:
            b0, b1, b2 = h.discrepancy[k]
            mean = mean + b0 + b1 * s_speed + b2 * tau
        var = blend_variance(h.sigma[k] ** 2, sig_turn[k] ** 2, tau)
        var = np.where(np.isfinite(var), var, h.sigma[k] ** 2) + np.nan_to_num(extra[k])
        result[name] = (mean, var)
    return result


def traversability(
    h: Hypothesis, inputs: dict[str, np.ndarray], vehicle: VehicleConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Drawbar-pull margin DP/W = (max thrust - ground resistance) / W - sin(pitch) [-]
    per window, and its sigma from the spread of the hypothesis's fitted parameters."""
    x = operating_inputs(inputs, vehicle)
    W = x["m"] * G
    W_n = W * x["cos"]
    p, sd = h.params, h.param_sd
    rho = ground_resistance(h, W_n, vehicle)
    if h.kind == "rigid":
        h_max = p["mu"] * W_n
        var = (sd.get("mu", 0.0) * W_n) ** 2
    else:
        A = 2.0 * vehicle.tracks.width_m * vehicle.tracks.ground_length_m  # both sides
        h_max = A * p["c"] * 1e3 + W_n * np.tan(np.radians(p["phi_deg"]))
        d_phi = W_n / np.cos(np.radians(p["phi_deg"])) ** 2 * np.radians(sd.get("phi_deg", 0.0))
        var = (A * 1e3 * sd.get("c", 0.0)) ** 2 + d_phi**2
    var = var / W**2 + (sd.get("f_s", sd.get("f_r", 0.0)) * x["cos"]) ** 2
    return (h_max - rho * W_n) / W - np.sin(x["pitch"]), np.sqrt(var)
