"""CAN motor controller: DBC decode/encode, the ODrive profile, and python-can's virtual bus."""

from __future__ import annotations

import itertools
import math
import re
import time
import uuid
from importlib import resources

import can
import cantools
import numpy as np
import pytest

from tracksense.config import load_vehicle_config, parse_vehicle_config
from tracksense.drivers.can_bus import (
    ODRIVE_DBC,
    MotorDecoder,
    decode_terrain_status,
    encode_terrain_status,
    load_dbc,
)
from tracksense.drivers.can_driver import CanDriver
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.samples import CanFrame, CanFrameBlock, MotorBlock
from tracksense.errors import ConfigError, DriverError, ProtocolError

STEP_NS = 10_000_000  # 100 Hz controller cycle
# Half an LSB of the default DBC's scaled signals (cantools rounds to the nearest step).
CURRENT_Q, SPEED_Q, VOLTAGE_Q = 0.005, 0.0005, 0.05


def _maxxii_text() -> str:
    return (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text("utf-8")


def _with_can(can_section: str) -> str:
    """maxxii.toml with its [can] section (and its sub-tables) replaced."""
    text = _maxxii_text()
    new, count = re.subn(r"\[can\].*?(?=\[imu\])", can_section.strip() + "\n\n", text, flags=re.S)
    assert count == 1
    return new


ODRIVE_CAN = """
[can]
interface = "virtual"
channel = "odrive0"
dbc = "odrive_cansimple.dbc"
speed_unit = "rev/s"
speed_on_motor_shaft = true

[can.signals]
current_left = "Axis0_Get_Iq.Iq_Measured"
current_right = "Axis1_Get_Iq.Iq_Measured"
speed_left = "Axis0_Get_Encoder_Estimates.Vel_Estimate"
speed_right = "Axis1_Get_Encoder_Estimates.Vel_Estimate"
voltage = "Axis0_Get_Bus_Voltage_Current.Bus_Voltage"
"""

ENCODER_ONLY_CAN = """
[can]
dbc = "tracksense_dual_dc.dbc"
speed_unit = "rad/s"

[can.signals]
current_left = "MotorLeft.Current_L"
current_right = "MotorRight.Current_R"
encoder_left = "MotorLeft.Encoder_L"
encoder_right = "MotorRight.Encoder_R"
voltage = "MotorLeft.BusVoltage_L"
"""


@pytest.fixture(scope="module")
def config():
    return load_vehicle_config()


@pytest.fixture(scope="module")
def odrive_config():
    cfg = parse_vehicle_config(_with_can(ODRIVE_CAN), "<odrive test>")
    # only [can] differs from the bundled vehicle
    base = load_vehicle_config()
    assert cfg.drivetrain == base.drivetrain and cfg.vehicle == base.vehicle
    assert cfg.can != base.can
    return cfg


def _inputs(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "t_ns": 1_000_000_000 + np.arange(n, dtype=np.int64) * STEP_NS,
        "current_left": rng.uniform(-60, 60, n),
        "current_right": rng.uniform(-60, 60, n),
        "sprocket_speed_left": rng.uniform(-8, 8, n),
        "sprocket_speed_right": rng.uniform(-8, 8, n),
        "encoder_left": np.cumsum(rng.integers(0, 300, n)),
        "encoder_right": np.cumsum(rng.integers(0, 300, n)),
        "voltage": rng.uniform(11.0, 13.0, n),
        "fault": rng.integers(0, 16, n),
    }


def _assert_matches(block: MotorBlock, x: dict[str, np.ndarray], radius: float) -> None:
    np.testing.assert_allclose(block.current_left, x["current_left"], atol=CURRENT_Q + 1e-9)
    np.testing.assert_allclose(block.current_right, x["current_right"], atol=CURRENT_Q + 1e-9)
    for side in ("left", "right"):
        speed = getattr(block, f"sprocket_speed_{side}")
        np.testing.assert_allclose(speed, x[f"sprocket_speed_{side}"], atol=SPEED_Q + 1e-9)
        np.testing.assert_allclose(getattr(block, f"track_speed_{side}"), speed * radius)
    np.testing.assert_allclose(block.voltage, x["voltage"], atol=VOLTAGE_Q + 1e-9)


# -- DBC round trip ----------------------------------------------------------------------------
def test_dbc_round_trip(config):
    x = _inputs(300)
    frames = encode_motor_frames(config, **x)
    assert len(frames) == 2 * 300
    assert [f.arbitration_id for f in frames[:4]] == [0x101, 0x102, 0x101, 0x102]
    decoder = MotorDecoder(config)
    block = decoder.decode_frames(CanFrameBlock.from_frames(frames))
    assert len(block) == 300
    np.testing.assert_array_equal(block.t_ns, x["t_ns"])
    _assert_matches(block, x, config.drivetrain.sprocket_radius_m)
    np.testing.assert_array_equal(block.fault, x["fault"])  # OR of Fault_L and Fault_R (equal)
    assert decoder.counter_gaps == 0 and decoder.decode_errors == 0


def test_rolling_counter_increments_mod_16(config):
    frames = encode_motor_frames(config, **_inputs(40))
    db = load_dbc(config.dbc_path())
    left = db.get_message_by_name("MotorLeft")
    counters = [left.decode(f.data)["Counter_L"] for f in frames if f.arbitration_id == 0x101]
    assert counters == [i % 16 for i in range(40)]


def test_dropped_frame_keeps_cycles_aligned_and_counts_gap(config):
    x = _inputs(20)
    frames = encode_motor_frames(config, **x)
    del frames[10]  # the left frame of cycle 5: R5 must not pair with L6
    decoder = MotorDecoder(config)
    live = [s for f in frames if (s := decoder.feed(f)) is not None]
    assert decoder.flush() is None
    block = decoder.decode_frames(CanFrameBlock.from_frames(frames))
    assert decoder.counter_gaps == 2  # one lost frame, seen live and in decode_frames
    assert len(live) == len(block) == 20
    np.testing.assert_array_equal(MotorBlock.from_samples(live).current_right, block.current_right)
    np.testing.assert_array_equal(block.t_ns, x["t_ns"])
    assert math.isnan(block.current_left[5]) and math.isnan(block.sprocket_speed_left[5])
    keep = np.arange(20) != 5
    np.testing.assert_allclose(block.current_left[keep], x["current_left"][keep], atol=CURRENT_Q)
    np.testing.assert_allclose(block.current_right, x["current_right"], atol=CURRENT_Q)


def test_stream_starting_mid_cycle_stays_aligned(config):
    x = _inputs(6)
    frames = encode_motor_frames(config, **x)[1:]  # recording starts at R0
    block = MotorDecoder(config).decode_frames(CanFrameBlock.from_frames(frames))
    assert len(block) == 6
    assert math.isnan(block.current_left[0])
    np.testing.assert_allclose(block.current_left[1:], x["current_left"][1:], atol=CURRENT_Q)
    np.testing.assert_allclose(block.current_right, x["current_right"], atol=CURRENT_Q)


def test_out_of_range_value_is_a_protocol_error(config):
    x = _inputs(5)
    x["current_left"][3] = 1000.0
    with pytest.raises(ProtocolError, match=r"MotorLeft\.Current_L.*index 3"):
        encode_motor_frames(config, **x)


# -- cycle assembly ----------------------------------------------------------------------------
def test_missing_side_gives_nan_never_held(config):
    x = _inputs(3)
    frames = encode_motor_frames(config, **x)  # L0 R0 L1 R1 L2 R2
    del frames[3]  # R1 lost
    decoder = MotorDecoder(config)
    samples = [s for f in frames if (s := decoder.feed(f)) is not None]
    assert decoder.flush() is None  # the last cycle was complete
    assert len(samples) == 3
    mid = samples[1]
    assert math.isnan(mid.current_right) and math.isnan(mid.sprocket_speed_right)
    assert math.isnan(mid.track_speed_right)
    assert mid.current_left == pytest.approx(x["current_left"][1], abs=CURRENT_Q)
    assert samples[2].current_right == pytest.approx(x["current_right"][2], abs=CURRENT_Q)


def test_unknown_ids_counted_and_recorded(config):
    x = _inputs(4)
    frames = encode_motor_frames(config, **x)
    stranger = CanFrame(int(x["t_ns"][0]), 0x7AB, b"\x01\x02")
    ext = CanFrame(int(x["t_ns"][0]), 0x101, frames[0].data, is_extended=True)
    status = encode_terrain_status(
        None, class_id=1, confidence=0.5, valid=True, reason=0, counter=0, t_ns=0
    )
    mixed = [stranger, *frames[:2], ext, status, stranger, *frames[2:]]
    block = CanFrameBlock.from_frames(mixed)
    assert len(block) == len(mixed)  # the raw record keeps every frame
    decoder = MotorDecoder(config)
    out = decoder.decode_frames(block)
    assert len(out) == 4
    assert decoder.unknown_ids[0x7AB] == 2
    assert decoder.unknown_ids[0x101] == 1  # same id, but extended: not the DBC's message
    assert decoder.ignored_ids[0x200] == 1  # in the DBC, no role
    _assert_matches(out, {k: v[:4] for k, v in x.items()}, config.drivetrain.sprocket_radius_m)


def test_short_frame_counts_decode_error(config):
    frames = encode_motor_frames(config, **_inputs(2))
    bad = CanFrame(frames[0].t_ns, 0x101, frames[0].data[:3])
    decoder = MotorDecoder(config)
    assert decoder.feed(bad) is None
    assert decoder.decode_errors == 1


# -- encoder counts ----------------------------------------------------------------------------
@pytest.mark.parametrize("direction", [1, -1])
def test_encoder_count_wrap_around(direction):
    cfg = parse_vehicle_config(_with_can(ENCODER_ONLY_CAN), "<encoder test>")
    n = 40
    cpr = cfg.drivetrain.encoder_counts_per_rev
    rng = np.random.default_rng(3)
    steps = direction * rng.integers(20, 60, n)
    start = 65_300 if direction > 0 else 200
    counts = start + np.cumsum(steps)  # crosses 65535 -> 0 (or 0 -> 65535 backwards)
    x = _inputs(n)
    del x["sprocket_speed_left"], x["sprocket_speed_right"]
    x["encoder_left"], x["encoder_right"] = counts, 3 * counts
    frames = encode_motor_frames(cfg, **x)
    wire = [
        cantools.database.load_file(str(cfg.dbc_path())).decode_message(0x101, f.data)
        for f in frames
        if f.arbitration_id == 0x101
    ]
    wire_counts = np.array([w["Encoder_L"] for w in wire])
    assert wire_counts.max() <= 65535 and np.any(np.abs(np.diff(wire_counts)) > 30_000)
    block = MotorDecoder(cfg).decode_frames(CanFrameBlock.from_frames(frames))
    expected = np.diff(counts) * 2 * math.pi / cpr / (STEP_NS * 1e-9)
    assert math.isnan(block.sprocket_speed_left[0])  # no previous count yet
    np.testing.assert_allclose(block.sprocket_speed_left[1:], expected, rtol=1e-9)
    np.testing.assert_allclose(block.sprocket_speed_right[1:], 3 * expected, rtol=1e-9)
    np.testing.assert_allclose(
        block.track_speed_left[1:], expected * cfg.drivetrain.sprocket_radius_m, rtol=1e-9
    )


# -- ODrive profile ----------------------------------------------------------------------------
def test_odrive_dbc_layout():
    db = load_dbc(resources.files("tracksense.drivers") / "dbc" / ODRIVE_DBC)
    for node, side in ((0, "left"), (1, "right")):
        for cmd, name in (
            (0x01, "Heartbeat"),
            (0x09, "Get_Encoder_Estimates"),
            (0x14, "Get_Iq"),
            (0x17, "Get_Bus_Voltage_Current"),
        ):
            message = db.get_message_by_frame_id((node << 5) | cmd)
            assert message.name == f"Axis{node}_{name}", side
    iq = db.get_message_by_name("Axis1_Get_Iq")
    data = iq.encode({"Iq_Setpoint": 2.0, "Iq_Measured": -1.5})
    # little-endian float32s: setpoint in bytes 0-3, measured in 4-7
    assert np.frombuffer(data, "<f4").tolist() == [2.0, -1.5]


def test_odrive_profile_round_trip(odrive_config):
    db = load_dbc(odrive_config.dbc_path())
    gear = odrive_config.drivetrain.gear_ratio
    radius = odrive_config.drivetrain.sprocket_radius_m
    rng = np.random.default_rng(7)
    n = 50
    iq = rng.uniform(-20, 20, (n, 2))
    vel = rng.uniform(-40, 40, (n, 2))  # motor rev/s
    vbus = rng.uniform(22, 26, n)
    frames = []
    for i in range(n):
        t = 5_000_000_000 + i * STEP_NS
        for node in (0, 1):
            for name, values in (
                ("Get_Iq", {"Iq_Setpoint": 0.0, "Iq_Measured": iq[i, node]}),
                ("Get_Encoder_Estimates", {"Pos_Estimate": 0.1 * i, "Vel_Estimate": vel[i, node]}),
                (
                    "Heartbeat",
                    {
                        "Axis_Error": 0,
                        "Axis_State": 8,
                        "Procedure_Result": 0,
                        "Trajectory_Done_Flag": 1,
                    },
                ),
            ):
                message = db.get_message_by_name(f"Axis{node}_{name}")
                frames.append(CanFrame(t, message.frame_id, message.encode(values)))
        bus = db.get_message_by_name("Axis0_Get_Bus_Voltage_Current")
        frames.insert(
            -3, CanFrame(t, bus.frame_id, bus.encode({"Bus_Voltage": vbus[i], "Bus_Current": 1.0}))
        )
    decoder = MotorDecoder(odrive_config)
    samples = [s for f in frames if (s := decoder.feed(f)) is not None]
    assert len(samples) == n
    assert decoder.ignored_ids == {0x001: n, 0x021: n}  # heartbeats: known, no role
    f32 = lambda a: a.astype(np.float32).astype(np.float64)  # noqa: E731 - wire precision
    np.testing.assert_allclose([s.current_left for s in samples], f32(iq[:, 0]))
    np.testing.assert_allclose([s.current_right for s in samples], f32(iq[:, 1]))
    sprocket = f32(vel) * 2 * math.pi / gear
    np.testing.assert_allclose([s.sprocket_speed_left for s in samples], sprocket[:, 0])
    np.testing.assert_allclose([s.sprocket_speed_right for s in samples], sprocket[:, 1])
    np.testing.assert_allclose([s.track_speed_right for s in samples], sprocket[:, 1] * radius)
    np.testing.assert_allclose([s.voltage for s in samples], f32(vbus))


def test_odrive_encode_motor_frames_round_trip(odrive_config):
    x = _inputs(100, seed=5)
    del x["encoder_left"], x["encoder_right"], x["fault"]
    frames = encode_motor_frames(odrive_config, **x)
    # Get_Encoder_Estimates, Get_Iq, Get_Bus_Voltage_Current of axis 0, then two of axis 1
    assert [f.arbitration_id for f in frames[:5]] == [0x009, 0x014, 0x017, 0x029, 0x034]
    block = MotorDecoder(odrive_config).decode_frames(CanFrameBlock.from_frames(frames))
    for key in ("current_left", "current_right", "sprocket_speed_left", "voltage"):
        np.testing.assert_allclose(getattr(block, key), x[key], rtol=1e-6, atol=1e-6)


# -- configuration errors ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("signals", "pattern"),
    [
        ({"speed_left": "MotorLeft.Sped_L"}, r"can\.signals\.speed_left: .*no signal 'Sped_L'"),
        ({"current_right": "MotorRigth.Current_R"}, r"current_right: no message 'MotorRigth'"),
        ({"voltage": "BusVoltage_L"}, r"can\.signals\.voltage = 'BusVoltage_L': expected"),
        ({"current_left": None}, r"can\.signals\.current_left: missing"),
        ({"speed_right": None, "encoder_right": None}, r"can\.signals\.speed_right: missing"),
    ],
)
def test_bad_role_mapping_is_one_line_config_error(config, signals, pattern):
    mapping = dict(config.can.signals)
    for role, ref in signals.items():
        if ref is None:
            mapping.pop(role)
        else:
            mapping[role] = ref
    lines = "\n".join(f'{role} = "{ref}"' for role, ref in mapping.items())
    cfg = parse_vehicle_config(_with_can(f"[can]\n[can.signals]\n{lines}\n"), "<bad.toml>")
    with pytest.raises(ConfigError, match=pattern) as info:
        MotorDecoder(cfg)
    assert "\n" not in str(info.value) and "<bad.toml>" in str(info.value)


