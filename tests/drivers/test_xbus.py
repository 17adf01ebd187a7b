"""Xbus framing, MTData2 decoding/encoding and the IMU stream decoder, from the protocol text."""

from __future__ import annotations

import itertools
import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tracksense.drivers import xbus
from tracksense.drivers.mtdata2 import (
    Frame,
    Precision,
    Xdi,
    decode_mtdata2,
    encode_item,
    encode_mtdata2,
    encode_mtdata2_frames,
    frame_to_enu,
)
from tracksense.drivers.xbus import (
    MAX_DATA_LEN,
    Mid,
    XbusParser,
    build_frame,
)
from tracksense.drivers.xbus_stream import ImuStreamDecoder
from tracksense.errors import ProtocolError

PRECISIONS = ["float32", "fp1220", "fp1632", "float64"]
FRAMES = ["ENU", "NED", "NWU"]
# Worst-case absolute error of one value in each precision, for values of magnitude <= 20.
TOLERANCE = {"float32": 20 * 2.0**-23, "fp1220": 2.0**-20, "fp1632": 2.0**-32, "float64": 1e-12}


def _frames(n: int, start: int = 0, quaternion: bool = False) -> list[bytes]:
    rng = np.random.default_rng(start)
    q = rng.normal(size=(n, 4)) if quaternion else None
    pc = np.arange(start, start + n)
    return encode_mtdata2_frames(
        pc, pc * 25, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), None if q is None else q
    )


