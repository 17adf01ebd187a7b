"""The simulator's side of the CAN motor profile: controller cycles encoded to CAN frames.

Through the vehicle config's DBC and role mapping with cantools, as
:class:`~tracksense.drivers.can_bus.MotorDecoder` decodes them; values are range-checked
against the DBC before encoding, so a frame never carries a silently clipped value.
"""

from __future__ import annotations

import cantools
import numpy as np
from cantools.database import Database, Message
from cantools.database.can.signal import Signal
from numpy.typing import ArrayLike

from tracksense.config import VehicleConfig
from tracksense.drivers.can_bus import (
    COUNTER_PREFIX,
    FAULT_PREFIX,
    load_dbc,
    resolve_roles,
    role_factor,
    signal_filler,
)
from tracksense.drivers.samples import CanFrame
from tracksense.errors import ConfigError, ProtocolError

__all__ = ["encode_motor_frames"]


def _check_range(message: Message, signal: Signal, x: np.ndarray) -> None:
    ref = f"{message.name}.{signal.name}"
    bad = ~np.isfinite(x)
    lo, hi = signal.minimum, signal.maximum
    half = abs(float(signal.scale)) / 2 if not signal.is_float else 0.0
    if lo is not None:
        bad |= x < lo - half
    if hi is not None:
        bad |= x > hi + half
    if bad.any():
        i = int(np.argmax(bad))
        raise ProtocolError(
            f"{ref}: value {float(x[i]):.6g} at index {i} is not finite or outside [{lo}, {hi}] "
            f"{signal.unit or ''}".rstrip()
        )


def encode_motor_frames(
    config: VehicleConfig,
    *,
    t_ns: ArrayLike,
    current_left: ArrayLike,
    current_right: ArrayLike,
    sprocket_speed_left: ArrayLike | None = None,
    sprocket_speed_right: ArrayLike | None = None,
    encoder_left: ArrayLike | None = None,
    encoder_right: ArrayLike | None = None,
    voltage: ArrayLike | None = None,
    fault: ArrayLike | None = None,
    channel: str = "",
    db: Database | None = None,
) -> list[CanFrame]:
    """Encode controller cycles to CAN frames with cantools, through the config's DBC and roles.

    Parameters
    ----------
    config
        Vehicle config (DBC, role mapping, speed unit, drivetrain constants).
    t_ns
        (n,) int ns, the send time of each cycle; every message of cycle i gets ``t_ns[i]``.
    current_left, current_right
        (n,) motor currents in A.
    sprocket_speed_left, sprocket_speed_right
        (n,) sprocket speeds in rad/s; converted to ``can.speed_unit`` (and to the motor shaft
        when ``can.speed_on_motor_shaft``). Required when a speed role is mapped.
    encoder_left, encoder_right
        (n,) raw encoder counts as the controller counts them (any integer; wrapped to the
        signal's 2**bits here). Required when an encoder role is mapped.
    voltage
        (n,) bus voltage in V. Required when the voltage role is mapped.
    fault
        (n,) status bits written to every ``Fault*`` signal of the role messages; default 0.
    channel
        Channel name stored in the frames.
    db
        Pre-loaded database; default: load ``config.dbc_path()``.

    Returns
    -------
    list of CanFrame
        Cycle by cycle, each cycle's messages in frame-id order. ``Counter*`` signals roll
        over mod 2**bits from 0; signals no role feeds get their DBC initial value (else 0).

    Raises
    ------
    ConfigError
        Bad role mapping, or a mapped role without its input array.
    ProtocolError
        A value that is not finite or outside its DBC signal range.
    """
    db = db if db is not None else load_dbc(config.dbc_path())
    t = np.asarray(t_ns, dtype=np.int64).ravel()
    n = len(t)
    inputs = {
        "current_left": current_left,
        "current_right": current_right,
        "speed_left": sprocket_speed_left,
        "speed_right": sprocket_speed_right,
        "encoder_left": encoder_left,
        "encoder_right": encoder_right,
        "voltage": voltage,
    }
    fault_arr = np.zeros(n, np.int64) if fault is None else np.asarray(fault, np.int64).ravel()
    messages, columns = _role_columns(config, resolve_roles(config, db), inputs, n)
    _fill_unmapped(messages, columns, n, fault_arr)
    per_message = _payloads(messages, columns)
    tl = t.tolist()
    return [
        CanFrame(tl[i], fid, payloads[i], ext, channel)
        for i in range(n)
        for fid, ext, payloads in per_message
    ]


def _role_columns(
    config: VehicleConfig,
    roles: dict[str, tuple[Message, Signal]],
    inputs: dict[str, ArrayLike | None],
    n: int,
) -> tuple[dict[str, Message], dict[str, dict[str, list]]]:
    """The mapped roles' values in DBC units, range-checked: messages by name, and per
    message {signal name: column list}."""
    columns: dict[str, dict[str, list]] = {}
    messages: dict[str, Message] = {}
    for role, (message, signal) in roles.items():
        given = inputs[role]
        if given is None:
            raise ConfigError(
                f"{config.source or '<config>'}: can.signals.{role} is mapped but no {role} "
                "values were given"
            )
        x = np.asarray(given).ravel()
        if len(x) != n:
            raise ConfigError(f"encode_motor_frames: {role} has {len(x)} values, t_ns has {n}")
        if role.startswith(("speed", "current", "voltage")):
            x = x.astype(np.float64) / role_factor(config, role, signal)
        elif role.startswith("encoder") and not signal.is_float:
            modulus = 2 ** min(signal.length, config.can.encoder_bits)
            x = np.mod(np.rint(x).astype(np.int64), modulus)
            if signal.is_signed:  # two's complement view of the wrapped count
                x = np.where(x >= modulus // 2, x - modulus, x)
        else:
            x = x.astype(np.float64)
        _check_range(message, signal, x.astype(np.float64))
        messages[message.name] = message
        columns.setdefault(message.name, {})[signal.name] = x.tolist()
    return messages, columns


def _fill_unmapped(
    messages: dict[str, Message], columns: dict[str, dict[str, list]], n: int, fault: np.ndarray
) -> None:
    """Counters roll over from 0, fault bits from ``fault``, other signals their filler."""
    for name, message in messages.items():
        cols = columns[name]
        for signal in message.signals:
            if signal.name in cols:
                continue
            if signal.name.startswith(COUNTER_PREFIX):
                cols[signal.name] = (np.arange(n) % 2**signal.length).tolist()
            elif signal.name.startswith(FAULT_PREFIX):
                cols[signal.name] = np.bitwise_and(fault, 2**signal.length - 1).tolist()
            else:
                cols[signal.name] = [signal_filler(signal)] * n


def _payloads(
    messages: dict[str, Message], columns: dict[str, dict[str, list]]
) -> list[tuple[int, bool, list[bytes]]]:
    """(frame id, extended, payload per cycle) of each message, in frame-id order."""
    ordered = sorted(messages.values(), key=lambda m: m.frame_id)
    per_message = []
    for message in ordered:
        cols = columns[message.name]
        names = list(cols)
        encode = message.encode
        try:
            # ranges were checked above, so the faster non-strict cantools path is safe
            payloads = [
                encode(dict(zip(names, row, strict=True)), strict=False)
                for row in zip(*cols.values(), strict=True)
            ]
        except (cantools.database.EncodeError, ValueError, OverflowError) as err:
            raise ProtocolError(f"{message.name}: cannot encode: {err}") from err
        per_message.append((message.frame_id, message.is_extended_frame, payloads))
    return per_message