def test_mapped_role_without_input_is_config_error(config):
    x = _inputs(3)
    del x["voltage"]
    with pytest.raises(ConfigError, match="voltage"):
        encode_motor_frames(config, **x)


# -- TerrainStatus -----------------------------------------------------------------------------
@pytest.mark.parametrize(("reason", "code"), [(0, 0), ("stale_imu", 1), (4, 4)])
def test_terrain_status_round_trip(config, reason, code):
    db = load_dbc(config.dbc_path())
    frame = encode_terrain_status(
        db, class_id=3, confidence=0.81, valid=True, reason=reason, counter=17, t_ns=123
    )
    assert frame.arbitration_id == 0x200 and frame.dlc == 4
    status = decode_terrain_status(db, frame)
    assert (status.t_ns, status.class_id, status.valid, status.reason) == (123, 3, True, code)
    assert status.counter == 1  # 17 mod 16
    assert status.confidence == pytest.approx(0.81, abs=0.002 + 1e-9)


def test_terrain_status_rejects_bad_values(config):
    with pytest.raises(ProtocolError, match="TerrainStatus"):
        encode_terrain_status(
            None, class_id=300, confidence=0.5, valid=False, reason=0, counter=0, t_ns=0
        )
    with pytest.raises(ProtocolError, match="0x101"):
        decode_terrain_status(None, CanFrame(0, 0x101, bytes(8)))


