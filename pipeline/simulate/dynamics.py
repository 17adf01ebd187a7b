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

The simulator's world holds effects the pipeline's models do not (internal track resistance
that depends on tension and temperature, suspension non-linearity, terrain patchiness,
left/right load imbalance); those hidden constants are in :data:`HIDDEN`, deliberately not
in the vehicle config the pipeline reads.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracksense.config import VehicleConfig
from tracksense.errors import ConfigError
from tracksense.pipeline.simulate import scenario as sc
from tracksense.pipeline.simulate import terrain as tm

__all__ = ["HIDDEN", "HiddenTruth", "SimulatedRun", "simulate_run"]

F64 = NDArray[np.float64]
G = tm.G


@dataclass(frozen=True)
class HiddenTruth:
    """Constants of the simulated world that the pipeline is not told (SI units)."""

    internal_coeff: float = 0.15  # loaded internal track resistance / W_s, speed-free part
    internal_coeff_per_speed: float = 0.067  # ... speed part [s/m]
    tension_std: float = 0.08  # relative per-run track tension spread
    tension_exponent: float = 0.6  # internal resistance ~ tension^0.6
    temp_range_c: tuple[float, float] = (8.0, 38.0)
    temp_ref_c: float = 23.0
    i0_per_c: float = -0.006  # no-load current: grease viscosity falls with temperature
    kt_per_c: float = -0.0012  # ferrite magnets lose ~0.12 %/K of flux
    payload_kg: tuple[float, float] = (0.0, 6.0)
    battery_v: tuple[float, float] = (1.03, 1.08)  # x nominal: charge state at the start
    battery_drain_per_s: float = 1.5e-5  # relative open-circuit drop per second
    battery_r_ohm: float = 0.012  # internal resistance of the pack + wiring
    load_imbalance_std: float = 0.025  # left/right normal-load split
    side_friction_std: float = 0.04  # left/right internal-friction mismatch
    speed_loop_hz: float = 1.2  # closed-loop bandwidth of the sprocket speed controller
    speed_loop_damping: float = 0.8
    speed_jitter: float = 0.004  # relative track-speed jitter of the PI loop (low-pass)
    slip_v_min: float = 0.05  # m/s regularises the slip ratio near zero track speed
    sign_v0: float = 0.02  # m/s smooths sign() of a track speed
    sign_w0: float = 0.05  # rad/s smooths sign() of the yaw rate
    roughness_db_std: float = 3.5  # per-run roughness level of the same terrain class
    chordal_db_std: float = 3.5  # per-run pitch-excitation level (pad wear, tension, soil)
    ripple_db_std: float = 4.0  # per-run torque-ripple and speed-jitter level (PI tuning, wear)
    susp_nonlin: float = 40.0  # 1/m: bound/rebound asymmetry (z + k z^2)
    mech_noise: float = 0.05  # m/s^2 broadband drivetrain vibration at 0.75 m/s
    chordal_torque: float = 0.025  # sprocket-force ripple at the pitch rate / mean force
    kick_decay_s: float = 0.015  # decay of a stone impact on the sprocket force
    current_filter_hz: float = 40.0  # RC anti-alias filter of the current sensors
    current_noise_a: float = 0.06
    current_lsb_a: float = 0.01
    voltage_lsb_v: float = 0.01
    speed_noise_rad_s: float = 0.01
    acc_noise_density: float = 60e-6 * 9.80665  # MTi-300: 60 ug/sqrt(Hz)
    gyro_noise_density: float = np.radians(0.01)  # MTi-300: 0.01 deg/s/sqrt(Hz)
    acc_bias_std: float = 0.02
    gyro_bias_std: float = np.radians(0.05)
    gyro_scale_std: float = 0.002
    tilt_std: float = 0.01  # rad: ground slope / IMU mounting
    wobble_rad: float = 0.003  # rad: body pitch/roll wobble while driving
    imu_fine_tick_s: float = 1e-4  # Xsens SampleTimeFine: 0.1 ms ticks


HIDDEN = HiddenTruth()