def _rotate(q: tuple[float, ...], v: tuple[float, ...]) -> np.ndarray:
    """v' = q v q* for a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ np.asarray(v)


# -- framing -------------------------------------------------------------------------------
def test_go_to_config_matches_the_documented_bytes() -> None:
    assert xbus.go_to_config() == bytes.fromhex("FA FF 30 00 D1")


def test_control_helpers() -> None:
    # BID+MID+LEN = 0xFF+0x10 = 0x10F -> CS 0xF1
    assert xbus.go_to_measurement() == bytes.fromhex("FA FF 10 00 F1")
    assert xbus.req_did() == bytes.fromhex("FA FF 00 00 01")
    frame = xbus.set_output_configuration([(Xdi.ACCELERATION, 400), (Xdi.PACKET_COUNTER, 0xFFFF)])
    assert frame[:4] == bytes((0xFA, 0xFF, 0xC0, 8))
    assert frame[4:-1] == bytes.fromhex("4020 0190 1020 FFFF")
    assert sum(frame[1:]) & 0xFF == 0
    with pytest.raises(ProtocolError):
        xbus.set_output_configuration([(Xdi.ACCELERATION, 70000)])


@pytest.mark.parametrize("n", [0, 1, 254, 255, 300, MAX_DATA_LEN])
def test_build_frame_lengths_and_checksum(n: int) -> None:
    data = bytes(range(256)) * 9
    frame = build_frame(0x36, data[:n])
    assert frame[0] == 0xFA and frame[1] == 0xFF and frame[2] == 0x36
    assert sum(frame[1:]) & 0xFF == 0
    if n < 255:
        assert frame[3] == n and len(frame) == n + 5
    else:
        assert frame[3] == 0xFF and int.from_bytes(frame[4:6], "big") == n
        assert len(frame) == n + 7
    (msg,) = XbusParser().feed(frame)
    assert msg == xbus.XbusMessage(0x36, data[:n], 0xFF)


def test_build_frame_rejects_oversize() -> None:
    with pytest.raises(ProtocolError, match="2049"):
        build_frame(0x36, bytes(MAX_DATA_LEN + 1))


def test_parser_keeps_partial_frames_across_feeds() -> None:
    frames = _frames(3)
    stream = b"".join(frames)
    parser = XbusParser()
    cut = len(frames[0]) + 7
    assert len(parser.feed(stream[:cut])) == 1
    assert parser.buffered == 7
    assert [m.data for m in parser.feed(stream[cut:])] == [f[4:-1] for f in frames[1:]]
    assert parser.buffered == 0 and parser.frames == 3


@pytest.mark.parametrize("where", ["data", "checksum", "length"])
def test_corrupt_frame_loses_only_itself(where: str) -> None:
    frames = _frames(10)
    bad = bytearray(frames[4])
    index = {"data": 10, "checksum": len(bad) - 1, "length": 3}[where]
    bad[index] ^= 0x5A
    stream = b"".join([*frames[:4], bytes(bad), *frames[5:]])
    parser = XbusParser()
    got = parser.feed(stream)
    assert [m.data for m in got] == [f[4:-1] for i, f in enumerate(frames) if i != 4]
    assert parser.checksum_errors >= 1


def test_garbage_acks_and_errors_are_skipped_and_counted() -> None:
    frames = _frames(5)
    ack = build_frame(Mid.GO_TO_CONFIG_ACK)
    err = build_frame(Mid.ERROR, b"\x04")
    garbage = b"\x00\x13\xfa\xff\x36\x20junk\xfa"
    stream = garbage + frames[0] + ack + frames[1] + garbage + err + b"".join(frames[2:])
    dec = ImuStreamDecoder()
    samples = dec.feed(123, stream)
    assert [s.packet_counter for s in samples] == [0, 1, 2, 3, 4]
    assert all(s.t_ns == 123 for s in samples)
    assert dec.other_messages == {Mid.GO_TO_CONFIG_ACK: 1, Mid.ERROR: 1}
    assert dec.last_error == 4
    assert [m.mid for m in dec.controls] == [Mid.GO_TO_CONFIG_ACK, Mid.ERROR]
    assert dec.parser.garbage_bytes > 0 and dec.parser.resyncs >= 2
    assert dec.dropped == 0


def test_oversize_extended_length_is_dropped_and_counted() -> None:
    frames = _frames(2)
    fake = bytes((0xFA, 0xFF, 0x36, 0xFF, 0x10, 0x00))  # claims 4096 bytes
    parser = XbusParser()
    got = parser.feed(frames[0] + fake + frames[1])
    assert len(got) == 2
    assert parser.oversize == 1


# -- MTData2 values ------------------------------------------------------------------------
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("precision", PRECISIONS)
def test_round_trip_every_precision_and_frame(precision: str, frame: str) -> None:
    rng = np.random.default_rng(7)
    acc = tuple(rng.uniform(-20, 20, 3))
    gyro = tuple(rng.uniform(-5, 5, 3))
    q = rng.normal(size=4)
    q = tuple(q / np.linalg.norm(q))
    raw = encode_mtdata2(
        packet_counter=70000,
        sample_time_fine=2**32 + 9,
        acc=acc,
        gyro=gyro,
        quaternion=q,
        precision=precision,
        frame=frame,
    )
    (msg,) = XbusParser().feed(raw)
    assert msg.mid == Mid.MTDATA2
    m = decode_mtdata2(msg.data)
    tol = TOLERANCE[precision] * 4
    assert m.packet_counter == 70000 % 65536
    assert m.sample_time_fine == 9
    assert m.frame == Frame[frame]
    np.testing.assert_allclose(m.acc, acc, rtol=0, atol=tol)
    np.testing.assert_allclose(m.gyro, gyro, rtol=0, atol=tol)
    np.testing.assert_allclose(m.quaternion, q, rtol=0, atol=tol)
    # the general walker and the stream decoder agree
    (s,) = ImuStreamDecoder().feed(0, raw)
    assert s.acc == m.acc and s.gyro == m.gyro and s.quaternion == m.quaternion


@pytest.mark.parametrize(
    ("frame", "expected"),
    [(Frame.ENU, (1.0, 2.0, 3.0)), (Frame.NED, (2.0, 1.0, -3.0)), (Frame.NWU, (-2.0, 1.0, 3.0))],
)
def test_frame_bits_map_vectors_to_enu(frame: Frame, expected: tuple[float, ...]) -> None:
    item = encode_item(Xdi.ACCELERATION | frame, struct.pack(">3f", 1.0, 2.0, 3.0))
    assert decode_mtdata2(item).acc == expected
    assert frame_to_enu((1.0, 2.0, 3.0), frame) == expected


def test_at_rest_gravity_reads_up_in_enu_from_ned() -> None:
    # An accelerometer at rest reads +g along "up": -g on the NED down axis.
    item = encode_item(Xdi.ACCELERATION | Frame.NED, struct.pack(">3f", 0.0, 0.0, -9.81))
    assert decode_mtdata2(item).acc == pytest.approx((0.0, 0.0, 9.81), rel=1e-6)


@pytest.mark.parametrize("frame", [Frame.NED, Frame.NWU])
def test_quaternion_frame_change_is_consistent_with_vectors(frame: Frame) -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    item = encode_item(Xdi.QUATERNION | frame | Precision.FLOAT64, struct.pack(">4d", *q))
    q_enu = decode_mtdata2(item).quaternion
    v_sensor = (0.3, -1.2, 0.7)
    # rotating a sensor vector with q gives it in `frame`; with q_enu, in ENU
    in_frame = _rotate(tuple(q), v_sensor)
    np.testing.assert_allclose(_rotate(q_enu, v_sensor), frame_to_enu(in_frame, frame), atol=1e-12)


def test_fixed_point_layouts_from_the_protocol() -> None:
    # 12.20: 1.5 * 2**20 = 0x00180000
    fp1220 = encode_item(Xdi.TEMPERATURE | Precision.FP1220, bytes.fromhex("00180000"))
    assert decode_mtdata2(fp1220).temperature == 1.5
    # 16.32: -1.5 = -2 + 0.5: fraction 0x80000000 first, then integer part -2 (0xFFFE)
    fp1632 = encode_item(Xdi.TEMPERATURE | Precision.FP1632, bytes.fromhex("80000000FFFE"))
    assert decode_mtdata2(fp1632).temperature == -1.5


def test_scalar_items_and_unknown_xdis() -> None:
    data = b"".join(
        [
            encode_item(0x7770, b"\x01\x02\x03\x04\x05"),  # unknown
            encode_item(Xdi.STATUS_WORD, bytes.fromhex("00000083")),
            encode_item(Xdi.BARO_PRESSURE, struct.pack(">I", 101325)),
            encode_item(Xdi.EULER_ANGLES, struct.pack(">3f", 1.0, -2.0, 90.0)),
            encode_item(Xdi.FREE_ACCELERATION | Frame.NED, struct.pack(">3f", 0.5, 0.25, 1.0)),
            encode_item(0x0A10, b""),  # unknown, empty
        ]
    )
    m = decode_mtdata2(data)
    assert m.unknown_items == 2
    assert m.status_word == 0x83
    assert m.baro_pressure == 101325
    assert m.euler == (1.0, -2.0, 90.0)
    assert m.free_acc == (0.25, 0.5, -1.0)
    assert m.acc is None and m.packet_counter is None


@pytest.mark.parametrize(
    "data",
    [
        b"\x40",  # header cut
        b"\x40\x20\x0c" + bytes(8),  # value cut
        encode_item(Xdi.ACCELERATION, bytes(8)),  # wrong size for float32 x 3
        encode_item(Xdi.PACKET_COUNTER, bytes(4)),  # wrong size for uint16
    ],
)
def test_truncated_or_malformed_items_raise_one_line(data: bytes) -> None:
    with pytest.raises(ProtocolError) as info:
        decode_mtdata2(data)
    assert "\n" not in str(info.value)


def test_stream_decoder_counts_bad_payload_and_continues() -> None:
    frames = _frames(3)
    bad = build_frame(Mid.MTDATA2, b"\x40\x20\x0c\x00")
    dec = ImuStreamDecoder()
    samples = dec.feed(0, frames[0] + bad + frames[1] + frames[2])
    assert [s.packet_counter for s in samples] == [0, 1, 2]
    assert dec.parse_errors == 1


def test_extended_length_frame_with_unknown_items() -> None:
    items = [encode_item(0x7000 + i * 16, bytes(40)) for i in range(8)]
    items.insert(3, encode_item(Xdi.ACCELERATION, struct.pack(">3f", 1.0, 2.0, 3.0)))
    items.append(encode_item(Xdi.RATE_OF_TURN, struct.pack(">3f", 0.1, 0.2, 0.3)))
    items.append(encode_item(Xdi.PACKET_COUNTER, struct.pack(">H", 9)))
    frame = build_frame(Mid.MTDATA2, b"".join(items))
    assert frame[3] == 0xFF
    dec = ImuStreamDecoder()
    (s,) = dec.feed(0, frame)
    assert s.acc == (1.0, 2.0, 3.0)
    assert s.gyro == pytest.approx((0.1, 0.2, 0.3))
    assert s.packet_counter == 9 and s.device_t_ns == -1
    assert dec.unknown_items == 8


def test_sample_without_gyro_is_nan_and_counted() -> None:
    frame = build_frame(Mid.MTDATA2, encode_item(Xdi.ACCELERATION, struct.pack(">3f", 0, 0, 9.8)))
    dec = ImuStreamDecoder()
    (s,) = dec.feed(0, frame)
    assert all(math.isnan(g) for g in s.gyro)
    assert dec.incomplete == 1


# -- the stream decoder -------------------------------------------------------------------
def _sample_frame(pc: int, stf: int) -> bytes:
    return encode_mtdata2(
        packet_counter=pc, sample_time_fine=stf, acc=(0.0, 0.0, 9.8), gyro=(0.0, 0.0, 0.1)
    )


def test_packet_counter_gaps_and_wrap() -> None:
    counters = [65533, 65534, 65535, 0, 1, 5, 6, 65530]
    dec = ImuStreamDecoder()
    samples = dec.feed(0, b"".join(_sample_frame(pc, 0) for pc in counters))
    assert [s.packet_counter for s in samples] == counters
    assert dec.dropped == 3  # 2, 3, 4 missing; the wrap 65535 -> 0 loses nothing
    assert dec.counter_jumps == 1  # 6 -> 65530 is a step back (a restart), not lost samples


def test_sample_time_fine_is_unwrapped_to_ns() -> None:
    ticks = [2**32 - 8, 2**32 - 3, 2, 7]
    dec = ImuStreamDecoder()
    samples = dec.feed(0, b"".join(_sample_frame(i, t) for i, t in enumerate(ticks)))
    t0 = samples[0].device_t_ns
    assert t0 == (2**32 - 8) * 100_000
    assert [s.device_t_ns - t0 for s in samples] == [0, 500_000, 1_000_000, 1_500_000]


def test_port_frame_applies_to_untagged_items() -> None:
    raw = _sample_frame(0, 0)  # tagged ENU (00): fast path
    (enu,) = ImuStreamDecoder().feed(0, raw)
    (ned,) = ImuStreamDecoder(port_frame="NED").feed(0, raw)
    assert enu.acc == pytest.approx((0.0, 0.0, 9.8))
    assert ned.acc == pytest.approx((0.0, 0.0, -9.8))
    assert ned.gyro == pytest.approx(frame_to_enu(enu.gyro, "NED"))


@pytest.mark.parametrize("quaternion", [False, True])
def test_bulk_encoder_matches_single_encoder(quaternion: bool) -> None:
    rng = np.random.default_rng(11)
    n = 50
    pc = rng.integers(0, 2**20, n)
    stf = rng.integers(0, 2**34, n)
    acc, gyro, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    bulk = encode_mtdata2_frames(pc, stf, acc, gyro, q if quaternion else None)
    for i in range(n):
        single = encode_mtdata2(
            packet_counter=int(pc[i]),
            sample_time_fine=int(stf[i]),
            acc=acc[i],
            gyro=gyro[i],
            quaternion=q[i] if quaternion else None,
        )
        assert bulk[i] == single
    samples = ImuStreamDecoder().feed(0, b"".join(bulk))
    np.testing.assert_array_equal([s.acc for s in samples], acc.astype(np.float32))
    assert [s.packet_counter for s in samples] == list(pc % 65536)


# -- properties ------------------------------------------------------------------------------
_STREAM = b"".join(
    [*_frames(6), build_frame(Mid.GO_TO_CONFIG_ACK), *_frames(4, start=6, quaternion=True)]
)
_PAYLOADS = XbusParser().feed(_STREAM)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.binary(max_size=600), max_size=8))
def test_random_bytes_never_raise(chunks: list[bytes]) -> None:
    dec = ImuStreamDecoder()
    for chunk in chunks:
        for s in dec.feed(0, chunk):
            assert len(s.acc) == 3 and len(s.gyro) == 3
    parser = dec.parser
    assert parser.buffered <= MAX_DATA_LEN + 7


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(min_value=0, max_value=len(_STREAM)), max_size=12))
def test_random_splits_give_the_same_messages(cuts: list[int]) -> None:
    bounds = [0, *sorted(cuts), len(_STREAM)]
    parser = XbusParser()
    got = []
    for a, b in itertools.pairwise(bounds):
        got += parser.feed(_STREAM[a:b])
    assert got == _PAYLOADS


_NO_PREAMBLE = st.binary(max_size=80).map(lambda b: b.replace(b"\xfa", b"\x00"))


@settings(max_examples=200, deadline=None)
@given(st.lists(_NO_PREAMBLE, min_size=len(_PAYLOADS) + 1, max_size=len(_PAYLOADS) + 1))
def test_frames_embedded_in_garbage_are_all_recovered(garbage: list[bytes]) -> None:
    frames = [build_frame(m.mid, m.data) for m in _PAYLOADS]
    stream = b"".join(g + f for g, f in zip(garbage, [*frames, b""], strict=True))
    parser = XbusParser()
    assert parser.feed(stream) == _PAYLOADS
    assert parser.garbage_bytes == sum(len(g) for g in garbage)


def test_fake_preamble_spanning_real_frames_loses_nothing() -> None:
    # A fake header in the garbage claims 200 bytes: its checksum fails once they arrive, and
    # the search resumes one byte later, so every real frame inside it is still found.
    frames = [build_frame(m.mid, m.data) for m in _PAYLOADS]
    parser = XbusParser()
    first = parser.feed(b"\x01\xfa\xff\x36\xc8" + frames[0])
    rest = parser.feed(b"".join(frames[1:]))
    assert first + rest == _PAYLOADS
    assert parser.checksum_errors == 1


_ITEM = st.tuples(
    st.sampled_from([int(x) for x in Xdi] + [0x7770]),
    st.integers(min_value=0, max_value=15),
    st.binary(max_size=40),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=60).map(lambda b: [b]), st.lists(_ITEM, max_size=6))))
def test_checksummed_junk_payloads_never_raise(payloads: list) -> None:
    # Frames that pass the checksum but carry nonsense items reach the MTData2 walker.
    stream = b""
    for p in payloads:
        if p and isinstance(p[0], bytes):
            data = p[0]
        else:
            data = b"".join(encode_item(xdi | fmt, value) for xdi, fmt, value in p)
        stream += build_frame(Mid.MTDATA2, data)
    dec = ImuStreamDecoder()
    samples = dec.feed(0, stream)
    assert len(samples) + dec.parse_errors == len(payloads)


# -- many reads at once (replay): the same samples as read by read --------------------------
def _serial_reads(seed: int, quaternion: bool, n: int = 3000) -> list:
    """Reads of an MTi stream with lost packets, a SampleTimeFine wrap, a repeated device
    time, a corrupt frame, garbage and an ack; host latency that drops by more than a
    sample period halfway (the clock alignment then keeps its offset), cut at random."""
    from tracksense.drivers.samples import SerialChunk

    rng = np.random.default_rng(seed)
    stf = (np.arange(n) * 25 + 2**32 - 5000) % 2**32
    stf[1000] = stf[999]  # a repeated device time
    q = rng.normal(size=(n, 4)) if quaternion else None
    frames = encode_mtdata2_frames(
        np.arange(n), stf, rng.normal(0, 3, (n, 3)), rng.normal(0, 1, (n, 3)), q
    )
    frames = [f for f, keep in zip(frames, rng.random(n) > 0.01, strict=True) if keep]
    frames[100] = frames[100][:10] + bytes([frames[100][10] ^ 1]) + frames[100][11:]
    frames.insert(200, b"\x00\x13garbage")
    frames.insert(300, build_frame(Mid.GO_TO_CONFIG_ACK))
    blob = b"".join(frames)
    cuts = np.unique(np.r_[0, rng.choice(len(blob), len(frames) // 2, replace=False), len(blob)])
    sample_ns = 2_500_000 * cuts[1:] // len(frames[0])
    latency = np.where(cuts[1:] < len(blob) // 2, 9_000_000, 1_000_000)
    t = 1_700_000_000 * 10**9 + sample_ns + latency + rng.integers(0, 3_000_000, len(sample_ns))
    return [SerialChunk(int(x), blob[a:b]) for x, a, b in zip(t, cuts[:-1], cuts[1:], strict=True)]


@pytest.mark.parametrize(
    ("quaternion", "frame"), [(False, "ENU"), (True, "ENU"), (False, "NED"), (True, "NWU")]
)
def test_serial_block_equals_read_by_read(quaternion: bool, frame: str) -> None:
    """StreamLogger.on_serial_block (numpy framing and decoding, vectorised clock
    alignment) gives the samples, host times, counters and state of on_serial_chunk read by
    read, whatever the cuts between blocks."""
    from tracksense.config import load_vehicle_config
    from tracksense.drivers.logger import StreamLogger
    from tracksense.drivers.samples import SerialBlock

    reads = _serial_reads(len(frame) + quaternion, quaternion)
    ref, bulk = (StreamLogger(None, load_vehicle_config()) for _ in range(2))
    for logger in (ref, bulk):
        logger.imu_decoder = ImuStreamDecoder(port_frame=frame)
    want = [s for r in reads for s in ref.on_serial_chunk(r)]
    cuts = np.unique(np.r_[0, np.random.default_rng(5).choice(len(reads), 12), len(reads)])
    blocks = [SerialBlock.from_chunks(reads[a:b]) for a, b in itertools.pairwise(cuts)]
    got = [bulk.on_serial_block(block) for block in blocks]
    assert len(want) > 2900
    for name, column in (
        ("t_ns", [s.t_ns for s in want]),
        ("acc", [s.acc for s in want]),
        ("gyro", [s.gyro for s in want]),
        ("packet_counter", [s.packet_counter for s in want]),
        ("device_t_ns", [s.device_t_ns for s in want]),
    ):
        np.testing.assert_array_equal(np.concatenate([getattr(g, name) for g in got]), column)
    if quaternion:
        np.testing.assert_array_equal(
            np.concatenate([g.quaternion for g in got]), [s.quaternion for s in want]
        )
    a, b = ref.imu_decoder, bulk.imu_decoder
    for name in ("samples", "dropped", "parse_errors", "counter_jumps", "other_messages"):
        assert getattr(a, name) == getattr(b, name), name
    for name in ("frames", "checksum_errors", "garbage_bytes", "resyncs", "buffered"):
        assert getattr(a.parser, name) == getattr(b.parser, name), name
    assert a.dropped > 0 and a.parser.checksum_errors == 1 and a.other_messages
    assert (ref._imu_offset, ref._imu_last) == (bulk._imu_offset, bulk._imu_last)
    assert ref.stats.as_dict() == bulk.stats.as_dict()