# -- python-can virtual bus, end to end --------------------------------------------------------
def _recv_n(driver: CanDriver, n: int, timeout_s: float = 10.0) -> list[CanFrame]:
    out: list[CanFrame] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        frame = driver.recv(timeout=0.5)
        if frame is not None:
            out.append(frame)
    return out


def test_virtual_bus_end_to_end(config):
    channel = f"ts-{uuid.uuid4()}"
    x = _inputs(200, seed=11)
    frames = encode_motor_frames(config, **x, channel=channel)
    stranger = CanFrame(0, 0x3FF, b"\xaa")
    # frames stamped as an adapter would (their encoded times from now on), not at each
    # send(): a busy machine may pause the sender inside a cycle's burst
    epoch0 = time.time()
    with (
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as sender,
        CanDriver.from_config(config, channel=channel) as driver,
    ):
        assert driver.is_open and driver.interface == "virtual"
        sender.send(
            can.Message(
                timestamp=epoch0,
                arbitration_id=stranger.arbitration_id,
                data=stranger.data,
                is_extended_id=False,
            )
        )
        for f in frames:
            sender.send(
                can.Message(
                    timestamp=epoch0 + (f.t_ns - frames[0].t_ns) * 1e-9,
                    arbitration_id=f.arbitration_id,
                    data=f.data,
                    is_extended_id=f.is_extended,
                )
            )
        received = _recv_n(driver, len(frames) + 1)
    assert not driver.is_open
    assert len(received) == len(frames) + 1
    assert driver.stats.samples == len(received)
    assert driver.stats.bytes == sum(f.dlc for f in received)
    now_ns = time.time_ns()
    assert all(abs(f.t_ns - now_ns) < 60e9 for f in received)  # epoch ns from python-can
    assert [f.data for f in received[1:]] == [f.data for f in frames]
    decoder = MotorDecoder(config)
    samples = [s for f in received if (s := decoder.feed(f)) is not None]
    assert decoder.unknown_ids == {0x3FF: 1}
    block = MotorBlock.from_samples(samples)
    assert len(block) == 200
    _assert_matches(block, x, config.drivetrain.sprocket_radius_m)
    assert np.all(np.diff(block.t_ns) >= 0)


