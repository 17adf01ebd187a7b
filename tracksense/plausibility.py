"""Plausibility ranges of a vehicle file's physical quantities: unit mistakes caught at load.

A key like ``drivetrain.sprocket_radius_m = 110`` (mm written for m) is a valid positive
number, and every feature computed with it is silently wrong (negative rolling resistance,
all windows valid). The ranges below span the ground vehicles tracksense is for, from a
~5 kg robot to a ~5 t tracked vehicle (the mass from a 0.3 kg robot to a 100 t dozer),
each end widened by a margin of ~3-5 so that real vehicles sit well inside. A factor-of-1000
unit mistake (mm for m, g for kg, mA for A,
mV for V, mN m for N m) and most factor-of-100 ones (cm for m, percent for a ratio) land
outside, and the message names the unit that would bring the value into range.

The same first principles give the stream limits a CSV import checks its data against
(:func:`traction_current_limit_a`, :func:`no_load_speed_m_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from tracksense.errors import ConfigError

if TYPE_CHECKING:
    from tracksense.config import VehicleConfig

__all__ = [
    "MAX_GROUND_PRESSURE_PA",
    "MAX_TRACTION_COEFFICIENT",
    "NO_LOAD_SPEED_RANGE_M_S",
    "RANGES",
    "Range",
    "check_vehicle_plausibility",
    "no_load_speed_m_s",
    "traction_current_limit_a",
]

STANDARD_GRAVITY = 9.80665  # m/s^2


@dataclass(frozen=True)
class Range:
    """Plausible [lo, hi] of one key, its unit's name, and the unit mistakes to suggest:
    (name, factor to the key's unit) or "1/x" for an inverted ratio or a period."""

    lo: float
    hi: float
    unit: str
    mistakes: tuple[tuple[str, float], ...] = ()
    symbol: str = ""


_LENGTH = (("mm", 1e-3), ("cm", 1e-2))
_MASS = (("g", 1e-3), ("t", 1e3))
_RATE = (("kHz", 1e3), ("a period in s", -1.0))  # factor -1: the reciprocal
_RATIO_PERCENT = (("percent", 1e-2),)

# Key -> range. Ends: the ~5 kg robot / the ~5 t tracked vehicle, then the margin.
RANGES: dict[str, Range] = {
    # a 0.3 kg Zumo-class robot to a 70 t tank or a 100 t dozer; grams written for kg are
    # caught by the ground pressure (below), which stays within 1 MPa for any of them
    "vehicle.mass_kg": Range(0.1, 200_000.0, "kilograms", _MASS, "kg"),
    # track centre distance: ~0.2 m (5 kg robot) to ~2.2 m (5 t; road limit 2.55 m wide)
    "vehicle.gauge_m": Range(0.1, 4.0, "metres", _LENGTH, "m"),
    # ~0.05 m (small robot) to ~1 m (5 t)
    "vehicle.cg_height_m": Range(0.02, 2.5, "metres", _LENGTH, "m"),
    # wheel/sprocket radius: ~0.03 m (5 kg robot wheel) to ~0.3 m sprocket / 0.5 m wheel (5 t)
    "drivetrain.sprocket_radius_m": Range(0.01, 1.0, "metres", _LENGTH, "m"),
    # 1 (hub motor) to ~100 (5 kg robot gearmotor); micro gearmotors reach 1000
    "drivetrain.gear_ratio": Range(0.5, 2000.0, "a speed-reduction ratio", (("1/x", -1.0),), ""),
    # ~0.002 N m/A (micro motor) to ~2 N m/A (traction motor of a 5 t vehicle)
    "drivetrain.torque_constant_nm_per_a": Range(
        5e-4, 10.0, "N m/A", (("mN m/A", 1e-3), ("N cm/A", 1e-2)), "N m/A"
    ),
    # tens of mA (micro motor) to ~100 A (a 5 t vehicle's 48 V traction motor at no load)
    "drivetrain.no_load_current_a": Range(0.0, 500.0, "amperes", (("mA", 1e-3),), "A"),
    "drivetrain.efficiency": Range(0.1, 1.0, "a fraction", _RATIO_PERCENT, ""),
    # one Li cell (3.7 V) to an 800 V traction pack
    "drivetrain.nominal_voltage_v": Range(1.5, 1000.0, "volts", (("mV", 1e-3),), "V"),
    # track contact (or wheelbase): ~0.15 m (5 kg robot) to ~3 m (5 t; a 60 t tank 4.6 m)
    "tracks.contact_length_m": Range(0.03, 8.0, "metres", _LENGTH, "m"),
    "tracks.ground_contact_length_m": Range(0.01, 8.0, "metres", _LENGTH, "m"),
    # ~0.02 m (small wheel) to ~0.6 m (heavy track)
    "tracks.width_m": Range(0.005, 1.5, "metres", _LENGTH, "m"),
    # link / lug pitch: ~0.01 m (small rubber track) to ~0.2 m (steel track link)
    "tracks.pitch_m": Range(0.002, 0.5, "metres", _LENGTH, "m"),
    # per spring: ~200 N/m (soft, 5 kg robot) to ~1e6 N/m (truck tyre radial stiffness)
    "suspension.spring_stiffness_n_per_m": Range(
        50.0, 5e7, "N/m", (("kN/m or N/mm", 1e3), ("N/cm", 1e2)), "N/m"
    ),
    "suspension.linkage_mass_kg": Range(0.005, 1000.0, "kilograms", _MASS, "kg"),
    "suspension.linkage_length_m": Range(0.005, 2.0, "metres", _LENGTH, "m"),
    "suspension.idle_wheel_radius_m": Range(0.005, 1.0, "metres", _LENGTH, "m"),
    "suspension.idle_wheel_mass_kg": Range(0.005, 1000.0, "kilograms", _MASS, "kg"),
    # body bounce ~1 Hz (5 t) to ~30 Hz (stiff small robot); wheel hop ~10-15 Hz
    "suspension.natural_frequency_hz": Range(
        0.3, 100.0, "hertz", (("rad/s", 1.0 / (2.0 * math.pi)),), "Hz"
    ),
    # 0 (springs only) to critically damped and beyond (2)
    "suspension.damping_ratio": Range(0.0, 2.0, "a ratio", _RATIO_PERCENT, ""),
    # a terrain window needs a few samples a second; 10 kHz upper bound is in config.py
    "sensors.imu_rate_hz": Range(0.5, 1e4, "hertz", _RATE, "Hz"),
    "sensors.motor_rate_hz": Range(0.5, 1e4, "hertz", _RATE, "Hz"),
    # thresholds: a ground robot's speeds stay below ~20 m/s, turn rates below ~3 rad/s
    "segmentation.stop_speed_m_s": Range(0.0, 2.0, "m/s", (("mm/s", 1e-3), ("cm/s", 1e-2)), "m/s"),
    "segmentation.turn_rate_rad_s": Range(
        0.001, 3.0, "rad/s", (("deg/s", math.pi / 180.0), ("mrad/s", 1e-3)), "rad/s"
    ),
    "segmentation.accel_m_s2": Range(0.001, 20.0, "m/s^2", (("mm/s^2", 1e-3),), "m/s^2"),
    # ISO 11898: 10 kbit/s to 1 Mbit/s; a CAN FD data phase up to 8 Mbit/s
    "can.bitrate": Range(5_000.0, 1e7, "bit/s", (("kbit/s", 1e3),), "bit/s"),
    # UART: 1200 baud to the Xsens MTi's 4 Mbaud (and USB-serial's 12 M)
    "imu.baudrate": Range(1_200.0, 1.6e7, "baud", (("kbaud", 1e3),), "baud"),
}

# No-load track speed V / k_e / G * r (k_e = k_t in SI units): a ground robot's top speed is
# 0.1-20 m/s (5 kg robots ~0.5-3 m/s, a 5 t tracked vehicle ~20 m/s); a range 3x wider
# each side keeps estimated motor constants in, and catches a gear ratio or k_t off by 100.
NO_LOAD_SPEED_RANGE_M_S = (0.03, 60.0)

# Most tractive force a side can exert, as a fraction of the vehicle's weight: rubber on dry
# asphalt ~1, grousers in firm soil ~1.2; 2 leaves room for the weight shifting onto one
# side and for accelerating the drivetrain's own inertia.
MAX_TRACTION_COEFFICIENT = 2.0

# Mean ground pressure, weight over the two tracks' contact (length x width) [Pa]: a
# robot's rubber tracks ~5-20 kPa, a tank ~100 kPa, a loaded truck's tyres over its
# wheelbase x tyre width ~150 kPa. Grams written for kilograms give 1000x that.
MAX_GROUND_PRESSURE_PA = 1.5e6


def _suggest(value: float, r: Range) -> str:
    """The unit mistake whose conversion brings ``value`` into ``r`` ("(mm?)"), or "". Of
    several, the one landing nearest the middle of the range (log scale): 611 for 0.611 m
    reads as mm, not as cm (6.11 m)."""
    middle = math.sqrt((r.lo if r.lo > 0 else r.hi * 1e-3) * r.hi)
    best, distance = "", math.inf
    for name, factor in r.mistakes:
        fixed = (1.0 / value if value else math.inf) if factor < 0 else value * factor
        if r.lo <= fixed <= r.hi and fixed > 0 and abs(math.log(fixed / middle)) < distance:
            best, distance = name, abs(math.log(fixed / middle))
    return f" ({best}?)" if best else ""


def _lookup(config: VehicleConfig, key: str) -> float:
    table, _, name = key.partition(".")
    return float(getattr(getattr(config, table), name))


def no_load_speed_m_s(config: VehicleConfig) -> float:
    """Track speed [m/s] at which the motor's back-EMF reaches the nominal voltage."""
    d = config.drivetrain
    return d.nominal_voltage_v / d.torque_constant_nm_per_a / d.gear_ratio * d.sprocket_radius_m


def traction_current_limit_a(config: VehicleConfig) -> float:
    """Motor current [A] of one side that pushes with MAX_TRACTION_COEFFICIENT times the
    vehicle's weight: beyond it the tracks slip, so a sustained current above it is no
    current this drive carries."""
    d = config.drivetrain
    per_newton = d.sprocket_radius_m / (d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a)
    return d.no_load_current_a + MAX_TRACTION_COEFFICIENT * config.vehicle.weight_n * per_newton


def check_vehicle_plausibility(config: VehicleConfig, where: str) -> None:
    """ConfigError (one line naming the key, the value and the likely unit mistake) for a
    quantity outside its plausible range, or a drivetrain whose constants together give an
    impossible top speed."""
    for key, r in RANGES.items():
        table, _, name = key.partition(".")
        if getattr(getattr(config, table), name) is None:  # an optional key left unset
            continue
        value = _lookup(config, key)
        if not r.lo <= value <= r.hi:
            raise ConfigError(
                f"{where}: {key} = {value:g}: implausible for {r.unit}{_suggest(value, r)}; "
                f"ground vehicles have {r.lo:g}-{r.hi:g} {r.symbol}".rstrip()
            )
    mass = config.vehicle.mass_kg
    for key in ("suspension.linkage_mass_kg", "suspension.idle_wheel_mass_kg"):
        if _lookup(config, key) >= mass:
            raise ConfigError(
                f"{where}: {key} = {_lookup(config, key):g}: not below vehicle.mass_kg = "
                f"{mass:g} (one part outweighs the vehicle: a unit mistake?)"
            )
    area = 2.0 * config.tracks.ground_length_m * config.tracks.width_m
    length_key = (
        "contact_length_m" if config.tracks.ground_contact_length_m is None
        else "ground_contact_length_m"
    )  # fmt: skip
    pressure = config.vehicle.weight_n / area
    if pressure > MAX_GROUND_PRESSURE_PA:
        raise ConfigError(
            f"{where}: vehicle.mass_kg = {mass:g} on 2 x tracks.{length_key} x width_m = "
            f"{area:.3g} m^2 is {pressure / 1e3:.3g} kPa of ground pressure, beyond any ground "
            f"vehicle's {MAX_GROUND_PRESSURE_PA / 1e3:g} kPa: a mass in g, or lengths in m "
            "written too small?"
        )
    speed = no_load_speed_m_s(config)
    lo, hi = NO_LOAD_SPEED_RANGE_M_S
    if not lo <= speed <= hi:
        raise ConfigError(
            f"{where}: drivetrain: nominal_voltage_v / torque_constant_nm_per_a / gear_ratio "
            f"* sprocket_radius_m = {speed:.3g} m/s no-load track speed, outside the "
            f"{lo:g}-{hi:g} m/s of a ground vehicle: check the units of these keys"
        )
