"""The simulated world's hidden constants and the types its stages share (SI units).

:data:`HIDDEN` holds effects the pipeline's models do not know (internal track resistance
that depends on tension and temperature, suspension non-linearity, terrain patchiness,
left/right load imbalance), deliberately not in the vehicle config the pipeline reads.
:class:`SimulatedRun` is what a simulated run delivers; :class:`World` the state that
dynamics.py's stages and sensors.py hand on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracksense.config import VehicleConfig
from tracksense.pipeline.simulate import terrain as tm

__all__ = ["F64", "HIDDEN", "G", "HiddenTruth", "SimulatedRun", "World"]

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


@dataclass
class World:
    """State handed from one stage of ``simulate_run`` to the next (SI units)."""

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