def test_driver_sends_terrain_status(config):
    channel = f"ts-{uuid.uuid4()}"
    frame = encode_terrain_status(
        None, class_id=2, confidence=0.9, valid=True, reason="ok", counter=5, t_ns=0
    )
    with (
        CanDriver("virtual", channel) as driver,
        can.Bus(interface="virtual", channel=channel) as listener,
    ):
        driver.send(frame)
        msg = listener.recv(timeout=2.0)
    assert msg is not None and driver.stats.extra["sent"] == 1
    status = decode_terrain_status(None, CanFrame(0, msg.arbitration_id, bytes(msg.data)))
    assert (status.class_id, status.counter, status.reason) == (2, 5, 0)


def test_error_frames_counted_and_bus_off_raises():
    channel = f"ts-{uuid.uuid4()}"
    with (
        CanDriver("virtual", channel) as driver,
        can.Bus(interface="virtual", channel=channel) as sender,
    ):
        sender.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8)))
        sender.send(can.Message(arbitration_id=0x010, data=b"\x01"))
        assert driver.recv(timeout=2.0).arbitration_id == 0x010
        assert driver.stats.extra["error_frames"] == 1
        sender.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
        with pytest.raises(DriverError, match="bus off on virtual:"):
            driver.recv(timeout=2.0)


