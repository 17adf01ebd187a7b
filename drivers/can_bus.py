"""The CAN motor controller profile: DBC decoding into motor samples, the status frame.

The bus itself (python-can) is :mod:`tracksense.drivers.can_driver`; the simulator's encoder
of motor frames is :mod:`tracksense.drivers.can_encode`.

Every byte layout lives in a DBC file that cantools loads; nothing here slices bytes by hand.
A vehicle config names the DBC (``can.dbc``) and maps the roles the pipeline needs
(:data:`tracksense.config.CAN_ROLES`) to ``"Message.Signal"`` names in it, so any controller
with a DBC works. Two DBCs ship with tracksense: ``tracksense_dual_dc.dbc`` (the default
dual-channel brushed DC controller) and ``odrive_cansimple.dbc`` (two ODrive axes, node 0 =
left, node 1 = right). The ODrive mapping, as a vehicle-config fragment::

    [can]
    interface = "socketcan"
    channel = "can0"
    bitrate = 500000
    dbc = "odrive_cansimple.dbc"
    speed_unit = "rev/s"            # Vel_Estimate is in motor turns per second
    speed_on_motor_shaft = true     # ODrive measures the motor; divide by gear_ratio

    [can.signals]
    current_left = "Axis0_Get_Iq.Iq_Measured"
    current_right = "Axis1_Get_Iq.Iq_Measured"
    speed_left = "Axis0_Get_Encoder_Estimates.Vel_Estimate"
    speed_right = "Axis1_Get_Encoder_Estimates.Vel_Estimate"
    voltage = "Axis0_Get_Bus_Voltage_Current.Bus_Voltage"

Decoded speeds are sprocket angular speeds in rad/s at the gearbox output; track speeds are
that times ``drivetrain.sprocket_radius_m``. A side whose messages did not arrive in a
controller cycle is NaN in that cycle, never a held value.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools
import numpy as np
from cantools.database import Database, Message
from cantools.database.can.signal import Signal

from tracksense.config import VehicleConfig
from tracksense.drivers import can_signals
from tracksense.drivers.can_units import encoder_scale, role_factor, speed_factor
from tracksense.drivers.samples import (
    MOTOR_COLUMNS,
    CanFrame,
    CanFrameBlock,
    MotorBlock,
    MotorSample,
)
from tracksense.errors import ConfigError, ProtocolError

__all__ = [
    "DEFAULT_DBC",
    "ODRIVE_DBC",
    "TERRAIN_STATUS",
    "MotorDecoder",
    "TerrainStatus",
    "decode_terrain_status",
    "encode_terrain_status",
    "load_dbc",
    "resolve_roles",
    "role_factor",
    "signal_filler",
    "speed_factor",
]

DEFAULT_DBC = "tracksense_dual_dc.dbc"
ODRIVE_DBC = "odrive_cansimple.dbc"
TERRAIN_STATUS = "TerrainStatus"
# Signals whose names start with these carry status bits / a rolling counter.
FAULT_PREFIX = "Fault"
COUNTER_PREFIX = "Counter"
SIDES = ("left", "right")
_CURRENT, _SPEED, _ENCODER, _VOLTAGE = (
    can_signals.CURRENT,
    can_signals.SPEED,
    can_signals.ENCODER,
    can_signals.VOLTAGE,
)
_EXTENDED = 1 << 32  # key offset that keeps extended and standard ids apart

NAN = float("nan")
# One decoded cycle in MotorSample field order.
Row = tuple[int, float, float, float, float, float, float, float, int]


def load_dbc(path: str | Path) -> Database:
    """Load a DBC file with cantools; ConfigError (one line) when it is missing or malformed."""
    try:
        return cantools.database.load_file(str(path), database_format="dbc")
    except OSError as err:
        raise ConfigError(f"{path}: cannot load DBC: {err.strerror or err}") from err
    except cantools.database.UnsupportedDatabaseFormatError as err:
        # cantools quotes the offending line: only where it is, never the file's content
        # (a can.dbc pointing at /etc/passwd must not print it)
        at = re.search(r"line \d+, column \d+", str(err))
        if at is None and "syntax" not in str(err).lower():
            # a DBC that parses, with a layout error naming its signals/messages: say it
            why = " ".join(str(err).split())[:200]
            raise ConfigError(f"{path}: cannot load DBC: {why}") from err
        where = f" (invalid syntax at {at.group(0)})" if at else ""
        raise ConfigError(f"{path}: not a DBC file{where}") from err


def _where(config: VehicleConfig) -> str:
    return config.source or "<config>"


def resolve_roles(config: VehicleConfig, db: Database) -> dict[str, tuple[Message, Signal]]:
    """Map each configured role to its DBC message and signal, validating the mapping.

    Raises
    ------
    ConfigError
        One line naming the role and the missing message/signal, or a side that lacks a
        current role or both a speed and an encoder role.
    """
    where = _where(config)
    out: dict[str, tuple[Message, Signal]] = {}
    for role, ref in config.can.signals.items():
        msg_name, dot, sig_name = ref.partition(".")
        if not dot or not msg_name or not sig_name:
            raise ConfigError(f"{where}: can.signals.{role} = {ref!r}: expected 'Message.Signal'")
        try:
            message = db.get_message_by_name(msg_name)
        except KeyError as err:
            raise ConfigError(
                f"{where}: can.signals.{role}: no message {msg_name!r} in {config.can.dbc}"
            ) from err
        try:
            signal = message.get_signal_by_name(sig_name)
        except KeyError as err:
            raise ConfigError(
                f"{where}: can.signals.{role}: message {msg_name!r} has no signal {sig_name!r}"
            ) from err
        out[role] = (message, signal)
    for side in SIDES:
        if f"current_{side}" not in out:
            raise ConfigError(f"{where}: can.signals.current_{side}: missing (required role)")
        if f"speed_{side}" not in out and f"encoder_{side}" not in out:
            raise ConfigError(
                f"{where}: can.signals.speed_{side}: missing (need speed_{side} or encoder_{side})"
            )
    return out


def _prefixed(message: Message, prefix: str) -> list[Signal]:
    return [s for s in message.signals if s.name.startswith(prefix)]


@dataclass(slots=True)
class _Plan:
    """What to do with one frame id: its decoder and the (signal, slot, side, factor) rows."""

    decode: Any  # bound cantools Message.decode_simple, cached per id for speed
    key: int
    in_cycle: bool  # carries a current/speed/encoder role, so it paces the cycle
    slots: list[tuple[str, int, int, float, int]]  # name, slot, side, factor, modulus
    faults: list[str]


class _Cycle:
    """The values of the controller cycle being assembled (fresh since the last emit)."""

    __slots__ = ("counters", "current", "enc_prev", "fault", "seen", "speed", "t_ns", "voltage")

    def __init__(self) -> None:
        self.current = [NAN, NAN]
        self.speed = [NAN, NAN]
        self.voltage = NAN
        self.fault = 0
        self.t_ns = 0
        self.seen: list[int] = []  # role-message keys of this cycle, in arrival order
        # Encoder history survives emits: speed is the count difference to the last frame.
        self.enc_prev: list[tuple[float, int] | None] = [None, None]
        self.counters: dict[int, int] = {}  # last rolling-counter value per frame id

    def take(self, radius: float) -> Row:
        """Close the cycle: return its row (MotorSample field order) and start afresh."""
        sl, sr = self.speed
        cl, cr = self.current
        row = (self.t_ns, cl, cr, sl, sr, sl * radius, sr * radius, self.voltage, self.fault)
        self.current = [NAN, NAN]
        self.speed = [NAN, NAN]
        self.voltage = NAN
        self.fault = 0
        self.seen = []
        return row


class MotorDecoder:
    """Decode CAN frames into one :class:`MotorSample` per controller cycle.

    Parameters
    ----------
    config
        The vehicle config: ``can.dbc``, ``can.signals`` (role -> "Message.Signal"),
        ``can.speed_unit``, ``can.speed_on_motor_shaft``, ``can.encoder_bits`` and the
        drivetrain constants (sprocket radius in m, gear ratio, encoder counts per rev).
    db
        An already loaded database (e.g. a corrected DBC); default: load ``config.dbc_path()``.

    Notes
    -----
    A cycle is emitted when every message carrying a current/speed/encoder role has arrived
    since the last emit, or, with some still missing, when one of them arrives a second time
    or more than half a period (``sensors.motor_rate_hz``) after the cycle's last frame; the
    missing side is NaN. This assumes a controller sends one cycle's frames as a burst shorter
    than half a period (for ODrive: give the cyclic messages equal rates). A sample's ``t_ns``
    is the host time of its cycle's last frame.
    With encoder counts (no speed role for a side), speed is the wrapped count difference
    over the host-time difference of consecutive frames (NaN for the first one). Faults are
    the OR of the ``Fault*`` signals in the role messages. Unknown ids are counted in
    :attr:`unknown_ids`, DBC messages without a role in :attr:`ignored_ids`, undecodable
    frames in :attr:`decode_errors`, rolling-counter gaps in :attr:`counter_gaps`.
    """

    def __init__(self, config: VehicleConfig, db: Database | None = None) -> None:
        self.config = config
        self.db = db if db is not None else load_dbc(config.dbc_path())
        roles = resolve_roles(config, self.db)
        self.radius = config.drivetrain.sprocket_radius_m
        plans: dict[int, _Plan] = {}
        for role, (message, signal) in roles.items():
            kind, _, side_name = role.partition("_")
            side = SIDES.index(side_name) if side_name else 0
            key = message.frame_id + (_EXTENDED if message.is_extended_frame else 0)
            plan = plans.get(key)
            if plan is None:
                faults = [s.name for s in _prefixed(message, FAULT_PREFIX)]
                # decode_simple: decode() without the container dispatch (DBC messages are simple)
                decode = message.decode if message.is_container else message.decode_simple
                plan = plans[key] = _Plan(decode, key, False, [], faults)
            if kind == "current":
                plan.slots.append(
                    (signal.name, _CURRENT, side, role_factor(config, role, signal), 0)
                )
            elif kind == "speed":
                plan.slots.append((signal.name, _SPEED, side, role_factor(config, role, signal), 0))
            elif kind == "encoder":
                if f"speed_{side_name}" in roles:
                    continue  # a measured speed beats a differentiated count
                k_enc, modulus = encoder_scale(config, signal)
                plan.slots.append((signal.name, _ENCODER, side, k_enc, modulus))
            else:
                plan.slots.append((signal.name, _VOLTAGE, 0, role_factor(config, role, signal), 0))
                continue
            plan.in_cycle = True
        self._plans = plans
        self._cycle_size = sum(p.in_cycle for p in plans.values())
        # A controller sends one cycle's frames as a burst: a gap over half a period ends it.
        self._gap_ns = int(0.5e9 / config.sensors.motor_rate_hz)
        self._counters: dict[int, tuple[str, int]] = {}
        for message in self.db.messages:
            key = message.frame_id + (_EXTENDED if message.is_extended_frame else 0)
            counters = _prefixed(message, COUNTER_PREFIX)
            if key in plans and counters:
                self._counters[key] = (counters[0].name, 2 ** counters[0].length)
        self._known = {
            m.frame_id + (_EXTENDED if m.is_extended_frame else 0): m for m in self.db.messages
        }
        self._cycle = _Cycle()
        self._bulk = self._bulk_layouts()
        self.unknown_ids: Counter[int] = Counter()
        self.ignored_ids: Counter[int] = Counter()
        self.decode_errors = 0
        self.counter_gaps = 0

    # -- core ------------------------------------------------------------------------------
    def _ingest(
        self, cycle: _Cycle, arb_id: int, extended: bool, data: bytes, t_ns: int
    ) -> Row | None:
        key = arb_id + _EXTENDED if extended else arb_id
        plan = self._plans.get(key)
        if plan is None:
            if key in self._known:
                self.ignored_ids[arb_id] += 1
            else:
                self.unknown_ids[arb_id] += 1
            return None
        try:
            values = plan.decode(data, decode_choices=False)
        except (cantools.database.DecodeError, ValueError, KeyError):
            self.decode_errors += 1
            return None
        counter = self._counters.get(key)
        if counter is not None:
            value = int(values[counter[0]])
            last = cycle.counters.get(key)
            if last is not None:
                self.counter_gaps += (value - last - 1) % counter[1]
            cycle.counters[key] = value
        row = None
        if plan.in_cycle:
            # A new cycle starts (and the open one is emitted, its absent side NaN) when this
            # message repeats or comes over half a period after the open cycle's last frame.
            if cycle.seen and (key in cycle.seen or t_ns - cycle.t_ns > self._gap_ns):
                row = cycle.take(self.radius)
            cycle.seen.append(key)
        for name, slot, side, factor, modulus in plan.slots:
            value = values[name]
            if slot == _CURRENT:
                cycle.current[side] = float(value) * factor
            elif slot == _SPEED:
                cycle.speed[side] = value * factor
            elif slot == _ENCODER:
                prev = cycle.enc_prev[side]
                if prev is not None and t_ns > prev[1]:
                    delta = value - prev[0]
                    if modulus:
                        # shortest signed difference modulo 2**bits (wrap-around)
                        delta = (delta + modulus // 2) % modulus - modulus // 2
                    cycle.speed[side] = delta * factor * 1e9 / (t_ns - prev[1])
                cycle.enc_prev[side] = (value, t_ns)
            else:
                cycle.voltage = float(value) * factor
        for name in plan.faults:
            cycle.fault |= int(values[name])
        cycle.t_ns = t_ns
        if row is None and len(cycle.seen) == self._cycle_size:
            row = cycle.take(self.radius)
        return row

    # -- public API ------------------------------------------------------------------------
    def feed(self, frame: CanFrame) -> MotorSample | None:
        """Take one frame; return the MotorSample of a cycle it completes, else None."""
        row = self._ingest(
            self._cycle, frame.arbitration_id, frame.is_extended, frame.data, frame.t_ns
        )
        return None if row is None else MotorSample(*row)

    def flush(self) -> MotorSample | None:
        """Emit the partly assembled cycle (missing values NaN), e.g. at end of stream."""
        if not self._cycle.seen:
            return None
        return MotorSample(*self._cycle.take(self.radius))

    def decode_frames(self, block: CanFrameBlock) -> MotorBlock:
        """Decode a block of recorded raw frames from scratch (the live state is untouched).

        The last, possibly incomplete cycle is emitted too, so no decoded value is lost.
        """
        live, self._cycle = self._cycle, _Cycle()
        try:
            out = self.feed_block(block)
            last = self.flush()
        finally:
            self._cycle = live
        return out if last is None else _joined(out, _motor_block([_row(last)]))

    def frame_order(
        self, t_ns: np.ndarray, arbitration_id: np.ndarray, is_extended: np.ndarray
    ) -> np.ndarray:
        """Permutation putting frames (in file order) in time order with each controller
        cycle's frames kept together, in their file order.

        A logger's timestamp jitter can stamp a cycle's frames between the previous
        cycle's: sorted one by one they would pair across cycles (a half-NaN sample each
        side). The cycles are found in file order, by the rule of :meth:`feed`, and sorted
        by their last frame's time (the sample's); other frames by their own.
        """
        t = np.asarray(t_ns, dtype=np.int64)
        keys = np.asarray(arbitration_id, dtype=np.int64) + np.where(
            np.asarray(is_extended, dtype=bool), _EXTENDED, 0
        )
        used = np.isin(keys, np.fromiter(self._plans, np.int64, len(self._plans)))
        idx = np.flatnonzero(used)
        sort_t = t.copy()
        if len(idx):
            k_used = keys[idx]
            in_cycle = np.zeros(len(idx), dtype=bool)
            for key, plan in self._plans.items():
                if plan.in_cycle:
                    in_cycle |= k_used == key
            of, closes = can_signals.cycle_bounds(
                _Cycle(), k_used, in_cycle, t[idx], self._cycle_size, self._gap_ns
            )
            # a cycle left open at the end closes at its last frame
            ends = np.maximum.reduceat(t[idx], np.r_[0, np.flatnonzero(np.diff(of)) + 1])
            cycle_t = np.asarray(closes + ends[len(closes) :].tolist(), dtype=np.int64)
            sort_t[idx] = cycle_t[of]
        return np.argsort(sort_t, kind="stable")

    def feed_block(self, block: CanFrameBlock) -> MotorBlock:
        """Take a block of frames in arrival order; return the cycles they complete.

        The same samples, counters and state as :meth:`feed` frame by frame (the two mix
        freely), computed with numpy on the DBC's signal layout
        (:mod:`~tracksense.drivers.can_signals`) when cantools' layout allows it.
        """
        if self._bulk is None:
            rows = [self.feed(f) for f in block.frames()]
            return _motor_block([_row(r) for r in rows if r is not None])
        arb = block.arbitration_id.astype(np.int64)
        keys = arb + np.where(block.is_extended.astype(bool), _EXTENDED, 0)
        dlc = block.dlc.astype(np.int64)
        usable = np.zeros(len(keys), dtype=bool)
        for key, (_layout, length) in self._bulk.items():
            mine = keys == key
            short = mine & (dlc < length)  # cantools: "Wrong data size"
            self.decode_errors += int(short.sum())
            usable |= mine & ~short
        self._count_ids(keys, arb, usable)
        idx = np.flatnonzero(usable)
        k_used, t_used = keys[idx], block.t_ns[idx].astype(np.int64)
        plans = self._plans
        in_cycle = np.zeros(len(k_used), dtype=bool)
        for key, plan in plans.items():
            if plan.in_cycle:
                in_cycle |= k_used == key
        of, closes = can_signals.cycle_bounds(
            self._cycle, k_used, in_cycle, t_used, self._cycle_size, self._gap_ns
        )
        slots, faults = self._bulk_values(block.data[idx], k_used, t_used)
        cols = can_signals.assemble_cycles(self._cycle, of, closes, slots, faults)
        r = self.radius
        return MotorBlock(
            cols["t_ns"],
            cols["current_left"],
            cols["current_right"],
            cols["sprocket_speed_left"],
            cols["sprocket_speed_right"],
            cols["sprocket_speed_left"] * r,
            cols["sprocket_speed_right"] * r,
            cols["voltage"],
            fault=cols["fault"],
        )

    def _bulk_layouts(self) -> dict[int, tuple[dict[str, Any], int]] | None:
        """Per planned id: the vectorised layout of the signals it needs and the message
        length; None when cantools' layout of one of them cannot be reproduced."""
        out = {}
        for key, plan in self._plans.items():
            message = self._known[key]
            names = [name for name, *_ in plan.slots] + list(plan.faults)
            if key in self._counters:
                names.append(self._counters[key][0])
            layout = can_signals.bulk_layout(message, list(dict.fromkeys(names)))
            if layout is None:
                return None
            for name, slot, *_ in plan.slots:
                if slot == _ENCODER and layout[name].float_bits:
                    return None  # float counts: keep Python's float modulo
            out[key] = (layout, message.length)
        return out

    def _count_ids(self, keys: np.ndarray, arb: np.ndarray, usable: np.ndarray) -> None:
        """Unknown ids and DBC ids without a role, counted as :meth:`feed` does."""
        planned = np.isin(keys, list(self._plans))
        if planned.all():
            return
        known = np.isin(keys, list(self._known)) & ~planned
        for mask, counter in ((known, self.ignored_ids), (~planned & ~known, self.unknown_ids)):
            ids, counts = np.unique(arb[mask], return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist(), strict=True):
                counter[i] += c

    def _bulk_values(
        self, data: np.ndarray, keys: np.ndarray, t_ns: np.ndarray
    ) -> tuple[list[can_signals.SlotValues], np.ndarray]:
        """The slot values and the OR of the fault signals of each usable frame."""
        assert self._bulk is not None
        slots: list[can_signals.SlotValues] = []
        faults = np.zeros(len(keys), np.int64)
        for key, (layout, _length) in self._bulk.items():
            pos = np.flatnonzero(keys == key)
            if not len(pos):
                continue
            values = can_signals.decode_signals(data[pos], layout)
            plan = self._plans[key]
            for name in plan.faults:
                faults[pos] |= values[name].astype(np.int64)
            counter = self._counters.get(key)
            if counter is not None:
                v = values[counter[0]].astype(np.int64)
                last = self._cycle.counters.get(key)
                steps = np.diff(v) if last is None else np.diff(np.concatenate(([last], v)))
                self.counter_gaps += int(((steps - 1) % counter[1]).sum())
                self._cycle.counters[key] = int(v[-1])
            for name, slot, side, factor, modulus in plan.slots:
                slots.append(
                    can_signals.SlotValues(
                        slot, side, factor, modulus, pos, values[name], t_ns[pos]
                    )
                )
        return slots, faults


