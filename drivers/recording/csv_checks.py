"""Unit checks of an imported CSV stream against what the vehicle file says is possible.

A layout declaring ``time_unit = "s"`` for times in ms, or ``unit = "A"`` for currents in
mA, gives numbers every later stage accepts: a 14 h recording at 0.1 Hz, currents of
5000 A. These checks run on each stream after its cleaning (``csv_layout.write_run``):

- **rate**: the measured sample rate (median time step) against the vehicle's nominal
  ``sensors`` rate. Off by ~1000 (a factor 1000 of another time unit puts it within 3x of
  nominal) is a time-unit mistake and skips the run: every window would be wrong. Off by
  more than 10x otherwise is a warning (the wrong vehicle file?); smaller offsets are the
  feature extractor's rate warning.
- **current**: the median |current| of a column beyond the most the drive can carry skips
  the run. The limit is the current that pushes one side with twice the vehicle's weight
  (``plausibility.traction_current_limit_a``; beyond it the tracks slip), or the range of
  the DBC current signal when the vehicle file maps one and it is lower: the driver can
  report no more.
- **acceleration**: a ground vehicle's median |a| is gravity, ~1 g. A median above 3 g
  (sustained, impossible) skips the run; a median of 1.00 +- 0.25 m/s^2 (gravity read in
  g) is a warning; a sample beyond 200 g (no ground-vehicle IMU's range reaches it: MEMS
  parts +-16 g, Xsens MTi +-20 g, shock accelerometers 200 g) is a warning.
- **yaw rate and track speed**: a 99th percentile above 3x the vehicle's no-load limits
  (track speed V / k_t / G * r, yaw rate 2 v / gauge) is a warning naming the unit that
  fits.

Each message is one line naming the file, the column and the likely unit.
"""

from __future__ import annotations

import math

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.recording.csv_layout import (
    STANDARD_GRAVITY,
    TIME_UNITS,
    UNITS,
    RunReport,
    SkipRun,
    StreamLayout,
)
from tracksense.plausibility import no_load_speed_m_s, traction_current_limit_a

__all__ = [
    "MAX_IMU_G",
    "check_imu",
    "check_motors",
    "check_rate",
    "current_limit_a",
]

# A time-unit mistake is a power of 1000; the corrected rate lands within this of nominal.
UNIT_RATE_TOLERANCE = 3.0
# Beyond this factor off nominal without a unit to explain it: a warning.
RATE_WARN_FACTOR = 10.0
MAX_SUSTAINED_G = 3.0  # median |a| above it: no ground vehicle sustains it
MAX_IMU_G = 200.0  # a sample above it: no ground-vehicle IMU's range reaches it
GRAVITY_AS_G = (0.75, 1.25)  # median |a| [m/s^2] that reads as gravity given in g
# A 99th percentile this far above the no-load speed or yaw rate is another unit.
KINEMATIC_MARGIN = 3.0


def _median_step_hz(t_ns: np.ndarray) -> float | None:
    dt = np.diff(t_ns)
    dt = dt[dt > 0]
    return None if len(dt) < 2 else 1e9 / float(np.median(dt))


def check_rate(
    t_ns: np.ndarray,
    stream: StreamLayout,
    vehicle: VehicleConfig,
    rate_key: str,
    name: str,
    prefix: str,
    report: RunReport,
) -> None:
    """SkipRun when the stream's rate is a time-unit mistake off the vehicle's nominal
    ``sensors.<rate_key>``; a warning in ``report`` when it is far off for another reason."""
    measured = _median_step_hz(t_ns)
    if measured is None:
        return
    nominal = float(getattr(vehicle.sensors, rate_key))
    ratio = measured / nominal
    if 1.0 / RATE_WARN_FACTOR <= ratio <= RATE_WARN_FACTOR:
        return
    declared = TIME_UNITS[stream.time_unit]
    # the rate under each other time unit: dt in that unit is declared / unit times longer
    fits = {u: measured * declared / ns for u, ns in TIME_UNITS.items() if u != stream.time_unit}
    unit = min(fits, key=lambda u: abs(math.log(fits[u] / nominal)))
    said = (
        f"{name}: column {stream.time_column}: {measured:.3g} Hz measured against the "
        f"nominal {nominal:g} Hz (sensors.{rate_key} of {vehicle.source or vehicle.name})"
    )
    if 1.0 / UNIT_RATE_TOLERANCE <= fits[unit] / nominal <= UNIT_RATE_TOLERANCE:
        raise SkipRun(
            f"{said}: times in {unit}, not {stream.time_unit}? (time_unit = {unit!r} "
            f"gives {fits[unit]:.3g} Hz)"
        )
    report.count(
        f"{prefix}_rate_off", 1, f"{said}, {ratio:.3g}x: the wrong vehicle file or time_unit?"
    )


def current_limit_a(vehicle: VehicleConfig) -> tuple[float, str]:
    """Most current [A] one side's motor can carry, and where the figure comes from."""
    limit = traction_current_limit_a(vehicle)
    how = f"that pushes one side of {vehicle.name} with 2x its weight (its tracks slip first)"
    refs = [vehicle.can.signals.get(r) for r in ("current_left", "current_right")]
    if not all(refs):
        return limit, how
    from tracksense.drivers.can_bus import load_dbc, resolve_roles
    from tracksense.drivers.can_units import role_factor

    roles = resolve_roles(vehicle, load_dbc(vehicle.dbc_path()))
    for role in ("current_left", "current_right"):
        _, signal = roles[role]
        ends = [abs(float(x)) for x in (signal.minimum, signal.maximum) if x is not None]
        if ends:
            dbc = max(ends) * role_factor(vehicle, role, signal)
            if dbc < limit:
                limit, how = dbc, f"range of DBC signal {signal.name} ({vehicle.can.dbc})"
    return limit, how