@pytest.mark.parametrize(
    ("interface", "channel"), [("no_such_interface", "x0"), ("socketcan", "tsnope0")]
)
def test_opening_bad_interface_is_one_line_driver_error(interface, channel):
    driver = CanDriver(interface, channel, bitrate=500_000)
    with pytest.raises(DriverError) as info:
        driver.open()
    text = str(info.value)
    assert f"{interface}:{channel}" in text and "\n" not in text
    assert info.value.__cause__ is not None
    assert not driver.is_open
    with pytest.raises(DriverError, match="closed"):
        driver.recv(timeout=0.0)


# -- the vectorised block decoder: the same as cantools frame by frame -----------------------
def _random_block(db, n: int, seed: int) -> CanFrameBlock:
    """Frames of every DBC id plus unknown ones, random bytes with edge patterns (all 0,
    all 1, sign bits), short frames (cantools refuses them), times with gaps and repeats."""
    rng = np.random.default_rng(seed)
    ids = [m.frame_id for m in db.messages] + [0x7FF, 5]
    arb = rng.choice(ids, n).astype(np.uint32)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    edge = rng.integers(0, 5, n)
    data[edge == 1] = 0
    data[edge == 2] = 0xFF
    data[edge == 3] = 0x80
    data[edge == 4] = 0x7F
    dlc = rng.choice([8, 8, 8, 8, 8, 2, 0], n).astype(np.uint8)
    data[np.arange(8)[None, :] >= dlc[:, None]] = 0
    t = 1_000_000_000 + np.cumsum(rng.choice([0, 1, 2_000_000, 5_000_000, 40_000_000], n))
    return CanFrameBlock(t.astype(np.int64), arb, np.zeros(n, bool), dlc, data)


