"""Units of DBC signals: factors from a signal's own unit string to the pipeline's units.

A DBC says what its values are in (``"A"``, ``"mA"``, ``"rpm"``, ``"rev"``...); the decoder
multiplies by these factors to get amperes, volts and sprocket rad/s, and the encoder of
the simulator divides by them. An unknown unit stops with one line naming the signal and
the unit, never a silent factor of one.
"""

from __future__ import annotations

import math

from cantools.database.can.signal import Signal

from tracksense.config import VehicleConfig
from tracksense.errors import ConfigError

__all__ = ["encoder_scale", "role_factor", "speed_factor"]

# Native speed unit -> rad/s.
_ANGULAR_UNITS = {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi}
# A DBC signal's own unit string -> the pipeline's unit (A, V; speeds in rad/s or m/s).
# An empty unit is the base unit; any other string is refused by role_factor.
_CURRENT_UNITS = {
    "": 1.0,
    "A": 1.0,
    "Amp": 1.0,
    "Amps": 1.0,
    "mA": 1e-3,
    "cA": 1e-2,
    "dA": 0.1,
    "kA": 1e3,
}
_VOLTAGE_UNITS = {"": 1.0, "V": 1.0, "Volt": 1.0, "Volts": 1.0, "mV": 1e-3, "cV": 1e-2, "dV": 0.1}
_SPEED_UNITS = {
    "rad/s": 1.0,
    "mrad/s": 1e-3,
    "deg/s": math.pi / 180.0,
    "rpm": 2.0 * math.pi / 60.0,
    "RPM": 2.0 * math.pi / 60.0,
    "rev/min": 2.0 * math.pi / 60.0,
    "rev/s": 2.0 * math.pi,
    "rps": 2.0 * math.pi,
    "m/s": 1.0,
    "mm/s": 1e-3,
    "cm/s": 1e-2,
    "km/h": 1.0 / 3.6,
}
_LINEAR_SPEED = {"m/s", "mm/s", "cm/s", "km/h"}
# Encoder positions: turns per unit ("" and counts: the drivetrain's counts per rev).
_POSITION_UNITS = {"rev": 1.0, "turns": 1.0, "deg": 1.0 / 360.0, "rad": 1.0 / (2.0 * math.pi)}
_COUNT_UNITS = {"", "counts", "count", "cnt", "ticks", "tick", "pulses", "inc"}


def _where(config: VehicleConfig) -> str:
    return config.source or "<config>"


def speed_factor(config: VehicleConfig, signal: Signal | None = None) -> float:
    """Factor from the controller's speed unit to sprocket rad/s: the DBC signal's own unit
    when it has one (``can.speed_unit`` then must be that unit or left at its default
    ``rad/s``), else ``can.speed_unit``. ConfigError (one line) for an unknown unit or a
    conflict."""
    unit = config.can.speed_unit
    dbc_unit = (signal.unit or "").strip() if signal is not None else ""
    if dbc_unit:
        if dbc_unit not in _SPEED_UNITS:
            raise ConfigError(
                f"{_where(config)}: DBC signal {signal.name} has unit {dbc_unit!r}, not a "
                f"speed unit tracksense knows ({', '.join(_SPEED_UNITS)})"
            )
        if unit not in (dbc_unit, "rad/s"):
            raise ConfigError(
                f"{_where(config)}: DBC signal {signal.name} is in {dbc_unit!r} but "
                f"can.speed_unit = {unit!r}; remove can.speed_unit or make them agree"
            )
        k = _SPEED_UNITS[dbc_unit]
        if dbc_unit in _LINEAR_SPEED:
            if config.can.speed_on_motor_shaft:
                raise ConfigError(
                    f"{_where(config)}: DBC signal {signal.name} is a track speed "
                    f"({dbc_unit}); can.speed_on_motor_shaft must be false"
                )
            return k / config.drivetrain.sprocket_radius_m
        return k / config.drivetrain.gear_ratio if config.can.speed_on_motor_shaft else k
    if unit == "m/s":
        if config.can.speed_on_motor_shaft:
            raise ConfigError(
                f"{_where(config)}: can.speed_unit = 'm/s' is a track speed; "
                "can.speed_on_motor_shaft must be false"
            )
        return 1.0 / config.drivetrain.sprocket_radius_m
    k = _ANGULAR_UNITS[unit]
    return k / config.drivetrain.gear_ratio if config.can.speed_on_motor_shaft else k


def encoder_scale(config: VehicleConfig, signal: Signal) -> tuple[float, int]:
    """(sprocket rad per count, wrap modulus or 0) of an encoder signal."""
    # A signal in turns/deg/rad says so; counts (or no unit) per turn from the drivetrain.
    unit = (signal.unit or "").strip()
    if unit in _POSITION_UNITS:
        k = 2.0 * math.pi * _POSITION_UNITS[unit]
    elif unit in _COUNT_UNITS:
        k = 2.0 * math.pi / float(config.drivetrain.encoder_counts_per_rev)
    else:
        raise ConfigError(
            f"{_where(config)}: DBC signal {signal.name} has unit {unit!r}, not an encoder "
            f"unit tracksense knows ({', '.join([*_POSITION_UNITS, *sorted(_COUNT_UNITS - {''})])})"
        )
    if config.can.speed_on_motor_shaft:
        k /= config.drivetrain.gear_ratio
    # Integer counters wrap at 2**bits: the signal's width, or fewer if the config says so.
    modulus = 0 if signal.is_float else 2 ** min(signal.length, config.can.encoder_bits)
    return k, modulus


def role_factor(config: VehicleConfig, role: str, signal: Signal) -> float:
    """Factor from a current/voltage/speed role's DBC value to A, V or sprocket rad/s, by
    the signal's own unit string; ConfigError (one line naming the signal and the unit)
    for a unit tracksense does not know."""
    if role.startswith("speed"):
        return speed_factor(config, signal)
    table, what = (
        (_CURRENT_UNITS, "current") if role.startswith("current") else (_VOLTAGE_UNITS, "voltage")
    )
    unit = (signal.unit or "").strip()
    if unit not in table:
        raise ConfigError(
            f"{_where(config)}: DBC signal {signal.name} ({role}) has unit {unit!r}, not a "
            f"{what} unit tracksense knows ({', '.join(u for u in table if u)})"
        )
    return table[unit]