def _declared(stream: StreamLayout, role: str) -> tuple[str, str, float]:
    """(column, declared unit, its factor to SI) of a role."""
    for column, spec in stream.columns.items():
        if spec.role == role:
            unit = spec.unit or next(iter(UNITS[role]))
            return column, unit, spec.scale * UNITS[role][unit]
    raise KeyError(role)


def check_motors(
    values: dict[str, np.ndarray],
    track_speed: dict[str, np.ndarray],
    stream: StreamLayout,
    vehicle: VehicleConfig,
    name: str,
    report: RunReport,
) -> None:
    """SkipRun for a current column whose median is beyond the drive's limit; a warning
    for track speeds far beyond the vehicle's no-load speed."""
    limit, how = current_limit_a(vehicle)
    for role in ("current_left", "current_right"):
        x = np.abs(values[role][np.isfinite(values[role])])
        if len(x) == 0:
            continue
        median = float(np.median(x))
        if median <= limit:
            continue
        column, unit, factor = _declared(stream, role)
        other = [u for u, f in UNITS[role].items() if u != unit and median * f / factor <= limit]
        guess = f"values in {other[0]}?" if other else "check its unit and scale"
        raise SkipRun(
            f"{name}: column {column}: median |current| {median:.4g} A, beyond the "
            f"{limit:.3g} A {how}; unit {unit!r} declared: {guess}"
        )
    v_max = KINEMATIC_MARGIN * no_load_speed_m_s(vehicle)
    for side in ("left", "right"):
        v = np.abs(track_speed[side][np.isfinite(track_speed[side])])
        if len(v) == 0 or (p99 := float(np.percentile(v, 99))) <= v_max:
            continue
        column, unit, _ = _declared(stream, f"speed_{side}")
        report.count(
            "motors_speed_implausible",
            1,
            f"{name}: column {column}: 99th percentile track speed {p99:.3g} m/s is over "
            f"{KINEMATIC_MARGIN:g}x the no-load speed {v_max / KINEMATIC_MARGIN:.3g} m/s of "
            f"{vehicle.name}; unit {unit!r} declared: mm/s, rpm or another unit?",
        )


def check_imu(
    acc: np.ndarray,
    gyro_z: np.ndarray,
    stream: StreamLayout,
    vehicle: VehicleConfig,
    name: str,
    report: RunReport,
) -> None:
    """SkipRun for a sustained acceleration no ground vehicle has; warnings for gravity
    read in g, samples beyond any IMU's range, and yaw rates beyond the vehicle's."""
    magnitude = np.linalg.norm(acc, axis=1)
    magnitude = magnitude[np.isfinite(magnitude)]
    if len(magnitude) == 0:
        return
    column, unit, factor = _declared(stream, "az")
    median = float(np.median(magnitude))
    g = STANDARD_GRAVITY
    if median > MAX_SUSTAINED_G * g:
        raw = median / factor  # the median in the file's numbers
        guess = (
            'in m/s^2 (unit = "m/s^2")?'
            if unit == "g" and 0.5 * g <= raw <= 2 * g
            else 'in mg (unit = "g", scale = 0.001)?'
            if 500 <= raw <= 2000
            else "check their unit and scale"
        )
        raise SkipRun(
            f"{name}: column {column} (and the other acceleration columns): median |a| "
            f"{median:.4g} m/s^2 = {median / g:.3g} g, more than a ground vehicle sustains "
            f"({MAX_SUSTAINED_G:g} g; gravity alone is 1 g); unit {unit!r} declared: {guess}"
        )
    if unit != "g" and GRAVITY_AS_G[0] <= median <= GRAVITY_AS_G[1]:
        report.count(
            "imu_acc_unit",
            1,
            f"{name}: column {column}: median |a| {median:.3g} m/s^2, which is gravity if "
            f'the values are in g: unit = "g"? (or a gravity-free acceleration output)',
        )
    peak = float(magnitude.max())
    if peak > MAX_IMU_G * g:
        n = int((magnitude > MAX_IMU_G * g).sum())
        report.count(
            "imu_acc_beyond_range",
            n,
            f"{name}: column {column}: {n} sample(s) with |a| over {MAX_IMU_G:g} g (max "
            f"{peak / g:.3g} g), beyond any ground-vehicle IMU's range: unit {unit!r}?",
        )
    yaw_max = 2.0 * no_load_speed_m_s(vehicle) / vehicle.vehicle.gauge_m
    w = np.abs(gyro_z[np.isfinite(gyro_z)])
    if len(w) and (p99 := float(np.percentile(w, 99))) > KINEMATIC_MARGIN * yaw_max:
        column, unit, _ = _declared(stream, "gz")
        report.count(
            "imu_gyro_implausible",
            1,
            f"{name}: column {column}: 99th percentile |yaw rate| {p99:.3g} rad/s is over "
            f"{KINEMATIC_MARGIN:g}x the {yaw_max:.3g} rad/s {vehicle.name} spins at (2 "
            f"no-load track speeds / gauge); unit {unit!r} declared: deg/s?",
        )