def _block_part(b: CanFrameBlock, i: int, j: int) -> CanFrameBlock:
    return CanFrameBlock(b.t_ns[i:j], b.arbitration_id[i:j], b.is_extended[i:j], b.dlc[i:j],
                         b.data[i:j])  # fmt: skip


@pytest.mark.parametrize("profile", ["default", "odrive", "encoder"])
def test_feed_block_equals_cantools_frame_by_frame(profile, config, odrive_config):
    """feed_block (numpy on the DBC layout) gives the samples, counters and state that
    feed() gives frame by frame through cantools, whatever the cuts between blocks."""
    cfg = {
        "default": config,
        "odrive": odrive_config,
        "encoder": parse_vehicle_config(_with_can(ENCODER_ONLY_CAN), "<encoder test>"),
    }[profile]
    ref, bulk = MotorDecoder(cfg), MotorDecoder(cfg)
    assert bulk._bulk is not None  # the shipped DBCs take the vectorised path
    block = _random_block(ref.db, 4000, seed=len(profile))
    want = [s for s in map(ref.feed, block.frames()) if s is not None]
    cuts = [0, 1, 2, 3, 97, 98, 1500, 3999, 4000]
    got = [bulk.feed_block(_block_part(block, i, j)) for i, j in itertools.pairwise(cuts)]
    want.append(ref.flush())
    tail = bulk.flush()
    assert tail is not None and want[-1] is not None
    fields = ["t_ns", "current_left", "current_right", "sprocket_speed_left",
              "sprocket_speed_right", "track_speed_left", "track_speed_right", "voltage",
              "fault"]  # fmt: skip
    for f in fields:
        joined = np.concatenate([getattr(g, f) for g in got] + [[getattr(tail, f)]])
        np.testing.assert_array_equal(joined, [getattr(s, f) for s in want], err_msg=f)
    assert len(want) > 500
    assert ref.decode_errors == bulk.decode_errors > 0  # short frames counted, not decoded
    assert ref.unknown_ids == bulk.unknown_ids and sum(ref.unknown_ids.values()) > 0
    assert ref.ignored_ids == bulk.ignored_ids
    assert ref.counter_gaps == bulk.counter_gaps
    # decode_frames (from scratch) is the same path: the live state stays as it was
    again = bulk.decode_frames(block)
    np.testing.assert_array_equal(again.t_ns, [s.t_ns for s in want])


def test_a_dbc_with_a_layout_error_keeps_cantools_reason(tmp_path) -> None:
    """Review drv 6: a DBC that parses but whose signals overlap is named as such (cantools'
    message), not "not a DBC file"; a file that does not parse still quotes none of itself."""
    text = load_vehicle_config().dbc_path().read_text()
    moved = text.replace(" SG_ Speed_L : 16|16@1-", " SG_ Speed_L : 8|16@1-")
    assert moved != text
    bad = tmp_path / "overlap.dbc"
    bad.write_text(moved)
    with pytest.raises(ConfigError) as err:
        load_dbc(bad)
    why = str(err.value)
    assert "\n" not in why and "cannot load DBC" in why and "not a DBC file" not in why
    assert "Speed_L and Current_L are overlapping in message MotorLeft" in why
    secret = tmp_path / "secret.dbc"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    with pytest.raises(ConfigError) as err:
        load_dbc(secret)
    assert "not a DBC file" in str(err.value) and "/bin/bash" not in str(err.value)