def _row(s: MotorSample) -> Row:
    return (
        s.t_ns,
        s.current_left,
        s.current_right,
        s.sprocket_speed_left,
        s.sprocket_speed_right,
        s.track_speed_left,
        s.track_speed_right,
        s.voltage,
        s.fault,
    )


def _joined(a: MotorBlock, b: MotorBlock) -> MotorBlock:
    return MotorBlock(
        *(np.concatenate([getattr(a, f), getattr(b, f)]) for f in ("t_ns", *MOTOR_COLUMNS)),
        fault=np.concatenate([a.fault, b.fault]),
    )


def _motor_block(rows: list[Row]) -> MotorBlock:
    n = len(rows)
    cols = list(zip(*rows, strict=True)) if n else [()] * 9
    f64 = [np.fromiter(c, np.float64, n) for c in cols[1:8]]
    return MotorBlock(
        np.fromiter(cols[0], np.int64, n), *f64, fault=np.fromiter(cols[8], np.int64, n)
    )


def signal_filler(signal: Signal) -> float:
    """Value of a signal no role feeds: the DBC initial value, else 0 clipped into range."""
    if signal.initial is not None:
        return float(signal.initial)
    value = 0.0
    if signal.minimum is not None:
        value = max(value, float(signal.minimum))
    if signal.maximum is not None:
        value = min(value, float(signal.maximum))
    return value


