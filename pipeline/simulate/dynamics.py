"""Physics core of the simulated tracked skid-steer vehicle (no I/O, no protocol encoding).

:func:`simulate_run` turns a vehicle config, a terrain (or a terrain schedule), a duration,
a scenario and a seed into the arrays the real sensors would deliver:

1. commands (scenario) -> closed-loop speed and yaw-rate dynamics (2nd-order, lfilter);
2. ground forces per track: external motion resistance (Bekker compaction + surface
   rolling term, :mod:`terrain`), inertia, and in turns the lateral-resistance moment
   F_o - F_i = 2 M_r / B with M_r = mu_t W L / 4;
3. slip from the thrust-slip law (Janosi-Hanamoto, or exponential on a rigid surface),
   then sprocket speeds such that the mean track speed follows the speed command and the
   yaw rate w_z = (v_R (1 - i_R) - v_L (1 - i_L)) / B follows the turn command: in a turn
   the equivalent track B_s = dV / w_z exceeds B by the slip;
4. sprocket force = thrust + internal track resistance -> torque through radius and
   gearbox (efficiency) -> current I = I0 + T_s / (eta N k_t); battery sag;
5. vertical acceleration: track-pitch (chordal) excitation at v / pitch with odd
   harmonics, plus ISO 8608 roughness at the ground speed, through the pad-terrain contact
   mode and the suspension (seed 002 eqs. 1-4, 19-20) with a little damping;
6. sensor models: noise, bias, quantisation, counters.

Steps 5 and 6 are in sensors.py; the hidden constants and the run record in world.py.

The simulator's world holds effects the pipeline's models do not (internal track resistance
that depends on tension and temperature, suspension non-linearity, terrain patchiness,
left/right load imbalance); those hidden constants are in :data:`HIDDEN`, deliberately not
in the vehicle config the pipeline reads.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.errors import ConfigError
from tracksense.pipeline.simulate import scenario as sc
from tracksense.pipeline.simulate import terrain as tm
from tracksense.pipeline.simulate.sensors import sensor_readings, vertical_accel
from tracksense.pipeline.simulate.signals import colored_noise, lowpass2, patch_field, smooth_sign
from tracksense.pipeline.simulate.world import F64, HIDDEN, G, SimulatedRun, World

__all__ = ["MAX_SLIP", "simulate_run"]

MAX_SLIP = 0.95  # a track's slip saturates here: beyond, it digs in / spins (no more thrust)
# Mean sprocket speed off the command by more than this share after the ground-speed steps:
# no ground speed meets it (a saturated slip), the track crawls (:func:`_slip_and_speeds`)
LOST_FRACTION = 0.05


def _run_params(
    config: VehicleConfig,
    names: list[str],
    rng: np.random.Generator,
    *,
    payload_kg: tuple[float, float] | None = None,
) -> dict[str, Any]:
    h = HIDDEN
    p: dict[str, Any] = {
        "payload_kg": float(rng.uniform(*(h.payload_kg if payload_kg is None else payload_kg))),
        "battery_v0": float(rng.uniform(*h.battery_v) * config.drivetrain.nominal_voltage_v),
        "track_tension": float(np.clip(1.0 + h.tension_std * rng.standard_normal(), 0.7, 1.3)),
        "temperature_c": float(rng.uniform(*h.temp_range_c)),
        "load_imbalance": float(h.load_imbalance_std * rng.standard_normal()),
        "side_friction": [float(1 + h.side_friction_std * g) for g in rng.standard_normal(2)],
        "moisture": {n: float(rng.uniform(*tm.get_terrain(n).moisture)) for n in names},
        "roughness_db": {n: float(h.roughness_db_std * rng.standard_normal()) for n in names},
        "chordal_db": {n: float(h.chordal_db_std * rng.standard_normal()) for n in names},
        "ripple_gain": float(10.0 ** (h.ripple_db_std * rng.standard_normal() / 20.0)),
        "jitter_gain": float(10.0 ** (h.ripple_db_std * rng.standard_normal() / 20.0)),
        "gyro_bias": [float(v) for v in h.gyro_bias_std * rng.standard_normal(3)],
        "acc_bias": [float(v) for v in h.acc_bias_std * rng.standard_normal(3)],
        "gyro_scale": float(1.0 + h.gyro_scale_std * rng.standard_normal()),
        "encoder_offset": [int(v) for v in rng.integers(0, 65536, 2)],
    }
    return p


def simulate_run(
    config: VehicleConfig,
    terrain: str | Sequence[tuple[str, float]],
    duration_s: float,
    *,
    seed: int,
    scenario: str = "paper",
    start_ns: int = 1_700_000_000_000_000_000,
    speed_range: tuple[float, float] | None = None,
    payload_kg: tuple[float, float] | None = None,
) -> SimulatedRun:
    """Simulate one run of the vehicle on a terrain (or a terrain schedule).

    Parameters
    ----------
    config : VehicleConfig
        Vehicle constants (mass, gauge, drivetrain, tracks, suspension, sensor rates).
    terrain : str or sequence of (str, float)
        A terrain name ("asphalt", "gravel", "mud", "sand") or a schedule of
        (name, seconds) laid end to end; the last one fills the run.
    duration_s : float
        Run length [s].
    seed : int
        Seed of the run's numpy Generator: same inputs and seed give identical arrays.
    scenario : {"paper", "random"}
        Motion primitives of the paper, or randomised speeds, turns and stops.
    start_ns : int
        Timestamp of the first sample [ns].
    speed_range : (low, high) or None
        Random scenario only: range of the track speeds [m/s] of straights and of the
        outer track in turns (:func:`scenario.random_schedule`); None: the default draws.
    payload_kg : (low, high) or None
        Range of the run's payload [kg] on top of the vehicle mass; None: the hidden
        default range (:data:`HIDDEN`).

    Returns
    -------
    SimulatedRun
        ``params`` also holds the run's truth: ``payload_kg``, ``mass_kg`` and, per terrain,
        ``true_mu_ground`` (external motion resistance / weight, mean over moving samples).
    """
    if scenario not in sc.SCENARIOS:
        raise ConfigError(f"unknown scenario {scenario!r} (known: {', '.join(sc.SCENARIOS)})")
    if not np.isfinite(duration_s) or duration_s <= 1.0:
        raise ConfigError(f"duration_s = {duration_s!r}: must be > 1 s")
    if speed_range is not None and scenario != "random":
        raise ConfigError("speed_range applies to the random scenario only")
    _check_range(payload_kg, "payload_kg", low=0.0)
    fs = float(config.sensors.imu_rate_hz)
    key = repr(terrain).encode() + scenario.encode()
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(key)])

    tidx, names = sc.terrain_schedule(terrain, duration_s, fs=fs)
    if scenario == "paper":
        segments = sc.paper_schedule(duration_s)
    else:
        segments = sc.random_schedule(duration_s, rng, speed_range=speed_range)
    u_cmd, w_cmd, phase = sc.render_schedule(segments, duration_s, fs=fs)
    params = _run_params(config, names, rng, payload_kg=payload_kg)
    mass = config.vehicle.mass_kg + params["payload_kg"]
    imbalance = params["load_imbalance"]
    world = World(
        config=config,
        rng=rng,
        fs=fs,
        tidx=tidx,
        names=names,
        models=[tm.get_terrain(n) for n in names],
        params=params,
        mass=mass,
        w_side=0.5 * mass * G * np.array([1.0 - imbalance, 1.0 + imbalance]),
    )
    _closed_loop(world, u_cmd, w_cmd)  # 1.
    _terrain_fields(world)
    _ground_forces(world)  # 2.
    _slip_and_speeds(world)  # 3.
    _drive_currents(world)  # 4.
    a = world.arrays
    chord_gain = np.clip(a["patch_gain"], 0.2, None) * params["track_tension"]
    acc_z = vertical_accel(  # 5.
        config,
        world.models,
        a["weight"],
        a["pitch_rate"],
        a["pitch_phase"],
        a["speed_true"],
        chord_gain,
        params,
        rng,
        fs=fs,
    )
    params["mass_kg"] = mass
    params["terrains"] = names
    params["segments"] = [(s.kind, s.duration_s, s.speed, s.yaw_rate) for s in segments]
    return sensor_readings(world, acc_z, phase, duration_s, start_ns)  # 6.


def _check_range(value: tuple[float, float] | None, name: str, *, low: float) -> None:
    if value is None:
        return
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name} must be (low, high), got {value!r}") from err
    if not (np.isfinite(lo) and np.isfinite(hi) and low <= lo <= hi):
        raise ConfigError(f"{name} = {value!r}: need {low:g} <= low <= high")


def _closed_loop(world: World, u_cmd: F64, w_cmd: F64) -> None:
    """1. closed-loop dynamics of the mean track speed and of the yaw rate."""
    h = HIDDEN
    loop = {"f_hz": h.speed_loop_hz, "zeta": h.speed_loop_damping, "fs": world.fs}
    u = lowpass2(u_cmd, **loop)
    w = lowpass2(w_cmd, **loop)
    world.arrays.update(u=u, w=w, accel=np.gradient(u, 1.0 / world.fs))


def _terrain_fields(world: World) -> None:
    """Per-sample terrain parameters, moisture and patchiness applied; at a terrain change
    the contact patch crosses over its length (:func:`scenario.crossing_weights`)."""
    a, n = world.arrays, world.n
    B = world.config.vehicle.gauge_m
    L, b = world.config.tracks.contact_length_m, world.config.tracks.width_m
    L_g = world.config.tracks.ground_length_m  # what sinks: the track, or the tyre patches
    dist_guess = np.cumsum(np.abs(a["u"]) + 0.5 * B * np.abs(a["w"])) * (1.0 / world.fs)
    weight = sc.crossing_weights(world.tidx, len(world.models), dist_guess, L)
    rolling = np.zeros(n)
    mu_t = np.zeros(n)
    patch_gain = np.zeros(n)
    rc_side = np.zeros((2, n))
    for k, mdl in enumerate(world.models):
        wk = weight[k]
        m = wk > 0  # a pure sample (weight 1) gets the terrain's value exactly
        moist = world.params["moisture"][mdl.name] - 0.5 * sum(mdl.moisture)
        patch = mdl.patch_std * patch_field(dist_guess, mdl.patch_length_m, world.rng)
        rolling[m] += (
            wk * mdl.rolling_coeff * (1 + mdl.moisture_resistance * moist) * (1 + patch)
        )[m]
        mu_t[m] += (wk * mdl.mu_t * (1 + mdl.moisture_mu_t * moist) * (1 + 0.5 * patch))[m]
        patch_gain[m] += (wk * (1 + 2.0 * patch))[m]
        for s in range(2):
            rc = tm.compaction_resistance(world.w_side[s], mdl, width_m=b, length_m=L_g)
            rc_side[s, m] += wk[m] * float(rc)
    a.update(rolling=rolling, mu_t=mu_t, patch_gain=patch_gain, rc_side=rc_side, weight=weight)


def _ground_forces(world: World) -> None:
    """2. ground forces per track (left = 0, right = 1); ground speeds V = v_g -/+ w B / 2."""
    h, a = HIDDEN, world.arrays
    B, L = world.config.vehicle.gauge_m, world.config.tracks.contact_length_m
    u, w = a["u"], a["w"]
    sgn_w = smooth_sign(w, h.sign_w0)
    m_r = tm.lateral_resistance_moment(world.mass * G, a["mu_t"], length_m=L)
    side = np.array([-1.0, 1.0])[:, None]
    v_track = u[None, :] + side * 0.5 * B * w[None, :]
    resist = a["rc_side"] + a["rolling"][None, :] * world.w_side[:, None]
    force = (
        resist * smooth_sign(v_track, h.sign_v0)
        + 0.5 * world.mass * a["accel"][None, :]
        + side * (m_r * sgn_w / B)[None, :]
    )
    a.update(side=side, v_track=v_track, resist=resist, force=force)


def _slip_and_speeds(world: World) -> None:
    """3. slip from the thrust-slip law per terrain; sprocket, ground and body speeds."""
    h, a, n = HIDDEN, world.arrays, world.n
    B, L = world.config.vehicle.gauge_m, world.config.tracks.contact_length_m
    r = world.config.drivetrain.sprocket_radius_m
    u, w, force, side = a["u"], a["w"], a["force"], a["side"]
    v_lat = np.abs(w) * L / 4.0
    # a crossing's slip: the share-weighted slip of the two soils
    slip = _share_weighted(world, v_lat, tm.slip_for_thrust, lambda s, m: force[s, m])
    slip = np.minimum(slip, MAX_SLIP)
    force = _traction_limited(world, force, slip, v_lat)
    # sprocket track speed from the slip (Wong): a driving track runs ahead of the ground,
    # r w_s = V_s + sign(F) |i| max(|V_s|, v_min) / (1 - |i|); a braking one lags,
    # r w_s = V_s (1 - |i|). The mean sprocket speed follows the command: solve for the
    # ground speed v_g by Newton steps (a saturated slip makes the sprocket speed ~20 times
    # as sensitive to v_g as a firm grip does: plain steps would overshoot and diverge).
    v_g = u.copy()
    for _ in range(6):
        v_ground = v_g[None, :] + side * 0.5 * B * w[None, :]
        drives = np.sign(force) * np.sign(v_ground) >= 0
        gain = np.where(drives, slip / (1 - slip), slip)
        slip_v = np.sign(force) * gain * np.maximum(np.abs(v_ground), h.slip_v_min)
        v_sprocket = v_ground + slip_v
        moves = np.abs(v_ground) > h.slip_v_min
        slope = 1.0 + np.mean(np.sign(force) * np.sign(v_ground) * gain * moves, axis=0)
        v_g = v_g - (v_sprocket.mean(axis=0) - u) / np.maximum(slope, 0.05)
    v_ground = v_g[None, :] + side * 0.5 * B * w[None, :]
    # a saturated slip can leave no ground speed that meets the command (the steps stall
    # or run away): there the speed loop turns each sprocket at its command, the track
    # crawls at r w (1 - i) (a driving one) or is dragged at it (a braking one)
    lost = np.abs(v_sprocket.mean(axis=0) - u) > LOST_FRACTION * np.maximum(np.abs(u), h.slip_v_min)
    if lost.any():
        v_cmd = a["v_track"][:, lost]
        v_sprocket[:, lost] = v_cmd
        ahead = np.sign(force[:, lost]) * np.sign(v_cmd) >= 0
        v_ground[:, lost] = np.where(ahead, v_cmd * (1 - slip[:, lost]), v_cmd)
    # speed-loop jitter on each track (PI loop against load ripple), low-passed
    jitter = np.vstack([colored_noise(world.rng, n, f_hz=3.0, fs=world.fs) for _ in range(2)])
    jitter *= h.speed_jitter * world.params["jitter_gain"]
    v_sprocket = v_sprocket + np.abs(v_sprocket) * jitter
    v_ground = v_ground + np.abs(v_ground) * jitter
    v_sprocket, v_ground = _motor_limited(world, v_sprocket, v_ground)
    a.update(
        force=force,
        slip=slip,
        v_sprocket=v_sprocket,
        omega=v_sprocket / r,  # sprocket speed [rad/s]
        yaw_true=(v_ground[1] - v_ground[0]) / B,
        speed_true=0.5 * (v_ground[0] + v_ground[1]),
    )


def _traction_limited(world: World, force: F64, slip: F64, v_lat: F64) -> F64:
    """The force a track delivers: where the soil cannot give the thrust asked (the slip law
    saturates at :data:`MAX_SLIP`, the track spins), its thrust at that slip, not more: the
    current follows what the track pushes, the vehicle crawls (:func:`_motor_limited`)."""
    sat = slip >= MAX_SLIP * (1.0 - 1e-6)
    if not sat.any():
        return force
    limit = _share_weighted(world, v_lat, tm.skid_thrust, lambda s, m: MAX_SLIP)
    return np.where(sat, np.sign(force) * np.minimum(np.abs(force), limit), force)


def _share_weighted(
    world: World, v_lat: F64, law: Callable[..., F64], first: Callable[[int, np.ndarray], Any]
) -> F64:
    """A track law per side, each terrain's value weighted by its share of the contact
    (crossings blend two soils): ``law(first(s, m), W_s, soil, ...)`` over the ground
    contact ``tracks.ground_length_m`` (the track, or the tyre patches)."""
    a, h = world.arrays, HIDDEN
    L_g, b = world.config.tracks.ground_length_m, world.config.tracks.width_m
    out = np.zeros((2, world.n))
    for k, mdl in enumerate(world.models):
        wk = a["weight"][k]
        m = wk > 0
        for s in range(2):
            out[s, m] += wk[m] * law(
                first(s, m),
                world.w_side[s],
                mdl,
                width_m=b,
                length_m=L_g,
                track_speed=a["v_track"][s, m],
                lateral_speed=v_lat[m],
                v_min=h.slip_v_min,
            )
    return out


def _motor_limited(world: World, v_sprocket: F64, v_ground: F64) -> tuple[F64, F64]:
    """A DC motor turns its sprocket at most at its no-load speed at the supply voltage,
    V / k_e through the gearbox (k_e = k_t in SI units; V the battery's EMF as it drains):
    where the slip law asks more (a command beyond it, a track spinning in soil that gives
    less thrust than the resistance), the sprocket runs at that speed and the ground speed
    follows with the same slip (a driving track at r w (1 - i): it crawls), never above it."""
    h, p, dtr = HIDDEN, world.params, world.config.drivetrain
    dtemp = p["temperature_c"] - h.temp_ref_c
    k_e = dtr.torque_constant_nm_per_a * (1 + h.kt_per_c * dtemp)  # as the currents' k_t
    supply = p["battery_v0"] * (1 - h.battery_drain_per_s * np.arange(world.n) / world.fs)
    v_max = supply / (k_e * dtr.gear_ratio) * dtr.sprocket_radius_m
    over = np.abs(v_sprocket) > v_max
    if not over.any():
        return v_sprocket, v_ground
    capped = np.clip(v_sprocket, -v_max, v_max)
    # the ground speed scaled as its sprocket's (the slip is kept): continuous at the limit
    ratio = np.where(over, capped / np.where(over, v_sprocket, 1.0), 1.0)
    return capped, np.where(over, np.clip(v_ground * ratio, -v_max, v_max), v_ground)


def _drive_currents(world: World) -> None:
    """4. sprocket force = thrust + internal resistance (+ pitch-rate and stone ripple)
    -> torque through radius and gearbox (efficiency) -> current; battery sag."""
    from scipy import signal

    h, a, n, p = HIDDEN, world.arrays, world.n, world.params
    dt = 1.0 / world.fs
    dtr, trk = world.config.drivetrain, world.config.tracks
    v_sprocket, omega = a["v_sprocket"], a["omega"]
    pitch_rate = np.abs(v_sprocket).mean(axis=0) / trk.pitch_m  # chordal frequency [Hz]
    pitch_phase = 2.0 * np.pi * np.cumsum(pitch_rate) * dt + world.rng.uniform(0, 2 * np.pi)
    tension = p["track_tension"] ** h.tension_exponent
    internal = (
        world.w_side[:, None]
        * tension
        * np.array(p["side_friction"])[:, None]
        * (h.internal_coeff + h.internal_coeff_per_speed * np.abs(v_sprocket))
    )
    f_sprocket = a["force"] + internal * smooth_sign(v_sprocket, h.sign_v0)
    ripple = h.chordal_torque * p["ripple_gain"]
    f_sprocket = f_sprocket * (1 + ripple * np.sin(pitch_phase))[None, :]
    pole = np.exp(-1.0 / (h.kick_decay_s * world.fs))  # a stone impact decays over ~kick_decay_s
    for k, mdl in enumerate(world.models):
        if mdl.impulse_rate_hz <= 0:
            continue
        wk = a["weight"][k]
        m = (wk > 0)[None, :] & (np.abs(v_sprocket) > h.slip_v_min)
        rate = mdl.impulse_rate_hz * wk * np.abs(v_sprocket) / sc.PAPER_SPEED_M_S * dt
        hits = (world.rng.uniform(size=(2, n)) < rate) & m
        kicks = hits * world.rng.exponential(mdl.impulse_n, size=(2, n))
        f_sprocket += signal.lfilter([1 - pole], [1, -pole], kicks, axis=1) * np.sign(omega)
    torque = f_sprocket * dtr.sprocket_radius_m
    eff = np.where(torque * omega >= 0, 1.0 / dtr.efficiency, dtr.efficiency)
    dtemp = p["temperature_c"] - h.temp_ref_c
    i0 = dtr.no_load_current_a * (1 + h.i0_per_c * dtemp)
    kt = dtr.torque_constant_nm_per_a * (1 + h.kt_per_c * dtemp)
    current = i0 * smooth_sign(omega * dtr.sprocket_radius_m, h.sign_v0)
    current = current + torque * eff / (dtr.gear_ratio * kt)
    drain = 1 - h.battery_drain_per_s * np.arange(n) * dt
    voltage = p["battery_v0"] * drain - h.battery_r_ohm * np.abs(current).sum(axis=0)
    a.update(
        pitch_rate=pitch_rate,
        pitch_phase=pitch_phase,
        internal=internal,
        current=current,
        voltage=voltage,
    )
