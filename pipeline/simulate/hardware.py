"""Virtual hardware: the simulated vehicle's sensors as the bytes real hardware sends.

Motor cycles become CAN frames encoded with the vehicle's DBC through cantools; IMU samples
become Xsens MTData2 frames, cut into serial reads the way a UART driver delivers them.
Offline simulation feeds these straight into the same :class:`StreamLogger` the recorder
uses; ``record --sim`` and ``live --sim`` send them over a python-can virtual bus and a
pseudo-terminal instead (:class:`VirtualVehicle`), so every line of the driver code runs.
"""

from __future__ import annotations

import contextlib
import heapq
import os
import threading
import time
import tty
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.drivers.can_encode import encode_motor_frames
from tracksense.drivers.logger import StreamLogger
from tracksense.drivers.mtdata2 import encode_mtdata2_frames
from tracksense.drivers.samples import CanFrame, SerialChunk
from tracksense.errors import ProtocolError
from tracksense.pipeline.simulate.world import SimulatedRun

__all__ = [
    "SIM_INTERFACE",
    "HardwareStreams",
    "SimRig",
    "VirtualVehicle",
    "feed_logger",
    "hardware_streams",
]

# A UART driver hands bytes over in bursts; 5 ms is typical of a USB-serial adapter.
SERIAL_READ_PERIOD_NS = 5_000_000
PTY_FULL_WAIT_S = 0.005  # the player's pause while the pty buffer is full (a reader behind)
# Host receive latency of a CAN frame after its send time (adapter + driver), ns.
CAN_LATENCY_NS = (150_000, 60_000)  # mean, std


@dataclass
class HardwareStreams:
    """What the vehicle's buses carry, in arrival (host) time order per stream."""

    can_frames: list[CanFrame]
    serial_chunks: list[SerialChunk]

    def merged(self) -> Iterator[CanFrame | SerialChunk]:
        """Both streams interleaved by host receive time."""
        return heapq.merge(self.can_frames, self.serial_chunks, key=lambda item: item.t_ns)


