"""Xsens MTi IMU on a serial port (pyserial): bytes in, :class:`ImuSample` out.

The protocol lives in :mod:`tracksense.drivers.xbus`; this module only owns the port: it
opens it, optionally configures the device (GoToConfig, SetOutputConfiguration,
GoToMeasurement, each acknowledged), reads whatever bytes are waiting and hands every read
to an optional ``raw_sink`` so a recorder can keep the raw stream next to the samples.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence

import serial

from tracksense.config import VehicleConfig
from tracksense.drivers.base import Driver
from tracksense.drivers.mtdata2 import FrameName, Xdi
from tracksense.drivers.samples import ImuSample, SerialChunk
from tracksense.drivers.xbus import (
    RATE_EVERY_SAMPLE,
    Mid,
    ack_mid,
    build_frame,
    output_configuration_data,
)
from tracksense.drivers.xbus_stream import ImuStreamDecoder
from tracksense.errors import DriverError

# Longest single wait of one read; recv() loops until its own timeout.
READ_POLL_S = 0.02

__all__ = ["DEFAULT_ACK_TIMEOUT_S", "XsensImuDriver", "default_output_configuration"]

DEFAULT_ACK_TIMEOUT_S = 1.0
DEFAULT_READ_TIMEOUT_S = 0.05


def default_output_configuration(rate_hz: int) -> list[tuple[int, int]]:
    """(XDI, rate) pairs for the pipeline: counter and clock with every sample, then
    Acceleration and RateOfTurn (float32, ENU) at ``rate_hz``."""
    return [
        (Xdi.PACKET_COUNTER, RATE_EVERY_SAMPLE),
        (Xdi.SAMPLE_TIME_FINE, RATE_EVERY_SAMPLE),
        (Xdi.ACCELERATION, rate_hz),
        (Xdi.RATE_OF_TURN, rate_hz),
    ]


class XsensImuDriver(Driver[ImuSample]):
    """An Xsens MTi streaming MTData2 over a serial port.

    Parameters
    ----------
    port : str
        Serial device, e.g. ``/dev/ttyUSB0``.
    baudrate : int
        Bits per second (an MTi-300 defaults to 115200; 921600 is usual at 400 Hz).
    frame : {"ENU", "NED", "NWU"}
        Local frame of data tagged 00
        (see :class:`~tracksense.drivers.xbus_stream.ImuStreamDecoder`).
    configure : bool
        Configure the device on :meth:`open` (see :meth:`configure`).
    rate_hz : int
        Output rate of Acceleration and RateOfTurn when configuring, Hz.
    raw_sink : callable, optional
        Called with a :class:`SerialChunk` (host ``time.time_ns()``) for every read.
    ack_timeout : float
        Seconds to wait for each acknowledgement while configuring.
    decode : bool
        Decode samples (default). False only hands each read to ``raw_sink`` and yields no
        samples: for a recorder that decodes the raw stream once, downstream. The
        configure handshake still decodes (it waits for acks).
    """

    stream = "imu"

    def __init__(
        self,
        port: str,
        baudrate: int = 921_600,
        *,
        frame: FrameName = "ENU",
        configure: bool = False,
        rate_hz: int = 400,
        raw_sink: Callable[[SerialChunk], None] | None = None,
        ack_timeout: float = DEFAULT_ACK_TIMEOUT_S,
        decode: bool = True,
    ) -> None:
        super().__init__()
        self.port = port
        self.baudrate = baudrate
        self.frame = frame
        self.configure_on_open = configure
        self.rate_hz = rate_hz
        self.raw_sink = raw_sink
        self.ack_timeout = ack_timeout
        self.decode = decode
        self._handshake = False
        self.decoder = ImuStreamDecoder(port_frame=frame)
        self._serial: serial.Serial | None = None
        self._backlog: list[ImuSample] = []

    @classmethod
    def from_config(
        cls,
        config: VehicleConfig,
        port: str | None = None,
        baudrate: int | None = None,
        configure: bool | None = None,
        raw_sink: Callable[[SerialChunk], None] | None = None,
    ) -> XsensImuDriver:
        """Build from ``config.imu`` and ``config.sensors.imu_rate_hz``; arguments override."""
        imu = config.imu
        return cls(
            port or imu.port,
            baudrate or imu.baudrate,
            frame=imu.frame,
            configure=imu.configure if configure is None else configure,
            rate_hz=round(config.sensors.imu_rate_hz),
            raw_sink=raw_sink,
        )

    # -- hooks ---------------------------------------------------------------------------
    def _open_internal(self) -> None:
        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=DEFAULT_READ_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as err:
            raise DriverError(f"{self.stream}: cannot open serial port {self.port}: {err}") from err
        if self.configure_on_open:
            try:
                self.configure()
            except DriverError:
                self._close_internal()
                raise

    def _close_internal(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            # the port may already be gone; closing is best effort
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _recv_internal(self, timeout: float | None) -> list[ImuSample]:
        if self._backlog:
            out, self._backlog = self._backlog, []
            return out
        return self._read(timeout)

    # -- helpers -------------------------------------------------------------------------
    def _read(self, timeout: float | None) -> list[ImuSample]:
        """One read: wait up to ``timeout`` s for a byte, then take all that are waiting."""
        ser = self._serial
        if ser is None:
            raise DriverError(f"{self.stream}: serial port {self.port} is not open")
        try:
            # A fixed poll period: pyserial re-applies termios on every timeout change, and
            # Driver.recv passes a slightly different remaining time on every call.
            poll = READ_POLL_S if timeout is None else min(READ_POLL_S, max(timeout, 0.0))
            if ser.timeout != poll:
                ser.timeout = poll
            data = ser.read(max(1, ser.in_waiting))
            if data and ser.in_waiting:
                data += ser.read(ser.in_waiting)
        except (serial.SerialException, OSError) as err:
            raise DriverError(f"{self.stream}: serial port {self.port} failed: {err}") from err
        if not data:
            return []
        t_ns = time.time_ns()
        if self.raw_sink is not None:
            self.raw_sink(SerialChunk(t_ns, data, self.port))
        if not (self.decode or self._handshake):
            self.stats.bytes += len(data)
            return []
        samples = self.decoder.feed(t_ns, data)
        self._update_stats(len(data), samples)
        return samples

    def _update_stats(self, n_bytes: int, samples: Sequence[ImuSample]) -> None:
        dec, par = self.decoder, self.decoder.parser
        st = self.stats
        st.bytes += n_bytes
        st.parse_errors = dec.parse_errors + par.checksum_errors + par.oversize
        st.dropped = dec.dropped
        st.unknown = dec.unknown_items
        if samples:
            st.last_sample_ns = samples[-1].t_ns
        st.extra.update(
            garbage_bytes=par.garbage_bytes,
            resyncs=par.resyncs,
            incomplete=dec.incomplete,
            counter_jumps=dec.counter_jumps,
            other_messages=sum(dec.other_messages.values()),
        )

    def write(self, frame: bytes) -> None:
        """Send one raw frame to the device."""
        ser = self._serial
        if ser is None:
            raise DriverError(f"{self.stream}: serial port {self.port} is not open")
        try:
            ser.write(frame)
            ser.flush()
        except (serial.SerialException, OSError) as err:
            raise DriverError(f"{self.stream}: write to {self.port} failed: {err}") from err

    def request(self, mid: int, data: bytes = b"", timeout: float | None = None) -> bytes:
        """Send message ``mid`` and wait for its acknowledgement (MID + 1); return its data.

        Samples that arrive meanwhile are kept and returned by the next reads.

        Raises
        ------
        DriverError
            No acknowledgement within ``timeout`` s, or the device answered with an Error.
        """
        timeout = self.ack_timeout if timeout is None else timeout
        want = ack_mid(mid)
        controls = self.decoder.controls
        controls.clear()
        self._handshake = True
        try:
            return self._await_ack(mid, want, data, timeout)
        finally:
            self._handshake = False

    def _await_ack(self, mid: int, want: int, data: bytes, timeout: float) -> bytes:
        controls = self.decoder.controls
        self.write(build_frame(mid, data))
        deadline = time.monotonic() + timeout
        while True:
            while controls:
                msg = controls.popleft()
                if msg.mid == want:
                    return msg.data
                if msg.mid == Mid.ERROR:
                    code = msg.data[0] if msg.data else -1
                    raise DriverError(
                        f"{self.stream}: device on {self.port} answered MID 0x{mid:02X} "
                        f"with error code {code}"
                    )
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DriverError(
                    f"{self.stream}: no ack 0x{want:02X} for MID 0x{mid:02X} from {self.port} "
                    f"within {timeout:g} s"
                )
            self._backlog.extend(self._read(min(remaining, DEFAULT_READ_TIMEOUT_S)))

    def configure(self) -> None:
        """GoToConfig, SetOutputConfiguration (counter, clock, acc + gyro at ``rate_hz``),
        GoToMeasurement; each step waits for its acknowledgement."""
        self.request(Mid.GO_TO_CONFIG)
        data = output_configuration_data(default_output_configuration(self.rate_hz))
        self.request(Mid.SET_OUTPUT_CONFIGURATION, data)
        self.request(Mid.GO_TO_MEASUREMENT)
