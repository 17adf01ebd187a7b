"""``live --sim``: a simulated vehicle behind a real python-can virtual bus and a real pty.

The run's physics is computed in a child Python process (:func:`_simulated_streams`), the
bus traffic played back here by :class:`~tracksense.pipeline.simulate.hardware.SimRig`.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from tracksense.config import VehicleConfig
from tracksense.errors import TracksenseError

if TYPE_CHECKING:
    from tracksense.drivers.engine import DataClock
    from tracksense.pipeline.live_runner import LiveRunner
    from tracksense.pipeline.simulate.hardware import HardwareStreams

__all__ = ["SIM_DRAIN_S", "LiveSim"]

SIM_DRAIN_S = 0.5  # after the simulated run ends, time for the last bytes to arrive


def _simulated_streams(
    config: VehicleConfig, schedule: list[tuple[str, float]], seed: int
) -> HardwareStreams:
    """The bus traffic of a simulated run, computed in a child Python process.

    A plain subprocess, not multiprocessing: spawn would re-import the caller's ``__main__``
    and fork would copy the locks of threads the caller may already run.
    """
    import pickle
    import subprocess

    args = pickle.dumps((config, schedule, seed))
    code = "from tracksense.pipeline.simulate.live_sim import _simulated_streams_child as f; f()"
    done = subprocess.run([sys.executable, "-c", code], input=args, capture_output=True)
    if done.returncode != 0:
        last = (done.stderr.decode(errors="replace").strip().splitlines() or ["no output"])[-1]
        raise TracksenseError(f"simulated vehicle failed: {last}")
    streams: HardwareStreams = pickle.loads(done.stdout)  # our own child's output
    return streams


def _simulated_streams_child() -> None:
    """Child side of :func:`_simulated_streams`: pickled arguments in, streams out."""
    import pickle

    from tracksense.pipeline.simulate.dynamics import simulate_run
    from tracksense.pipeline.simulate.hardware import hardware_streams

    config, schedule, seed = pickle.loads(sys.stdin.buffer.read())
    try:
        run = simulate_run(config, schedule, sum(s for _, s in schedule), seed=seed)
        streams = hardware_streams(config, run, seed=seed)
    except TracksenseError as err:  # the parent quotes the last line: the message alone
        print(err, file=sys.stderr)
        sys.exit(1)
    sys.stdout.buffer.write(pickle.dumps(streams))


class LiveSim:
    """A simulated run through a terrain schedule, behind a python-can virtual bus on its
    own channel and a real pseudo-terminal.

    The vehicle's physics is computed in a child process, as a real vehicle's is outside
    the computer: its work arrays and the simulator's imports (scipy's filters) are not the
    live loop's memory. Only the bus traffic comes back, and the player that sends it (the
    frames, the player thread) stays in this process: a python-can virtual bus cannot cross
    processes.

    Parameters
    ----------
    config : VehicleConfig
    schedule : sequence of (terrain, seconds)
    speed : float
        Playback speed (1 = real time).
    seed : int
        Seed of the simulated run.

    Attributes
    ----------
    channel : str
        The virtual CAN channel (join it with ``can.Bus(interface="virtual", channel=...)``).
    port : str
        The pty slave path the IMU driver opens.
    vehicle : VirtualVehicle
        The player (``imu_enabled`` / ``can_enabled`` switch a stream off and on).
    """

    def __init__(
        self,
        config: VehicleConfig,
        schedule: Sequence[tuple[str, float]],
        *,
        speed: float = 1.0,
        seed: int = 1,
    ) -> None:
        from tracksense.pipeline.simulate.hardware import SimRig

        self.config = config
        self.schedule = [(str(n), float(s)) for n, s in schedule]
        self.rig = SimRig(
            _simulated_streams(config, self.schedule, seed),
            speed=speed,
            hardware_timestamps=True,
            name="live",
        )
        self.streams, self.channel, self.port = self.rig.streams, self.rig.channel, self.rig.port
        self.vehicle = self.rig.vehicle

    def drivers(self) -> tuple[Any, Any]:
        """(CanDriver, XsensImuDriver) on this bus and pty."""
        from tracksense.drivers.can_driver import CanDriver
        from tracksense.drivers.serial_imu import XsensImuDriver
        from tracksense.pipeline.simulate.hardware import SIM_INTERFACE

        return CanDriver(SIM_INTERFACE, self.channel), XsensImuDriver(
            self.port, frame=self.config.imu.frame
        )

    @property
    def span_ns(self) -> int:
        """From the first to the last item the bus and the port carry [ns of data]."""
        items = [*self.streams.can_frames[:1], *self.streams.can_frames[-1:]]
        items += [*self.streams.serial_chunks[:1], *self.streams.serial_chunks[-1:]]
        if not items:
            return 0
        return max(i.t_ns for i in items) - min(i.t_ns for i in items)

    def start(self, clock: DataClock | None = None) -> None:
        """Play the run. With the live loop's ``clock``, that clock stops where the run's
        data ends (set before the first item goes out: the player starts at or after
        now), so that the end of the schedule, however fast it plays and however long
        the last bytes take, is not a silence the stale check reports."""
        if clock is not None:
            clock.end_ns = clock.scale(time.time_ns()) + self.span_ns
        self.rig.start()

    @property
    def done(self) -> bool:
        return self.rig.done

    def wait(
        self,
        runner: LiveRunner,
        *,
        timeout_s: float | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        """Until the run has played (plus the drain time), the runner failed, or timeout."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.done and not runner.failed and not (stop is not None and stop.is_set()):
            if deadline is not None and time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(SIM_DRAIN_S)

    def close(self) -> None:
        self.rig.close()
