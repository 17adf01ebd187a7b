"""The CAN bus driver: raw frames from any adapter python-can opens, with int-ns timestamps.

Decoding the frames into motor samples is :mod:`tracksense.drivers.can_bus` (cantools, the
vehicle's DBC); this module only talks to the hardware.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Literal, Self

import can

from tracksense.config import VehicleConfig
from tracksense.drivers.base import Driver
from tracksense.drivers.samples import CanFrame
from tracksense.errors import DriverError

__all__ = ["CAN_ERR_BUSOFF", "CanDriver"]

# socketcan error-frame class bit for bus-off (linux/can/error.h CAN_ERR_BUSOFF).
CAN_ERR_BUSOFF = 0x40


class CanDriver(Driver[CanFrame]):
    """Raw CAN frames from any bus python-can opens (socketcan, pcan, kvaser, vector, slcan,
    virtual, ...), as :class:`CanFrame` with int-ns timestamps.

    Parameters
    ----------
    interface, channel
        python-can interface name and channel (e.g. ``"socketcan"``, ``"can0"``).
    bitrate
        Bit/s; None leaves it to the interface (and to an already configured socketcan link).
    timestamps
        ``"interface"``: ``t_ns = int(msg.timestamp * 1e9)``, python-can's float-seconds
        timestamp (epoch time for socketcan and virtual; a float64 of epoch seconds resolves
        ~0.25 us). ``"host"``: ``time.time_ns()`` when the frame is taken off the bus, for
        adapters whose clock is not the host's.
    batch
        Most frames one ``_recv_internal`` call drains without waiting.
    bus_kwargs
        Passed to ``can.Bus`` unchanged (e.g. ``receive_own_messages``, ``fd``).

    Notes
    -----
    ``stats.extra`` counts ``error_frames``, ``remote_frames`` and ``sent``. A bus-off error
    frame, a bus state of ERROR, or a failed read/write raises :class:`DriverError`.
    """

    stream = "can"

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int | None = None,
        *,
        timestamps: Literal["interface", "host"] = "interface",
        batch: int = 256,
        **bus_kwargs: Any,
    ) -> None:
        super().__init__()
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.timestamps = timestamps
        self.batch = batch
        self.bus_kwargs = bus_kwargs
        self._bus: can.BusABC | None = None
        for key in ("error_frames", "remote_frames", "sent"):
            self.stats.extra[key] = 0

    @classmethod
    def from_config(
        cls,
        config: VehicleConfig,
        interface: str | None = None,
        channel: str | None = None,
        bitrate: int | None = None,
    ) -> Self:
        """A driver for ``config.can``; the arguments override the config's values."""
        return cls(
            interface or config.can.interface,
            channel or config.can.channel,
            bitrate or config.can.bitrate,
        )

    @property
    def name(self) -> str:
        return f"{self.interface}:{self.channel}"

    def _fail(self, what: str, err: BaseException) -> DriverError:
        text = " ".join(str(err).split()) or type(err).__name__
        return DriverError(f"can: {what} {self.name}: {text}")

    def _open_internal(self) -> None:
        kwargs = dict(self.bus_kwargs, interface=self.interface, channel=self.channel)
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        try:
            try:
                self._bus = can.Bus(**kwargs)
            except TypeError:
                if "bitrate" not in kwargs:
                    raise
                del kwargs["bitrate"]  # an interface without a bitrate setting
                self._bus = can.Bus(**kwargs)
        except (can.CanError, OSError, ValueError, TypeError, ImportError) as err:
            raise self._fail("cannot open", err) from err

    def _close_internal(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            # closing a bus whose adapter is gone must not fail
            with contextlib.suppress(can.CanError, OSError):
                bus.shutdown()

    def _recv_internal(self, timeout: float | None) -> list[CanFrame]:
        bus = self._bus
        if bus is None:
            raise DriverError(f"can: {self.name} is not open")
        frames: list[CanFrame] = []
        try:
            msg = bus.recv(timeout)
            while msg is not None:
                self._take(msg, frames)
                if len(frames) >= self.batch:
                    break
                msg = bus.recv(0.0)
        except (can.CanError, OSError) as err:
            raise self._fail("read failed on", err) from err
        return frames

    def _take(self, msg: can.Message, frames: list[CanFrame]) -> None:
        extra = self.stats.extra
        if msg.is_error_frame:
            extra["error_frames"] += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF or self._bus_state_error():
                raise DriverError(f"can: bus off on {self.name}")
            return
        if msg.is_remote_frame:
            extra["remote_frames"] += 1
            return
        t_ns = time.time_ns() if self.timestamps == "host" else int(msg.timestamp * 1e9)
        data = bytes(msg.data)
        frames.append(
            CanFrame(t_ns, msg.arbitration_id, data, msg.is_extended_id, str(msg.channel or ""))
        )
        self.stats.bytes += len(data)
        self.stats.last_sample_ns = t_ns

    def _bus_state_error(self) -> bool:
        try:
            return self._bus is not None and self._bus.state == can.BusState.ERROR
        except (NotImplementedError, can.CanError, OSError):
            return False

    def send(self, frame: CanFrame, timeout: float | None = 0.1) -> None:
        """Send one frame (e.g. the TerrainStatus); DriverError when the bus refuses it."""
        if self._bus is None:
            raise DriverError(f"can: send() on closed {self.name}; call open() first")
        msg = can.Message(
            arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=frame.is_extended
        )
        try:
            self._bus.send(msg, timeout=timeout)
        except (can.CanError, OSError) as err:
            raise self._fail("send failed on", err) from err
        self.stats.extra["sent"] += 1