@dataclass
class SimulatedRun:
    """Arrays of one simulated run (numpy; SI units).

    Motors (``config.sensors.motor_rate_hz``): ``motor_t_ns`` int64, ``current_left/right``
    [A], ``sprocket_speed_left/right`` [rad/s, gearbox output], ``encoder_left/right``
    uint16 counts (wrap at 65536), ``voltage`` [V], ``fault`` int8 (0 = ok).
    IMU (``config.sensors.imu_rate_hz``): ``imu_t_ns`` int64, ``packet_counter`` uint16,
    ``sample_time_fine`` uint32 (0.1 ms ticks), ``acc`` (n, 3) [m/s^2, body x fwd y left
    z up, gravity included], ``gyro`` (n, 3) [rad/s], ``quaternion`` (n, 4) w, x, y, z.
    Ground truth per motor sample: ``label`` (terrain name), ``phase`` (stop / straight /
    turn), ``true_equivalent_track`` [m, NaN outside turns], ``true_mu_r`` [-] (total
    sprocket force / weight, NaN at standstill), ``true_slip_left/right``,
    ``true_yaw_rate`` [rad/s], ``true_speed`` [m/s]; ``params``: the per-run parameters.
    """

    motor_t_ns: NDArray[np.int64]
    current_left: F64
    current_right: F64
    sprocket_speed_left: F64
    sprocket_speed_right: F64
    encoder_left: NDArray[np.uint16]
    encoder_right: NDArray[np.uint16]
    voltage: F64
    fault: NDArray[np.int8]
    imu_t_ns: NDArray[np.int64]
    packet_counter: NDArray[np.uint16]
    sample_time_fine: NDArray[np.uint32]
    acc: F64
    gyro: F64
    quaternion: F64
    label: NDArray[np.str_]
    phase: NDArray[np.str_]
    true_equivalent_track: F64
    true_mu_r: F64
    true_slip_left: F64
    true_slip_right: F64
    true_yaw_rate: F64
    true_speed: F64
    params: dict[str, Any] = field(default_factory=dict)
    # no fault is simulated yet: ``fault`` is all zeros

    @property
    def motor_t_s(self) -> F64:
        """Motor sample times from the run start [s]."""
        return (self.motor_t_ns - self.motor_t_ns[0]) * 1e-9

    @property
    def imu_t_s(self) -> F64:
        """IMU sample times from the run start [s]."""
        return (self.imu_t_ns - self.imu_t_ns[0]) * 1e-9


def _lowpass2(x: F64, *, f_hz: float, zeta: float, fs: float) -> F64:
    """Unit-gain 2nd-order low-pass w^2 / (s^2 + 2 zeta w s + w^2), bilinear, zero initial."""
    from scipy import signal

    w = 2.0 * np.pi * f_hz
    b, a = signal.bilinear([w * w], [1.0, 2.0 * zeta * w, w * w], fs=fs)
    return signal.lfilter(b, a, x)


def _colored(rng: np.random.Generator, n: int, *, f_hz: float, fs: float) -> F64:
    """Unit-variance noise low-passed at ``f_hz`` (1st-order AR)."""
    from scipy import signal

    rho = np.exp(-2.0 * np.pi * f_hz / fs)
    y = signal.lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], rng.standard_normal(n))
    return y


def _patch_field(distance: F64, length_m: float, rng: np.random.Generator) -> F64:
    """Unit-variance spatial field with correlation length ``length_m`` (AR(1) in distance)."""
    from scipy import signal

    dx = 0.05
    m = int(np.ceil((distance.max() - distance.min()) / dx)) + 2
    rho = np.exp(-dx / length_m)
    f = signal.lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], rng.standard_normal(m))
    f = f / max(float(np.std(f)), 1e-9) if m > 50 else f  # short runs: AR(1) is unit already
    return np.interp(distance, distance.min() + dx * np.arange(m), f)


def _smooth_sign(x: F64, x0: float) -> F64:
    return np.tanh(x / x0)