def hardware_streams(
    config: VehicleConfig, run: SimulatedRun, *, seed: int, channel: str = "sim0", port: str = "sim"
) -> HardwareStreams:
    """Encode a simulated run into CAN frames and serial reads (deterministic for ``seed``)."""
    rng = np.random.default_rng([seed, 0xCA4])
    try:
        frames = encode_motor_frames(
            config,
            t_ns=run.motor_t_ns,
            current_left=run.current_left,
            current_right=run.current_right,
            sprocket_speed_left=run.sprocket_speed_left,
            sprocket_speed_right=run.sprocket_speed_right,
            encoder_left=run.encoder_left,
            encoder_right=run.encoder_right,
            voltage=run.voltage,
            fault=run.fault,
            channel=channel,
        )
    except ProtocolError as err:  # the motors' values are physical: the DBC cannot carry them
        raise ProtocolError(
            f"vehicle {config.name!r}: a simulated motor value does not fit its DBC "
            f"{config.can.dbc}: {err}"
        ) from err
    latency = np.abs(rng.normal(*CAN_LATENCY_NS, size=len(frames))).astype(np.int64)
    frames = [
        CanFrame(f.t_ns + int(d), f.arbitration_id, f.data, f.is_extended, f.channel)
        for f, d in zip(frames, latency, strict=True)
    ]
    frames.sort(key=lambda f: f.t_ns)

    packets = encode_mtdata2_frames(
        run.packet_counter, run.sample_time_fine, run.acc, run.gyro, run.quaternion
    )
    # Bytes of sample i are complete at its time; the host reads them at the next read tick.
    tick = (run.imu_t_ns // SERIAL_READ_PERIOD_NS + 1) * SERIAL_READ_PERIOD_NS
    tick = tick + rng.integers(0, 200_000, size=len(tick))
    chunks: list[SerialChunk] = []
    start = 0
    boundaries = np.flatnonzero(np.diff(tick // SERIAL_READ_PERIOD_NS)) + 1
    for stop in [*boundaries.tolist(), len(packets)]:
        if stop > start:
            chunks.append(SerialChunk(int(tick[stop - 1]), b"".join(packets[start:stop]), port))
        start = stop
    return HardwareStreams(frames, chunks)


def feed_logger(logger: StreamLogger, streams: HardwareStreams) -> None:
    """Deliver both streams to the logger in host-time order, as the recorder would."""
    for item in streams.merged():
        if isinstance(item, CanFrame):
            logger.on_can_frame(item)
        else:
            logger.on_serial_chunk(item)


class VirtualVehicle:
    """Plays hardware streams onto a python-can bus and a pty master in (scaled) real time.

    Parameters
    ----------
    streams : HardwareStreams
        What to send.
    bus : can.BusABC
        A python-can bus the recorder's CanDriver listens to (e.g. interface "virtual").
    pty_master : int
        File descriptor of the pty master; the recorder opens the slave path with pyserial.
    speed : float
        1.0 = real time; larger plays faster.
    hardware_timestamps : bool
        Stamp each CAN frame with its scheduled send time, as an adapter stamps frames in
        hardware (open the receiving bus with ``preserve_timestamps``), so that thread
        scheduling in a busy process cannot stretch a controller cycle's burst of frames.
    """

    def __init__(
        self,
        streams: HardwareStreams,
        bus: object,
        pty_master: int,
        *,
        speed: float = 1.0,
        hardware_timestamps: bool = False,
    ) -> None:
        self.streams = streams
        self.bus = bus
        self.pty_master = pty_master
        self.speed = speed
        self.hardware_timestamps = hardware_timestamps
        self.imu_enabled = threading.Event()
        self.imu_enabled.set()
        self.can_enabled = threading.Event()
        self.can_enabled.set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.done = threading.Event()
        # held while bytes go to the pty master, so that closing it never races a write
        self.pty_lock = threading.Lock()

    def start(self) -> VirtualVehicle:
        self._thread = threading.Thread(target=self._play, name="virtual-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _play(self) -> None:
        import can

        items = list(self.streams.merged())
        if not items:
            self.done.set()
            return
        t0 = items[0].t_ns
        wall0, epoch0 = time.monotonic(), time.time()
        for item in items:
            if self._stop.is_set():
                break
            offset = (item.t_ns - t0) / 1e9 / self.speed
            delay = wall0 + offset - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if isinstance(item, CanFrame):
                if self.can_enabled.is_set():
                    msg = can.Message(
                        timestamp=epoch0 + offset if self.hardware_timestamps else 0.0,
                        arbitration_id=item.arbitration_id,
                        data=item.data,
                        is_extended_id=item.is_extended,
                    )
                    self.bus.send(msg)  # type: ignore[attr-defined]
            elif self.imu_enabled.is_set() and not self._write_imu(item.data):
                break
        self.done.set()

    def _write_imu(self, data: bytes) -> bool:
        """Write ``data`` to the pty master (non-blocking): a full pty buffer (a reader
        behind) waits for room, but never past a stop or an unplug, which drop the rest.
        False when the pty is gone."""
        view = memoryview(data)
        while view:
            if self._stop.is_set() or not self.imu_enabled.is_set():
                return True
            with self.pty_lock:
                if self.pty_master < 0:
                    return True  # unplugged between the check and the lock
                try:
                    view = view[os.write(self.pty_master, view) :]
                    continue
                except BlockingIOError:
                    pass
                except OSError:
                    return False
            self._stop.wait(PTY_FULL_WAIT_S)
        return True


SIM_INTERFACE = "virtual"


class SimRig:
    """Hardware streams behind a python-can virtual bus (own channel) and a real pty.

    The drivers under test join ``channel`` and open ``port``. With a ``workdir``, ``port``
    is a symlink to the pty slave, so :meth:`unplug_imu` / :meth:`replug_imu` can take the
    port away and bring a new pty back at the same path.

    Parameters
    ----------
    streams : HardwareStreams
        What the simulated vehicle sends.
    speed : float
        Playback speed (1 = real time).
    hardware_timestamps : bool
        Frames carry their scheduled send time (see :class:`VirtualVehicle`).
    workdir : path, optional
        Folder of the port symlink; None opens the pty slave path directly.
    name : str
        Prefix of the virtual channel name.
    """

    def __init__(
        self,
        streams: HardwareStreams,
        *,
        speed: float = 1.0,
        hardware_timestamps: bool = False,
        workdir: str | Path | None = None,
        name: str = "sim",
    ) -> None:
        import can

        self.streams = streams
        self.channel = f"tracksense-{name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.bus: can.BusABC = can.Bus(
            interface=SIM_INTERFACE, channel=self.channel, preserve_timestamps=hardware_timestamps
        )
        self._link = None if workdir is None else str(Path(workdir) / f"imu-{uuid.uuid4().hex[:8]}")
        self._master, self._slave = self._new_pty()
        self.port = self._link or os.ttyname(self._slave)
        self.vehicle = VirtualVehicle(
            streams, self.bus, self._master, speed=speed, hardware_timestamps=hardware_timestamps
        )

    def _new_pty(self) -> tuple[int, int]:
        master, slave = os.openpty()
        os.set_blocking(master, False)  # a full buffer must not hang the player's stop
        # raw at once: no echo or CR/LF mangling before pyserial opens the slave
        tty.setraw(slave)
        if self._link is not None:
            tmp = f"{self._link}.tmp"
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self._link)
        return master, slave

    def start(self) -> None:
        self.vehicle.start()

    @property
    def done(self) -> bool:
        return self.vehicle.done.is_set()

    def unplug_imu(self) -> None:
        """Stop the IMU bytes and close the pty: the reader's port is gone (EIO)."""
        self.vehicle.imu_enabled.clear()
        self._close_pty()

    def replug_imu(self) -> None:
        """A new pty at the same path (needs ``workdir``); the IMU bytes flow again."""
        if self._link is None:
            raise RuntimeError("replug_imu needs a SimRig made with a workdir")
        self._master, self._slave = self._new_pty()
        with self.vehicle.pty_lock:
            self.vehicle.pty_master = self._master
        self.vehicle.imu_enabled.set()

    def _close_pty(self) -> None:
        with self.vehicle.pty_lock:  # no write in progress; none after (the fd is -1)
            for fd in (self._master, self._slave):
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = self.vehicle.pty_master = -1

    def close(self) -> None:
        self.vehicle.stop()
        self._close_pty()
        self.bus.shutdown()
        if self._link is not None:
            Path(self._link).unlink(missing_ok=True)
