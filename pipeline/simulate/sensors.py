"""What the simulated vehicle's sensors deliver (steps 5-6 of dynamics.py).

:func:`vertical_accel`: the hull's vertical acceleration at the IMU (track-pitch chordal
excitation and ISO 8608 roughness through the pad-terrain contact mode and the suspension,
seed 002 eqs. 1-4, 19-20); :func:`sensor_readings`: the motor controller's and the IMU's
sensor models (anti-alias filter, noise, bias, quantisation, counters) and the run's ground
truth, as a :class:`~tracksense.pipeline.simulate.world.SimulatedRun`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracksense.config import VehicleConfig
from tracksense.pipeline.simulate import scenario as sc
from tracksense.pipeline.simulate import terrain as tm
from tracksense.pipeline.simulate.signals import lowpass2
from tracksense.pipeline.simulate.world import F64, HIDDEN, G, SimulatedRun, World

__all__ = ["sensor_readings", "vertical_accel"]


def _true_mu_ground(world: World) -> dict[str, float]:
    """Per terrain: external motion resistance / weight, mean over the moving samples."""
    a = world.arrays
    moving = np.abs(a["speed_true"]) > 0.05
    ground = np.abs(a["resist"]).sum(axis=0) / (world.mass * G)
    out = {}
    for k, name in enumerate(world.names):
        m = moving & (world.tidx == k)
        out[name] = float(ground[m].mean()) if m.any() else float("nan")
    return out


def sensor_readings(
    world: World, acc_z: F64, phase: NDArray[np.int8], duration_s: float, start_ns: int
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


def vertical_accel(
    config: VehicleConfig,
    models: list[tm.TerrainModel],
    weight: F64,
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

    ``weight``: (terrains, n) share of the contact patch on each terrain
    (:func:`~.scenario.crossing_weights`); ``gain``: per-sample multiplier of the
    track-pitch excitation (tension, patchiness).
    """
    from scipy import signal

    h = HIDDEN
    sus, trk = config.suspension, config.tracks
    n = weight.shape[1]
    dist = np.cumsum(np.abs(speed)) / fs
    out = np.zeros(n)
    # chordal impacts grow with the pitch rate; none at standstill
    f_ref = sc.PAPER_SPEED_M_S / trk.pitch_m
    level = np.clip(pitch_rate / f_ref, 0.0, 1.5)
    harm_phase = rng.uniform(0, 2 * np.pi, 4)
    for k, mdl in enumerate(models):
        m = weight[k] > 0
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
        out[m] += (weight[k] * y)[m]  # a pure sample gets its terrain's response exactly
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
    wobble = [lowpass2(rng.standard_normal(n), f_hz=1.5, zeta=0.7, fs=fs) for _ in range(2)]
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
