"""DBC signals of many CAN frames at once, from the layout cantools loaded.

cantools decodes one frame per call (``Message.decode``); a recording holds millions. Here
the same signals are taken from an (n, 8) byte array with numpy, using the layout the
cantools :class:`~cantools.database.can.Message` holds for each signal (start bit, length,
byte order, signedness, float or integer, scale and offset), so that every value equals
what ``message.decode(data, decode_choices=False)`` returns for that frame. Layouts numpy
cannot reproduce exactly (multiplexed messages, wider than 8 bytes, integers over 52 bits,
value tables that replace the scaling) are refused by :func:`bulk_layout`; the caller then
decodes frame by frame with cantools.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "BulkSignal",
    "SlotValues",
    "assemble_cycles",
    "bulk_layout",
    "cycle_bounds",
    "decode_signals",
]

# An integer held in float64 exactly: raw values up to 2**52 (the conversions below then
# give the same float as Python's int * float).
_MAX_INT_BITS = 52


@dataclass(frozen=True)
class BulkSignal:
    """Where a signal's bits are in the frame's 64-bit word, and how to scale them."""

    name: str
    shift: int  # right shift of the word (little-endian word for Intel, big for Motorola)
    length: int
    big_endian: bool
    signed: bool
    float_bits: int  # 0: integer; 32/64: IEEE float
    kind: str  # "identity", "integer" (int scale/offset), "linear" (float arithmetic)
    scale: Any
    offset: Any


def bulk_layout(message: Any, names: list[str]) -> dict[str, BulkSignal] | None:
    """The :class:`BulkSignal` of each named signal of a cantools ``message``, or None when
    one of them (or the message) has a layout the vectorised decoder does not reproduce."""
    if message.length > 8 or message.is_multiplexed() or message.is_container:
        return None
    out: dict[str, BulkSignal] = {}
    for name in names:
        s = message.get_signal_by_name(name)
        conv = s.conversion
        if conv.choices:  # decode_choices=False scales them; keep cantools for those
            return None
        float_bits = s.length if conv.is_float else 0
        if conv.is_float and s.length not in (32, 64):
            return None
        if not conv.is_float and s.length > _MAX_INT_BITS:
            return None
        kind = type(conv).__name__
        if kind == "IdentityConversion":
            kind = "identity"
        elif kind == "LinearIntegerConversion":
            kind = "integer"
        elif kind == "LinearConversion":
            kind = "linear"
        else:
            return None
        big = s.byte_order == "big_endian"
        if big:  # cantools counts Motorola bits in sawtooth order; sequential MSB position
            msb = 8 * (s.start // 8) + (7 - s.start % 8)
            shift = 64 - msb - s.length
        else:
            shift = s.start
        if shift < 0 or shift + s.length > 64:
            return None
        out[name] = BulkSignal(
            name, shift, s.length, big, bool(s.is_signed), float_bits, kind, conv.scale, conv.offset
        )
    return out


def decode_signals(data: np.ndarray, layout: dict[str, BulkSignal]) -> dict[str, np.ndarray]:
    """Values of the signals of ``layout`` in each row of ``data`` ((n, 8) uint8, the frame
    bytes zero-padded): int64 where cantools returns an int, float64 where a float."""
    raw8 = np.ascontiguousarray(data, dtype=np.uint8)
    little = raw8.view("<u8").reshape(-1)
    big = raw8.view(">u8").reshape(-1).astype(np.uint64)
    out: dict[str, np.ndarray] = {}
    for name, s in layout.items():
        word = big if s.big_endian else little
        bits = (word >> np.uint64(s.shift)) & np.uint64(
            (1 << s.length) - 1 if s.length < 64 else ~0
        )
        if s.float_bits == 32:
            with np.errstate(invalid="ignore"):  # NaN bit patterns stay NaN, as in cantools
                raw: np.ndarray = bits.astype(np.uint32).view(np.float32).astype(np.float64)
        elif s.float_bits == 64:
            raw = bits.astype(np.uint64).view(np.float64).copy()
        else:
            raw = bits.astype(np.int64)
            if s.signed:
                raw = np.where(raw >= 1 << (s.length - 1), raw - (1 << s.length), raw)
        if s.kind == "identity":
            out[name] = raw
        elif s.kind == "integer":
            out[name] = raw * int(s.scale) + int(s.offset)
        else:
            out[name] = raw.astype(np.float64) * s.scale + s.offset
    return out


# slot kinds (as MotorDecoder's plans number them)
CURRENT, SPEED, ENCODER, VOLTAGE = range(4)


@dataclass
class SlotValues:
    """The values one DBC signal gives one cycle slot, at frames ``pos`` of the block."""

    kind: int  # CURRENT, SPEED, ENCODER or VOLTAGE
    side: int
    factor: float
    modulus: int  # encoder wrap (0: none)
    pos: np.ndarray  # indices into the block's decodable frames, increasing
    values: np.ndarray
    t_ns: np.ndarray  # host times of those frames


def cycle_bounds(
    cycle: Any, keys: np.ndarray, in_cycle: np.ndarray, t: np.ndarray, size: int, gap_ns: int
) -> tuple[np.ndarray, list[int]]:
    """Cycle number of each frame (0: the cycle already open in ``cycle``) and the time of
    each cycle closed, by the rule of ``MotorDecoder`` (a repeat, a gap over ``gap_ns``, or
    all ``size`` role messages seen); ``cycle.seen`` and ``cycle.t_ns`` are updated.

    Runs of complete cycles (``size`` distinct role messages, no gap) are found with numpy;
    the frames around anything else go through the rule one by one.
    """
    m = len(keys)
    of = np.empty(m, np.int64)
    closes: list[int] = []
    seen = list(cycle.seen)
    t_last = cycle.t_ns
    cid = p = 0
    all_in = bool(in_cycle.all())
    window = _MAX_GROUPS
    while p < m:
        g = min((m - p) // size, window) if not seen and all_in else 0
        if g:
            ok = _whole_cycles(keys[p : p + g * size], t[p : p + g * size], size, gap_ns)
            n_ok = int(np.argmin(ok)) if not ok.all() else g
            if n_ok:
                stop = p + n_ok * size
                of[p:stop] = cid + np.arange(n_ok * size) // size
                closes += t[p + size - 1 : stop : size].tolist()
                cid, t_last, p = cid + n_ok, int(t[stop - 1]), stop
            window = _MAX_GROUPS if n_ok == g else max(16, 2 * n_ok)
            if p >= m or n_ok == g:
                continue
        # one frame by the rule itself
        k, tt = int(keys[p]), int(t[p])
        emitted = False
        if in_cycle[p]:
            if seen and (k in seen or tt - t_last > gap_ns):
                closes.append(t_last)
                cid += 1
                seen = []
                emitted = True
            seen.append(k)
        of[p] = cid
        t_last = tt
        if not emitted and len(seen) == size:
            closes.append(tt)
            cid += 1
            seen = []
        p += 1
    cycle.seen, cycle.t_ns = seen, t_last
    return of, closes


_MAX_GROUPS = 4096  # cycles checked by one numpy pass


def _whole_cycles(keys: np.ndarray, t: np.ndarray, size: int, gap_ns: int) -> np.ndarray:
    """For each run of ``size`` frames: distinct ids, each within ``gap_ns`` of the last."""
    k = np.sort(keys.reshape(-1, size), axis=1)
    ok = (np.diff(k, axis=1) != 0).all(axis=1)
    return ok & (np.diff(t.reshape(-1, size), axis=1) <= gap_ns).all(axis=1)


def _encoder_speed(cycle: Any, s: SlotValues) -> tuple[np.ndarray, np.ndarray]:
    """(positions, speeds) of the frames of an encoder slot that give a speed: the wrapped
    count difference to the side's previous frame over their host-time difference."""
    prev = cycle.enc_prev[s.side]
    v, t = s.values, s.t_ns
    if len(v):
        cycle.enc_prev[s.side] = (v[-1].item(), int(t[-1]))
    pv = np.concatenate(([prev[0] if prev else 0], v[:-1])).astype(v.dtype)
    pt = np.concatenate(([prev[1] if prev else 0], t[:-1])).astype(np.int64)
    ok = t > pt
    if prev is None and len(ok):
        ok[0] = False
    delta = v - pv
    if s.modulus:
        half = s.modulus // 2
        delta = (delta + half) % s.modulus - half
    speed = delta[ok] * s.factor * 1e9 / (t[ok] - pt[ok])
    return s.pos[ok], speed