def _hull_filters(
    *, contact_hz: float, contact_zeta: float, fn_hz: float, zeta: float, fs: float
) -> tuple[tuple[F64, F64], tuple[F64, F64]]:
    """Digital (b, a) of the two vertical paths (eqs. 1-4, 19-20, bilinear transform).

    Roughness (base displacement) -> hull acceleration: s^2 G_s(s) G_c(s), where
    G(s) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2) is base-excitation
    transmissibility of the suspension (f_n) and of the hull bounce mode on the terrain
    (``contact_hz``). Track-pitch excitation (a force on the hull, expressed as free-hull
    acceleration) -> hull acceleration: s^2 / (s^2 + 2 zeta_c w_c s + w_c^2).
    """
    from scipy import signal

    wc = 2.0 * np.pi * contact_hz
    ws = 2.0 * np.pi * fn_hz
    hull = [1.0, 2 * contact_zeta * wc, wc * wc]
    num = np.polymul(
        [1.0, 0.0, 0.0], np.polymul([2 * contact_zeta * wc, wc * wc], [2 * zeta * ws, ws * ws])
    )
    den = np.polymul(hull, [1.0, 2 * zeta * ws, ws * ws])
    rough = signal.bilinear(num, den, fs=fs)
    force = signal.bilinear([1.0, 0.0, 0.0], hull, fs=fs)
    return rough, force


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


