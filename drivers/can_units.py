"""Units of DBC signals: factors from a signal's own unit string to the pipeline's units.

A DBC says what its values are in (``"A"``, ``"mA"``, ``"rpm"``, ``"rev"``...); the decoder
multiplies by these factors to get amperes, volts and sprocket rad/s, and the encoder of
the simulator divides by them. An unknown unit stops with one line naming the signal and
the unit, never a silent factor of one.
"""

from __future__ import annotations

import contextlib
import math

from cantools.database.can.signal import Signal

from tracksense.config import VehicleConfig
from tracksense.errors import ConfigError

__all__ = ["encoder_scale", "role_factor", "speed_factor"]

# Native speed unit -> rad/s.
_ANGULAR_UNITS = {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi}
_RPM = 2.0 * math.pi / 60.0
# A DBC signal's own unit string -> the pipeline's unit (A, V; speeds in rad/s or m/s).
# Looked up stripped and lower-cased (DBC writers spell "Amps", "RPM", "Counts"); an empty
# unit is the base unit; any other string is refused by role_factor.
_CURRENT_UNITS = {
    "": 1.0,
    "a": 1.0,
    "amp": 1.0,
    "amps": 1.0,
    "ampere": 1.0,
    "amperes": 1.0,
    "ma": 1e-3,
    "ca": 1e-2,
    "da": 0.1,
    "ka": 1e3,
}
_VOLTAGE_UNITS = {"": 1.0, "v": 1.0, "volt": 1.0, "volts": 1.0, "mv": 1e-3, "cv": 1e-2, "dv": 0.1}
_SPEED_UNITS = {
    "rad/s": 1.0,
    "rad/sec": 1.0,
    "mrad/s": 1e-3,
    "deg/s": math.pi / 180.0,
    "deg/sec": math.pi / 180.0,
    "°/s": math.pi / 180.0,
    "rpm": _RPM,
    "rev/min": _RPM,
    "r/min": _RPM,
    "1/min": _RPM,  # Vector's and DIN's spelling of rpm
    "u/min": _RPM,  # German "Umdrehungen pro Minute"
    "min^-1": _RPM,
    "min-1": _RPM,
    "rev/s": 2.0 * math.pi,
    "rev/sec": 2.0 * math.pi,
    "rps": 2.0 * math.pi,
    "m/s": 1.0,
    "mm/s": 1e-3,
    "cm/s": 1e-2,
    "km/h": 1.0 / 3.6,
}
_LINEAR_SPEED = {"m/s", "mm/s", "cm/s", "km/h"}
# Encoder positions: turns per unit ("" and counts: the drivetrain's counts per rev).
_POSITION_UNITS = {
    "rev": 1.0,
    "revs": 1.0,
    "revolutions": 1.0,
    "turn": 1.0,
    "turns": 1.0,
    "deg": 1.0 / 360.0,
    "°": 1.0 / 360.0,
    "rad": 1.0 / (2.0 * math.pi),
}
_COUNT_UNITS = {
    "",
    "counts",
    "count",
    "cnt",
    "cnts",
    "ticks",
    "tick",
    "pulses",
    "pulse",
    "inc",
    "inc.",
    "incr",
    "increments",
    "steps",
}


def _key(unit: str | None) -> str:
    key = (unit or "").strip()
    # cantools reads a DBC as cp1252 (Vector's encoding): a UTF-8 file's "°" arrives as "Â°"
    with contextlib.suppress(UnicodeError):
        key = key.encode("cp1252").decode("utf-8")
    return key.lower()


def _where(config: VehicleConfig) -> str:
    """The DBC file a unit came from (the vehicle TOML if the DBC cannot be found)."""
    try:
        return str(config.dbc_path())
    except ConfigError:  # no DBC file: load_dbc reports that
        return config.source or "<config>"


def speed_factor(config: VehicleConfig, signal: Signal | None = None) -> float:
    """Factor from the controller's speed unit to sprocket rad/s: the DBC signal's own unit
    when it has one (the DBC is the bus's own description: ``can.speed_unit`` left at its
    default ``rad/s`` yields to it; another value must be the same unit, compared by
    factor), else ``can.speed_unit``. ConfigError (one line) for an unknown unit or a
    conflict."""
    unit = config.can.speed_unit
    dbc_unit = (signal.unit or "").strip() if signal is not None else ""
    if dbc_unit:
        key = _key(dbc_unit)
        if key not in _SPEED_UNITS:
            raise ConfigError(
                f"{_where(config)}: DBC signal {signal.name} has unit {dbc_unit!r}, not a "
                f"speed unit tracksense knows ({', '.join(_SPEED_UNITS)})"
            )
        k = _SPEED_UNITS[key]
        linear = key in _LINEAR_SPEED
        cfg_k = 1.0 if unit == "m/s" else _ANGULAR_UNITS[unit]
        same = (unit == "m/s") == linear and math.isclose(cfg_k, k, rel_tol=1e-12)
        if unit != "rad/s" and not same:
            raise ConfigError(
                f"{_where(config)}: DBC signal {signal.name} is in {dbc_unit!r} but "
                f"can.speed_unit = {unit!r}; remove can.speed_unit or make them agree"
            )
        if linear:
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
                f"{config.source or '<config>'}: can.speed_unit = 'm/s' is a track speed; "
                "can.speed_on_motor_shaft must be false"
            )
        return 1.0 / config.drivetrain.sprocket_radius_m
    k = _ANGULAR_UNITS[unit]
    return k / config.drivetrain.gear_ratio if config.can.speed_on_motor_shaft else k


def encoder_scale(config: VehicleConfig, signal: Signal) -> tuple[float, int]:
    """(sprocket rad per count, wrap modulus or 0) of an encoder signal."""
    # A signal in turns/deg/rad says so; counts (or no unit) per turn from the drivetrain.
    unit = (signal.unit or "").strip()
    if _key(unit) in _POSITION_UNITS:
        k = 2.0 * math.pi * _POSITION_UNITS[_key(unit)]
    elif _key(unit) in _COUNT_UNITS:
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
    if _key(unit) not in table:
        raise ConfigError(
            f"{_where(config)}: DBC signal {signal.name} ({role}) has unit {unit!r}, not a "
            f"{what} unit tracksense knows ({', '.join(u for u in table if u)})"
        )
    return table[_key(unit)]