def _last_per_cycle(cid: np.ndarray, values: np.ndarray, n: int, start: float) -> np.ndarray:
    """out[c] = the last of ``values`` whose cycle is c (``cid`` non-decreasing), NaN where
    none; cycle 0 keeps ``start`` (the open cycle's value) when no frame sets it."""
    out = np.full(n, np.nan)
    out[0] = start
    if len(cid):
        last = np.append(cid[1:] != cid[:-1], True)
        out[cid[last]] = values[last]
    return out


def assemble_cycles(
    cycle: Any, of: np.ndarray, closes: list[int], slots: list[SlotValues], faults: np.ndarray
) -> dict[str, np.ndarray]:
    """MotorSample columns of the cycles closed in a block; the open cycle's values are left
    in ``cycle`` (``current``, ``speed``, ``voltage``, ``fault``), equal to what assembling
    the frames one by one gives (a later frame's value replaces an earlier one's)."""
    n = len(closes) + 1  # the closed cycles, then the open one
    cid = of
    found: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    for s in slots:
        if s.kind == ENCODER:
            pos, x = _encoder_speed(cycle, s)
        elif s.kind == SPEED:
            pos, x = s.pos, s.values * s.factor
        else:  # current/voltage: the DBC unit's factor, as MotorDecoder.feed applies it
            pos, x = s.pos, s.values.astype(np.float64) * s.factor
        kind = SPEED if s.kind == ENCODER else s.kind
        found.setdefault((kind, s.side), []).append((pos, x))
    starts = {
        (CURRENT, 0): cycle.current[0],
        (CURRENT, 1): cycle.current[1],
        (SPEED, 0): cycle.speed[0],
        (SPEED, 1): cycle.speed[1],
        (VOLTAGE, 0): cycle.voltage,
    }
    cols: dict[tuple[int, int], np.ndarray] = {}
    for key, start in starts.items():
        parts = found.get(key, [])
        pos = np.concatenate([p for p, _ in parts]) if parts else np.zeros(0, np.int64)
        x = np.concatenate([v for _, v in parts]) if parts else np.zeros(0)
        order = np.argsort(pos, kind="stable")
        cols[key] = _last_per_cycle(cid[pos[order]], x[order], n, start)
    fault = np.zeros(n, np.int64)
    fault[0] = cycle.fault
    np.bitwise_or.at(fault, cid, faults)
    cycle.current = [cols[(CURRENT, 0)][-1].item(), cols[(CURRENT, 1)][-1].item()]
    cycle.speed = [cols[(SPEED, 0)][-1].item(), cols[(SPEED, 1)][-1].item()]
    cycle.voltage = cols[(VOLTAGE, 0)][-1].item()
    cycle.fault = int(fault[-1])
    return {
        "t_ns": np.asarray(closes, dtype=np.int64),
        "current_left": cols[(CURRENT, 0)][:-1],
        "current_right": cols[(CURRENT, 1)][:-1],
        "sprocket_speed_left": cols[(SPEED, 0)][:-1],
        "sprocket_speed_right": cols[(SPEED, 1)][:-1],
        "voltage": cols[(VOLTAGE, 0)][:-1],
        "fault": fault[:-1],
    }
