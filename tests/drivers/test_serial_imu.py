"""XsensImuDriver on a real pseudo-terminal, with a fake MTi on the master side."""

from __future__ import annotations

import contextlib
import os
import select
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from tracksense.config import load_vehicle_config
from tracksense.drivers.mtdata2 import encode_mtdata2_frames
from tracksense.drivers.samples import ImuSample, SerialChunk
from tracksense.drivers.serial_imu import XsensImuDriver, default_output_configuration
from tracksense.drivers.xbus import (
    Mid,
    XbusMessage,
    XbusParser,
    ack_mid,
    build_frame,
    output_configuration_data,
)
from tracksense.errors import DriverError

N = 200


@pytest.fixture
def pty() -> Iterator[tuple[int, str]]:
    master, slave = os.openpty()
    name = os.ttyname(slave)
    yield master, name
    for fd in (master, slave):
        with contextlib.suppress(OSError):  # a test closed it to unplug the device
            os.close(fd)


def _stream(n: int = N) -> tuple[list[bytes], np.ndarray]:
    rng = np.random.default_rng(5)
    acc = rng.normal(size=(n, 3))
    pc = np.arange(n)
    return encode_mtdata2_frames(pc, pc * 25, acc, rng.normal(size=(n, 3))), acc


def _write_in_chunks(master: int, data: bytes, size: int = 97) -> None:
    for i in range(0, len(data), size):
        os.write(master, data[i : i + size])


def _collect(driver: XsensImuDriver, n: int, timeout: float = 2.0) -> list[ImuSample]:
    out = []
    while len(out) < n:
        s = driver.recv(timeout=timeout)
        if s is None:
            break
        out.append(s)
    return out


class FakeMti(threading.Thread):
    """Answers every request on the master side with its ack (or an error), then streams."""

    def __init__(self, master: int, stream: bytes, reply: str = "ack") -> None:
        super().__init__(daemon=True)
        self.master, self.stream, self.reply = master, stream, reply
        self.received: list[XbusMessage] = []

        self.stop = threading.Event()

    def run(self) -> None:
        parser = XbusParser()
        while not self.stop.is_set():
            if not select.select([self.master], [], [], 0.02)[0]:
                continue
            try:
                chunk = os.read(self.master, 1024)
            except OSError:
                return
            for msg in parser.feed(chunk):
                self.received.append(msg)
                if self.reply == "silent":
                    continue
                if self.reply == "error":
                    os.write(self.master, build_frame(Mid.ERROR, b"\x04"))
                    continue
                os.write(self.master, build_frame(ack_mid(msg.mid)))
                if msg.mid == Mid.GO_TO_MEASUREMENT:
                    _write_in_chunks(self.master, self.stream)
                    return

    def finish(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        assert not self.is_alive()


def test_samples_and_raw_bytes_come_through_a_pty(pty: tuple[int, str]) -> None:
    master, name = pty
    frames, acc = _stream()
    stream = b"".join(frames)
    chunks: list[SerialChunk] = []
    with XsensImuDriver(name, 115_200, raw_sink=chunks.append) as driver:
        writer = threading.Thread(target=_write_in_chunks, args=(master, stream))
        writer.start()
        samples = _collect(driver, N)
        writer.join()
    assert [s.packet_counter for s in samples] == list(range(N))
    np.testing.assert_array_equal([s.acc for s in samples], acc.astype(np.float32))
    assert all(s.t_ns > 0 for s in samples)
    assert b"".join(c.data for c in chunks) == stream
    assert all(c.port == name for c in chunks)
    assert driver.stats.bytes == len(stream)
    assert driver.stats.samples == N
    assert driver.stats.dropped == 0 and driver.stats.parse_errors == 0
    assert not driver.is_open


def test_gaps_and_corruption_reach_the_stats(pty: tuple[int, str]) -> None:
    master, name = pty
    frames, _ = _stream(20)
    bad = bytearray(frames[3])
    bad[12] ^= 0xFF
    stream = b"".join([*frames[:3], bytes(bad), *frames[4:10], *frames[12:]])
    with XsensImuDriver(name) as driver:
        os.write(master, stream)
        samples = _collect(driver, 17, timeout=1.0)
    assert len(samples) == 17
    assert driver.stats.dropped == 3  # frame 3 corrupt, 10 and 11 never sent
    assert driver.stats.parse_errors == 1


def test_configure_handshake(pty: tuple[int, str]) -> None:
    master, name = pty
    frames, _ = _stream()
    device = FakeMti(master, b"".join(frames))
    device.start()
    with XsensImuDriver(name, configure=True, rate_hz=400, ack_timeout=2.0) as driver:
        samples = _collect(driver, N)
    device.finish()
    assert [m.mid for m in device.received] == [
        Mid.GO_TO_CONFIG,
        Mid.SET_OUTPUT_CONFIGURATION,
        Mid.GO_TO_MEASUREMENT,
    ]
    assert device.received[1].data == output_configuration_data(default_output_configuration(400))
    assert [s.packet_counter for s in samples] == list(range(N))
    assert driver.stats.extra["other_messages"] == 3


@pytest.mark.parametrize(("reply", "match"), [("silent", "no ack 0x31"), ("error", "error code 4")])
def test_configure_fails_with_one_line(pty: tuple[int, str], reply: str, match: str) -> None:
    master, name = pty
    device = FakeMti(master, b"", reply=reply)
    device.start()
    # silent: the timeout is the test; an error reply must come before it on a busy machine
    driver = XsensImuDriver(name, configure=True, ack_timeout=0.3 if reply == "silent" else 10.0)
    with pytest.raises(DriverError, match=match) as info:
        driver.open()
    device.finish()
    assert device.received[0].mid == Mid.GO_TO_CONFIG
    assert "\n" not in str(info.value)
    assert not driver.is_open


def test_missing_port_is_a_driver_error(tmp_path) -> None:
    driver = XsensImuDriver(str(tmp_path / "ttyUSB9"))
    with pytest.raises(DriverError, match="cannot open serial port") as info:
        driver.open()
    assert info.value.__cause__ is not None
    assert "\n" not in str(info.value)


def test_unplugged_port_is_a_driver_error(pty: tuple[int, str]) -> None:
    master, name = pty
    frames, _ = _stream(5)
    with XsensImuDriver(name) as driver:
        os.write(master, b"".join(frames))
        assert len(_collect(driver, 5)) == 5
        os.close(master)  # the USB adapter goes away
        with pytest.raises(DriverError, match="failed") as info:
            driver.recv(timeout=1.0)
        assert info.value.__cause__ is not None


def test_from_config_uses_the_vehicle_config(pty: tuple[int, str]) -> None:
    _, name = pty
    config = load_vehicle_config()
    driver = XsensImuDriver.from_config(config)
    assert driver.port == config.imu.port and driver.baudrate == config.imu.baudrate
    assert driver.rate_hz == round(config.sensors.imu_rate_hz)
    assert driver.configure_on_open is config.imu.configure
    assert driver.decoder.port_frame.name == config.imu.frame
    override = XsensImuDriver.from_config(config, port=name, baudrate=57_600, configure=True)
    assert (override.port, override.baudrate, override.configure_on_open) == (name, 57_600, True)


def test_recv_on_closed_driver_raises(pty: tuple[int, str]) -> None:
    _, name = pty
    with pytest.raises(DriverError, match="closed"):
        XsensImuDriver(name).recv(timeout=0.1)