# -- the status frame tracksense sends ----------------------------------------------------
@dataclass(frozen=True, slots=True)
class TerrainStatus:
    """The decoded TerrainStatus frame. ``confidence`` in [0, 1]; ``reason`` as its code."""

    t_ns: int
    class_id: int
    confidence: float
    valid: bool
    reason: int
    counter: int


def encode_terrain_status(
    db: Database | None,
    *,
    class_id: int,
    confidence: float,
    valid: bool,
    reason: int | str,
    counter: int,
    t_ns: int,
    channel: str = "",
) -> CanFrame:
    """Encode the TerrainStatus frame (default DBC when ``db`` is None).

    ``reason`` is a code or its DBC choice name (e.g. ``"stale_imu"``); ``counter`` is taken
    mod 2**bits of the Counter signal. ProtocolError when a value does not fit its signal.
    """
    db = db if db is not None else _default_db()
    message = db.get_message_by_name(TERRAIN_STATUS)
    values: dict[str, Any] = {
        "ClassId": int(class_id),
        "Confidence": float(confidence),
        "Valid": int(bool(valid)),
        "Reason": reason,
        "Counter": int(counter) % 2 ** message.get_signal_by_name("Counter").length,
    }
    for signal in message.signals:
        values.setdefault(signal.name, signal_filler(signal))
    try:
        data = message.encode(values, strict=True)
    except (cantools.database.EncodeError, ValueError, KeyError) as err:
        raise ProtocolError(f"{TERRAIN_STATUS}: cannot encode: {err}") from err
    return CanFrame(int(t_ns), message.frame_id, data, message.is_extended_frame, channel)