@dataclass
class _World:
    """State handed from one stage of :func:`simulate_run` to the next (SI units)."""

    config: VehicleConfig
    rng: np.random.Generator
    fs: float
    tidx: NDArray[np.int16]
    names: list[str]
    models: list[tm.TerrainModel]
    params: dict[str, Any]
    mass: float
    w_side: F64
    arrays: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.tidx.size)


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
    world = _World(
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
    acc_z = _vertical_accel(  # 5.
        config,
        world.models,
        tidx,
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
    return _sensors(world, acc_z, phase, duration_s, start_ns)  # 6.


def _check_range(value: tuple[float, float] | None, name: str, *, low: float) -> None:
    if value is None:
        return
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name} must be (low, high), got {value!r}") from err
    if not (np.isfinite(lo) and np.isfinite(hi) and low <= lo <= hi):
        raise ConfigError(f"{name} = {value!r}: need {low:g} <= low <= high")


def _closed_loop(world: _World, u_cmd: F64, w_cmd: F64) -> None:
    """1. closed-loop dynamics of the mean track speed and of the yaw rate."""
    h = HIDDEN
    loop = {"f_hz": h.speed_loop_hz, "zeta": h.speed_loop_damping, "fs": world.fs}
    u = _lowpass2(u_cmd, **loop)
    w = _lowpass2(w_cmd, **loop)
    world.arrays.update(u=u, w=w, accel=np.gradient(u, 1.0 / world.fs))


def _terrain_fields(world: _World) -> None:
    """Per-sample terrain parameters, moisture and patchiness applied."""
    a, n = world.arrays, world.n
    B = world.config.vehicle.gauge_m
    L, b = world.config.tracks.contact_length_m, world.config.tracks.width_m
    dist_guess = np.cumsum(np.abs(a["u"]) + 0.5 * B * np.abs(a["w"])) * (1.0 / world.fs)
    rolling = np.empty(n)
    mu_t = np.empty(n)
    patch_gain = np.empty(n)
    rc_side = np.empty((2, n))
    for k, mdl in enumerate(world.models):
        m = world.tidx == k
        moist = world.params["moisture"][mdl.name] - 0.5 * sum(mdl.moisture)
        patch = mdl.patch_std * _patch_field(dist_guess, mdl.patch_length_m, world.rng)
        rolling[m] = (mdl.rolling_coeff * (1 + mdl.moisture_resistance * moist) * (1 + patch))[m]
        mu_t[m] = (mdl.mu_t * (1 + mdl.moisture_mu_t * moist) * (1 + 0.5 * patch))[m]
        patch_gain[m] = (1 + 2.0 * patch)[m]
        for s in range(2):
            rc = tm.compaction_resistance(world.w_side[s], mdl, width_m=b, length_m=L)
            rc_side[s, m] = float(rc)
    a.update(rolling=rolling, mu_t=mu_t, patch_gain=patch_gain, rc_side=rc_side)


def _ground_forces(world: _World) -> None:
    """2. ground forces per track (left = 0, right = 1); ground speeds V = v_g -/+ w B / 2."""
    h, a = HIDDEN, world.arrays
    B, L = world.config.vehicle.gauge_m, world.config.tracks.contact_length_m
    u, w = a["u"], a["w"]
    sgn_w = _smooth_sign(w, h.sign_w0)
    m_r = tm.lateral_resistance_moment(world.mass * G, a["mu_t"], length_m=L)
    side = np.array([-1.0, 1.0])[:, None]
    v_track = u[None, :] + side * 0.5 * B * w[None, :]
    resist = a["rc_side"] + a["rolling"][None, :] * world.w_side[:, None]
    force = (
        resist * _smooth_sign(v_track, h.sign_v0)
        + 0.5 * world.mass * a["accel"][None, :]
        + side * (m_r * sgn_w / B)[None, :]
    )
    a.update(side=side, v_track=v_track, resist=resist, force=force)


def _slip_and_speeds(world: _World) -> None:
    """3. slip from the thrust-slip law per terrain; sprocket, ground and body speeds."""
    h, a, n = HIDDEN, world.arrays, world.n
    B, L = world.config.vehicle.gauge_m, world.config.tracks.contact_length_m
    b, r = world.config.tracks.width_m, world.config.drivetrain.sprocket_radius_m
    u, w, force, side = a["u"], a["w"], a["force"], a["side"]
    slip = np.zeros((2, n))
    v_lat = np.abs(w) * L / 4.0
    for k, mdl in enumerate(world.models):
        m = world.tidx == k
        for s in range(2):
            slip[s, m] = tm.slip_for_thrust(
                force[s, m],
                world.w_side[s],
                mdl,
                width_m=b,
                length_m=L,
                track_speed=a["v_track"][s, m],
                lateral_speed=v_lat[m],
                v_min=h.slip_v_min,
            )
    slip = np.minimum(slip, 0.95)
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
    # speed-loop jitter on each track (PI loop against load ripple), low-passed
    jitter = np.vstack([_colored(world.rng, n, f_hz=3.0, fs=world.fs) for _ in range(2)])
    jitter *= h.speed_jitter * world.params["jitter_gain"]
    v_sprocket = v_sprocket + np.abs(v_sprocket) * jitter
    v_ground = v_ground + np.abs(v_ground) * jitter
    a.update(
        slip=slip,
        v_sprocket=v_sprocket,
        omega=v_sprocket / r,  # sprocket speed [rad/s]
        yaw_true=(v_ground[1] - v_ground[0]) / B,
        speed_true=0.5 * (v_ground[0] + v_ground[1]),
    )


def _drive_currents(world: _World) -> None:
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
    f_sprocket = a["force"] + internal * _smooth_sign(v_sprocket, h.sign_v0)
    ripple = h.chordal_torque * p["ripple_gain"]
    f_sprocket = f_sprocket * (1 + ripple * np.sin(pitch_phase))[None, :]
    pole = np.exp(-1.0 / (h.kick_decay_s * world.fs))  # a stone impact decays over ~kick_decay_s
    for k, mdl in enumerate(world.models):
        if mdl.impulse_rate_hz <= 0:
            continue
        m = (world.tidx == k)[None, :] & (np.abs(v_sprocket) > h.slip_v_min)
        rate = mdl.impulse_rate_hz * np.abs(v_sprocket) / sc.PAPER_SPEED_M_S * dt
        hits = (world.rng.uniform(size=(2, n)) < rate) & m
        kicks = hits * world.rng.exponential(mdl.impulse_n, size=(2, n))
        f_sprocket += signal.lfilter([1 - pole], [1, -pole], kicks, axis=1) * np.sign(omega)
    torque = f_sprocket * dtr.sprocket_radius_m
    eff = np.where(torque * omega >= 0, 1.0 / dtr.efficiency, dtr.efficiency)
    dtemp = p["temperature_c"] - h.temp_ref_c
    i0 = dtr.no_load_current_a * (1 + h.i0_per_c * dtemp)
    kt = dtr.torque_constant_nm_per_a * (1 + h.kt_per_c * dtemp)
    current = i0 * _smooth_sign(omega * dtr.sprocket_radius_m, h.sign_v0)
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


def _true_mu_ground(world: _World) -> dict[str, float]:
    """Per terrain: external motion resistance / weight, mean over the moving samples."""
    a = world.arrays
    moving = np.abs(a["speed_true"]) > 0.05
    ground = np.abs(a["resist"]).sum(axis=0) / (world.mass * G)
    out = {}
    for k, name in enumerate(world.names):
        m = moving & (world.tidx == k)
        out[name] = float(ground[m].mean()) if m.any() else float("nan")
    return out


def _sensors(
    world: _World, acc_z: F64, phase: NDArray[np.int8], duration_s: float, start_ns: int
) -> SimulatedRun:
    """6. sensor models: noise, bias, quantisation, counters; the run's ground truth."""
    from scipy import signal

    h, a, n, rng, fs = HIDDEN, world.arrays, world.n, world.rng, world.fs
    dtr = world.config.drivetrain
    dt = 1.0 / fs
    fm = float(world.config.sensors.motor_rate_hz)
    nm = round(duration_s * fm)
    tm_s = np.arange(nm) / fm
    ts = np.arange(n) * dt
    at = np.minimum(np.round(tm_s * fs).astype(int), n - 1)

    def motor(x: F64) -> F64:
        return np.interp(tm_s, ts, x)

    # the current sensor's anti-alias RC filter, then the ADC samples at the motor rate
    current, omega = a["current"], a["omega"]
    rc = np.exp(-2.0 * np.pi * h.current_filter_hz / fs)
    current = signal.lfilter([1 - rc], [1, -rc], current, axis=1, zi=current[:, :1] * rc)[0]
    cur = np.vstack([motor(current[0]), motor(current[1])])
    cur = cur + h.current_noise_a * rng.standard_normal(cur.shape)
    cur = np.round(cur / h.current_lsb_a) * h.current_lsb_a
    spd = np.vstack([motor(omega[0]), motor(omega[1])])
    spd = spd + h.speed_noise_rad_s * rng.standard_normal(spd.shape)
    angle = np.cumsum(omega, axis=1) * dt
    counts = np.floor(angle / (2 * np.pi) * dtr.encoder_counts_per_rev).astype(np.int64)
    counts = counts[:, at] + np.array(world.params["encoder_offset"])[:, None]
    enc = np.mod(counts, 65536).astype(np.uint16)
    volt = np.round(motor(a["voltage"]) / h.voltage_lsb_v) * h.voltage_lsb_v

    yaw_true, speed_true = a["yaw_true"], a["speed_true"]
    gyro, acc, quat = _imu(yaw_true, speed_true, acc_z, world.params, rng, fs=fs)
    phase_names = np.array(list(sc.PHASE_CODES))
    turning = (phase == sc.PHASE_CODES[sc.TURN]) & (np.abs(yaw_true) > h.sign_w0)
    v_sprocket, force, slip = a["v_sprocket"], a["force"], a["slip"]
    with np.errstate(divide="ignore", invalid="ignore"):
        b_true = np.where(turning, (v_sprocket[1] - v_sprocket[0]) / yaw_true, np.nan)
        moving = np.abs(speed_true) > 0.05
        total = np.abs(a["resist"] + a["internal"]).sum(axis=0) / (world.mass * G)
        mu_r = np.where(moving, total, np.nan)
    world.params["true_mu_ground"] = _true_mu_ground(world)
    return SimulatedRun(
        motor_t_ns=start_ns + np.round(tm_s * 1e9).astype(np.int64),
        current_left=cur[0],
        current_right=cur[1],
        sprocket_speed_left=spd[0],
        sprocket_speed_right=spd[1],
        encoder_left=enc[0],
        encoder_right=enc[1],
        voltage=volt,
        fault=np.zeros(nm, dtype=np.int8),
        imu_t_ns=start_ns + np.round(ts * 1e9).astype(np.int64),
        packet_counter=np.mod(np.arange(n), 65536).astype(np.uint16),
        sample_time_fine=np.mod(np.round(ts / h.imu_fine_tick_s), 2**32).astype(np.uint32),
        acc=acc,
        gyro=gyro,
        quaternion=quat,
        label=np.array(world.names)[world.tidx[at]],
        phase=phase_names[phase[at]],
        true_equivalent_track=b_true[at],
        true_mu_r=mu_r[at],
        true_slip_left=(np.sign(force[0]) * slip[0])[at],
        true_slip_right=(np.sign(force[1]) * slip[1])[at],
        true_yaw_rate=yaw_true[at],
        true_speed=speed_true[at],
        params=world.params,
    )


def _vertical_accel(
    config: VehicleConfig,
    models: list[tm.TerrainModel],
    tidx: NDArray[np.int16],
    pitch_rate: F64,
    pitch_phase: F64,
    speed: F64,
    gain: F64,
    params: dict[str, Any],
    rng: np.random.Generator,
    *,
    fs: float,
) -> F64:
    """Hull vertical acceleration without gravity [m/s^2] (eqs. 19-20).

    ``gain``: per-sample multiplier of the track-pitch excitation (tension, patchiness).
    """
    from scipy import signal

    h = HIDDEN
    sus, trk = config.suspension, config.tracks
    n = tidx.size
    dist = np.cumsum(np.abs(speed)) / fs
    out = np.zeros(n)
    # chordal impacts grow with the pitch rate; none at standstill
    f_ref = sc.PAPER_SPEED_M_S / trk.pitch_m
    level = np.clip(pitch_rate / f_ref, 0.0, 1.5)
    harm_phase = rng.uniform(0, 2 * np.pi, 4)
    for k, mdl in enumerate(models):
        m = tidx == k
        chord = np.zeros(n)
        for j, kk in enumerate((1, 3, 5, 7)):
            chord += mdl.chordal_accel[j] * np.sin(kk * pitch_phase + harm_phase[j])
        chord *= level * gain
        rough = tm.iso8608_profile(dist, mdl.iso_class, rng, envelope_m=trk.contact_length_m / 2)
        wet = (params["moisture"][mdl.name] - 0.5 * sum(mdl.moisture)) * mdl.moisture_vibration_db
        rough = rough - rough[0]  # no step into the filters at t = 0
        rough *= 10.0 ** ((params["roughness_db"][mdl.name] + wet) / 20.0)
        chord *= 10.0 ** ((params["chordal_db"][mdl.name] + wet) / 20.0)
        (br, ar), (bf, af) = _hull_filters(
            contact_hz=mdl.contact_hz,
            contact_zeta=mdl.contact_damping,
            fn_hz=sus.natural_frequency_hz,
            zeta=sus.damping_ratio,
            fs=fs,
        )
        y = signal.lfilter(br, ar, rough) + signal.lfilter(bf, af, chord)
        out[m] = y[m]
    # bound/rebound asymmetry of the springs: a small even-order term
    out = out + h.susp_nonlin * 1e-3 * out * np.abs(out) / (1.0 + np.abs(out))
    mech = h.mech_noise * np.clip(level, 0.0, 1.5)
    return out + mech * rng.standard_normal(n)


def _imu(
    yaw: F64,
    speed: F64,
    acc_z: F64,
    params: dict[str, Any],
    rng: np.random.Generator,
    *,
    fs: float,
) -> tuple[F64, F64, F64]:
    """Gyro, accelerometer (gravity included, body x fwd y left z up) and quaternion."""
    h = HIDDEN
    n = yaw.size
    # small body pitch/roll from the vertical vibration (front/back and side asymmetry)
    # (2nd-order coloured so that their rates stay smooth), a static tilt from the ground
    motion = np.clip(np.abs(speed) / sc.PAPER_SPEED_M_S, 0.0, 1.5)
    wobble = [_lowpass2(rng.standard_normal(n), f_hz=1.5, zeta=0.7, fs=fs) for _ in range(2)]
    wobble = [x / max(float(np.std(x)), 1e-12) for x in wobble]
    tilt = h.tilt_std * rng.standard_normal(2)
    pitch = tilt[0] + h.wobble_rad * motion * wobble[0] + 0.05 * acc_z / (2 * np.pi * 10) ** 2
    roll = tilt[1] + h.wobble_rad * motion * wobble[1]
    heading = np.cumsum(yaw) / fs
    rates = np.vstack([np.gradient(roll) * fs, np.gradient(pitch) * fs, yaw * params["gyro_scale"]])
    gyro_sd = h.gyro_noise_density * np.sqrt(fs / 2)
    gyro = rates.T + np.array(params["gyro_bias"]) + gyro_sd * rng.standard_normal((n, 3))
    a_x = np.gradient(speed) * fs + G * np.sin(pitch)
    a_y = speed * yaw - G * np.sin(roll)
    a_z = G * np.cos(pitch) * np.cos(roll) + acc_z
    acc_sd = h.acc_noise_density * np.sqrt(fs / 2)
    acc = np.column_stack([a_x, a_y, a_z]) + np.array(params["acc_bias"])
    acc = acc + acc_sd * rng.standard_normal((n, 3))
    # quaternion from ZYX Euler angles (yaw, pitch, roll), w first
    cy, sy = np.cos(heading / 2), np.sin(heading / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    quat = np.column_stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    return gyro, acc, quat
