"""``tracksense record``: record the vehicle's CAN bus and IMU into MCAP, live.

On hardware the drivers come from the vehicle config (overridable on the command line).
With ``--sim TERRAIN`` the simulator plays a run onto a real python-can virtual bus and a
real pseudo-terminal (:func:`sim_hardware`), and the recorder reads them with the very same
CanDriver / XsensImuDriver code it uses on the vehicle.

Exit codes: 0 success, 1 runtime failure (one line), 2 bad usage.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tracksense.pipeline.argtypes import (
    check_output,
    class_label,
    output_file,
    playback_speed,
    positive_duration,
    positive_float,
    positive_int,
    seed,
    split_duration,
)
from tracksense.pipeline.simulate.terrain import TERRAIN_NAMES

if TYPE_CHECKING:
    from tracksense.config import VehicleConfig
    from tracksense.pipeline.simulate.hardware import SimRig

__all__ = [
    "add_record_parser",
    "check_splits",
    "earlier_splits",
    "existing_splits",
    "format_summary",
    "remove_stale_splits",
    "run_record",
    "sim_hardware",
]

EXIT_OK, EXIT_USAGE = 0, 2
SIM_DEFAULT_DURATION_S = 10.0
SIM_MARGIN_S = 1.0  # simulated beyond the recording so the player never ends first
SIM_DRAIN_S = 0.3  # after the player ends, time for the last bytes to reach the file
SOURCE_SIM = "recorder --sim"


def add_record_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "record",
        help="record CAN + IMU into an MCAP file (live, or --sim without hardware)",
        description="Record the motor controller's CAN bus and the Xsens IMU into MCAP. "
        "Ctrl-C (SIGINT) or SIGTERM finalises the file. With --split-size / --split-duration "
        "the output run.mcap becomes run_0000.mcap, run_0001.mcap, ...",
    )
    p.add_argument("--config", default=None, help="vehicle TOML (default: the seed-002 vehicle)")
    p.add_argument("-o", "--output", type=output_file, required=True, help="output .mcap")
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o file")
    p.add_argument(
        "--duration",
        type=positive_duration,
        help="seconds of data to record (default: until Ctrl-C; 10 with --sim); with "
        "--sim-speed N that is duration / N seconds of wall-clock time",
    )
    p.add_argument("--label", type=class_label, help="terrain label of this run")
    p.add_argument("--imu-port", help="serial port of the IMU (default: config imu.port)")
    p.add_argument("--imu-baud", type=positive_int, help="IMU baud rate (default: config)")
    p.add_argument("--imu-configure", action="store_true", help="configure the MTi outputs")
    p.add_argument("--can-interface", help="python-can interface (default: config can.interface)")
    p.add_argument("--can-channel", help="CAN channel (default: config can.channel)")
    p.add_argument("--split-size", type=positive_float, metavar="MB", help="split at this size")
    p.add_argument(
        "--split-duration",
        type=split_duration,
        metavar="S",
        help="split every S seconds of data (>= 1; with --sim-speed N, S / N wall-clock s)",
    )
    p.add_argument(
        "--status-interval",
        type=positive_float,
        default=1.0,
        metavar="S",
        help="seconds between live status lines on stderr (default: 1)",
    )
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--sim", choices=TERRAIN_NAMES, metavar="TERRAIN", help="no hardware: simulate")
    p.add_argument("--seed", type=seed, help="seed of the simulated run (--sim; default: 1)")
    p.add_argument(
        "--sim-speed",
        type=playback_speed,
        help="--sim playback speed: data seconds per wall-clock second (default: 1)",
    )
    p.set_defaults(func=run_record)


def sim_hardware(
    config: VehicleConfig,
    terrain: str,
    duration_s: float,
    *,
    seed: int,
    workdir: str | Path,
    speed: float = 1.0,
    exact: bool = False,
) -> SimRig:
    """A simulated single-terrain run behind a python-can virtual bus and a pty.

    The recorder's CanDriver joins ``rig.channel``; its XsensImuDriver opens ``rig.port``, a
    symlink to the pty slave, so that ``unplug_imu`` / ``replug_imu`` can take the port away
    and bring a new pty back at the same path. A margin is simulated beyond
    ``duration_s * speed`` of data; ``exact`` plays only that much (the player's end then
    ends the recording, exactly that long).
    """
    from tracksense.pipeline.simulate.dynamics import simulate_run
    from tracksense.pipeline.simulate.hardware import HardwareStreams, SimRig, hardware_streams

    # enough data for the recording at this speed, plus a margin
    run = simulate_run(config, terrain, duration_s * speed + SIM_MARGIN_S, seed=seed)
    streams = hardware_streams(config, run, seed=seed)
    if exact:  # what the bus and the port carry in the first duration_s * speed seconds
        t0 = min(items[0].t_ns for items in (streams.can_frames, streams.serial_chunks) if items)
        end = t0 + round(duration_s * speed * 1e9)
        streams = HardwareStreams(
            [f for f in streams.can_frames if f.t_ns < end],
            [c for c in streams.serial_chunks if c.t_ns < end],
        )
    # frames stamped at their scheduled time, as a CAN adapter stamps them in hardware: a
    # player thread starved on a busy machine cannot stretch a controller cycle's burst
    return SimRig(
        streams,
        speed=speed,
        workdir=workdir,
        hardware_timestamps=True,
    )


def _fmt_rate(x: float) -> str:
    return f"{x:.1f}"


def format_summary(summary: dict[str, Any]) -> str:
    """The end-of-run summary, a few lines."""
    r = summary["rates"]
    wall = summary.get("wall_s", summary["elapsed_s"])
    played = "" if abs(wall - summary["elapsed_s"]) < 0.05 else f" in {wall:.1f} s played"
    # the data's span, as inspect reports the file (elapsed time when no sample came)
    data_s = summary.get("data_s")
    seconds = summary["elapsed_s"] if data_s is None else data_s
    lines = [
        f"recorded {seconds:.1f} s{played} into {len(summary['files'])} file(s), "
        f"{summary['bytes'] / 1e6:.2f} MB: " + ", ".join(summary["files"]),
        f"  can frames {summary['can_frames']} ({_fmt_rate(r['can_frames'])}/s), "
        f"motor samples {summary['motor_samples']} ({_fmt_rate(r['motor_samples'])} Hz), "
        f"imu samples {summary['imu_samples']} ({_fmt_rate(r['imu_samples'])} Hz)",
        f"  queue drops {summary['drops']}, imu packets lost {summary['imu_dropped']}, "
        f"parse errors {summary['parse_errors']}, unknown CAN ids {summary['unknown_can_ids']}, "
        f"CAN decode errors {summary['can_decode_errors']}",
    ]
    for name, st in summary["streams"].items():
        if st["faults"] or st["reconnects"]:
            lines.append(
                f"  {name}: {st['faults']} fault(s), {st['reconnects']} reconnect(s); "
                f"last error: {st['error']}"
            )
    return "\n".join(lines)


def existing_splits(out: str | Path) -> list[Path]:
    """The split files of ``out`` already on disk, as ``split_path`` names them
    (``run_0001.mcap`` ...): any of them a split run may write, however long it lasts."""
    import glob
    import re

    from tracksense.drivers.recorder import split_path

    out = Path(out)
    suffix = split_path(out, 0).suffix
    name = re.compile(re.escape(out.stem) + r"_(\d{4,})" + re.escape(suffix))
    found = []
    for path in out.parent.glob(f"{glob.escape(out.stem)}_*{glob.escape(suffix)}"):
        match = name.fullmatch(path.name)
        if match and split_path(out, int(match[1])).name == path.name:
            found.append(path)
    return sorted(found)


def check_splits(
    out: str | Path, inputs: list[str | Path | None], *, overwrite: bool = False
) -> None:
    """Refuse (UsageError, before the work) a split run of ``-o out`` when any split file
    it may write exists (not only split 0), unless ``overwrite``; never over an input."""
    from tracksense.errors import UsageError

    found = existing_splits(out)
    for path in found:
        check_output(path, inputs, overwrite=True)
    if found and not overwrite:
        shown = ", ".join(p.name for p in found[:3]) + (" ..." if len(found) > 3 else "")
        raise UsageError(
            f"-o {out}: split files the run may write exist ({shown}); choose a new name, "
            "or --overwrite to replace them"
        )


def _usage(message: str) -> int:
    print(f"tracksense record: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def run_record(args: argparse.Namespace) -> int:
    from tracksense.drivers.recorder import split_path
    from tracksense.errors import UsageError
    from tracksense.pipeline.output_lock import lock_output

    if args.sim and (args.imu_port or args.can_interface or args.can_channel):
        return _usage("--sim brings its own bus and port; drop --imu-port/--can-*")
    if args.sim and args.imu_configure:
        return _usage("--imu-configure needs a real MTi (the simulator does not answer)")
    for given, option in ((args.sim_speed, "--sim-speed"), (args.seed, "--seed")):
        if given is not None and not args.sim:  # on the vehicle it would be ignored
            return _usage(f"{option} needs --sim: the vehicle's bus plays at its own pace")
    speed = 1.0 if args.sim_speed is None else args.sim_speed
    sim_seed = 1 if args.seed is None else args.seed
    out = Path(args.output)
    if not out.parent.is_dir():
        return _usage(f"-o {out}: folder {out.parent} does not exist")
    split = args.split_size is not None or args.split_duration is not None
    check_output(split_path(out, 0 if split else None), [args.config], overwrite=args.overwrite)
    # --overwrite replaces the earlier run's split set: the splits this run does not reach
    # are removed after it, so that no later file of another session stays beside it
    replaced = earlier_splits(out) if split and args.overwrite else []
    if split:
        check_splits(out, [args.config], overwrite=args.overwrite)
    try:  # one session at a time on a file: a live or record session on it refuses this one
        lock = lock_output(split_path(out, 0) if split else out)
    except UsageError as err:
        return _usage(str(err))
    try:
        return _record(args, out, replaced, speed, sim_seed)
    finally:
        if lock is not None:
            lock.release(remove=True)


def _record(
    args: argparse.Namespace, out: Path, replaced: list[Path], speed: float, sim_seed: int
) -> int:
    """The recording itself, once its arguments are checked and its output locked."""
    from tracksense.config import load_vehicle_config
    from tracksense.drivers.can_driver import CanDriver
    from tracksense.drivers.recorder import Recorder, format_status
    from tracksense.drivers.serial_imu import XsensImuDriver

    config = load_vehicle_config(args.config)
    if args.sim:  # the simulated run is computed up front
        from tracksense.pipeline.simulate.run import check_simulation_budget

        seconds = args.duration or SIM_DEFAULT_DURATION_S
        check_simulation_budget(config, seconds, runs=1, workers=1, out=out.parent)
    split_size = None if args.split_size is None else int(args.split_size * 1e6)

    def on_status(status: dict[str, Any]) -> None:
        print(format_status(status), file=sys.stderr, flush=True)

    def on_event(text: str) -> None:
        print(f"tracksense record: {text}", file=sys.stderr, flush=True)

    sim: SimRig | None = None
    metadata: dict[str, str] = {}
    label = args.label
    if args.sim:
        from tracksense.pipeline.simulate.hardware import SIM_INTERFACE

        duration = args.duration or SIM_DEFAULT_DURATION_S
        # --duration seconds of data, exactly: the end of the simulated run stops the
        # recording (a wall-clock limit cut it where a busy player happened to be)
        sim = sim_hardware(  # its duration is wall-clock seconds of playing
            config,
            args.sim,
            duration / speed,
            seed=sim_seed,
            workdir=out.parent,
            speed=speed,
            exact=True,
        )
        can_driver = CanDriver(SIM_INTERFACE, sim.channel)
        imu_driver = XsensImuDriver(sim.port, frame=config.imu.frame)
        metadata = {"source": SOURCE_SIM, "seed": str(sim_seed), "terrain_schedule": args.sim}
        label = label or args.sim
    else:
        duration = args.duration
        can_driver = CanDriver.from_config(config, args.can_interface, args.can_channel)
        imu_driver = XsensImuDriver.from_config(
            config, args.imu_port, args.imu_baud, configure=True if args.imu_configure else None
        )
    recorder = Recorder(
        config,
        out,
        label=label,
        # on the vehicle --duration is a wall-clock limit (data and wall time go together);
        # with --sim the run's end stops it (stop_when below)
        duration_s=None if duration is None or sim is not None else duration,
        split_size_bytes=split_size,
        split_duration_s=args.split_duration,
        can_driver=can_driver,
        imu_driver=imu_driver,
        status_interval_s=args.status_interval,
        on_status=None if args.quiet else on_status,
        on_event=on_event,
        metadata=metadata,
        speed=speed,  # stamps on the data's clock
    )
    try:
        if sim is None:
            summary = recorder.run()
        else:
            done_at: list[float] = []
            # everything the simulated vehicle sends: once logged, the run is over (a
            # fixed drain would leave the streams silent and say so)
            frames = len(sim.streams.can_frames)
            nbytes = sum(len(c.data) for c in sim.streams.serial_chunks)

            def stop_when() -> bool:
                if sim.done and not done_at:
                    done_at.append(time.monotonic())
                if not done_at:
                    return False
                got = None if recorder.logger is None else recorder.logger.stats
                if got is not None and got.can_frames >= frames and got.serial_bytes >= nbytes:
                    return True
                return time.monotonic() - done_at[0] > SIM_DRAIN_S

            summary = recorder.run(stop_when=stop_when, on_started=sim.start)
    finally:
        if sim is not None:
            sim.close()
    stale = remove_stale_splits(replaced, summary["files"])
    if stale:
        shown = ", ".join(p.name for p in stale[:3]) + (" ..." if len(stale) > 3 else "")
        on_event(f"removed {len(stale)} split file(s) of the earlier run beyond this one's "
                 f"({shown})")  # fmt: skip
    print(format_summary(summary))
    return EXIT_OK


def earlier_splits(out: str | Path) -> list[Path]:
    """The split files on disk that are one earlier ``record`` run's splits of ``out``: named
    as ``split_path`` names them, finished, and carrying that run's id and their own index
    in their metadata (the run of the lowest-numbered such file). A file that only looks
    like a split (``rs_2025.mcap``, another run's, unfinished) is not among them."""
    from tracksense.pipeline.runs import recording_meta, split_of

    found = []
    for path in existing_splits(out):
        split = split_of(recording_meta(path))
        index = int(path.stem.rsplit("_", 1)[1])
        if split is not None and split[1] == index:
            found.append((split[0], path))
    return [path for run_id, path in found if run_id == found[0][0]] if found else []


def remove_stale_splits(replaced: list[Path], written: list[str]) -> list[Path]:
    """Delete the split files of an earlier run (``replaced``, from :func:`earlier_splits`
    before this run) that this run did not write again; the deleted paths."""
    kept = {Path(w).resolve() for w in written}
    stale = [p for p in replaced if p.resolve() not in kept and p.is_file()]
    for path in stale:
        path.unlink()
    return stale