def decode_terrain_status(db: Database | None, frame: CanFrame) -> TerrainStatus:
    """Decode a TerrainStatus frame; ProtocolError when it is another id or malformed."""
    db = db if db is not None else _default_db()
    message = db.get_message_by_name(TERRAIN_STATUS)
    if frame.arbitration_id != message.frame_id:
        raise ProtocolError(
            f"{TERRAIN_STATUS}: frame id 0x{frame.arbitration_id:X} is not 0x{message.frame_id:X}"
        )
    try:
        v = message.decode(frame.data, decode_choices=False)
    except (cantools.database.DecodeError, ValueError) as err:
        raise ProtocolError(f"{TERRAIN_STATUS}: cannot decode: {err}") from err
    return TerrainStatus(
        frame.t_ns,
        int(v["ClassId"]),
        float(v["Confidence"]),
        bool(v["Valid"]),
        int(v["Reason"]),
        int(v["Counter"]),
    )


_DB_CACHE: dict[str, Database] = {}


def _default_db() -> Database:
    if DEFAULT_DBC not in _DB_CACHE:
        _DB_CACHE[DEFAULT_DBC] = load_dbc(Path(__file__).parent / "dbc" / DEFAULT_DBC)
    return _DB_CACHE[DEFAULT_DBC]
