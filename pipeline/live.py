"""``tracksense live`` and ``replay``: terrain classification on the vehicle, as data arrives.

``live`` reads the CAN bus and the IMU (or, with ``--sim SCHEDULE``, a simulated vehicle
played onto a real python-can virtual bus and a real pty), runs
:class:`~tracksense.pipeline.live_runner.LiveRunner` and prints one JSON line per decision:
``t`` [s], ``t_ns``, ``label`` (``"unknown"`` when degraded), ``probabilities`` (filtered),
``valid``, ``reason`` (``ok``, ``stale_imu``, ``stale_motors``, ``invalid_window``), the
``window`` and the classifier's own ``raw_label`` / ``raw_probabilities``. It also sends the
TerrainStatus CAN frame and, with ``-o``, records raw, decoded and classifier output to MCAP.

``replay`` runs the same loop on a recording (:mod:`tracksense.pipeline.replay`): its
per-window features and decisions before the temporal filter equal offline ``extract`` +
``predict`` on the same file.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tracksense.config import VehicleConfig
from tracksense.errors import TracksenseError, UsageError
from tracksense.inputs import plain_float
from tracksense.pipeline.argtypes import (
    MAX_DURATION_S,
    output_file,
    persistence,
    playback_speed,
    positive_duration,
    positive_float,
    positive_int,
    seed,
    window_length,
)
from tracksense.pipeline.decision import Decision
from tracksense.pipeline.live_core import (
    DEFAULT_STALE_PERIODS,
    REASON_OUT_OF_DISTRIBUTION,
    LiveClassifier,
)
from tracksense.pipeline.output_lock import OutputLock, output_busy, partial_path
from tracksense.pipeline.simulate.live_sim import SIM_DRAIN_S, LiveSim

__all__ = [
    "LiveSim",
    "add_live_parsers",
    "cut_schedule",
    "load_model_file",
    "parse_schedule",
    "partial_path",
    "run_live",
    "run_replay",
]


def parse_schedule(text: str) -> list[tuple[str, float]]:
    """``"asphalt:60,gravel:60"`` -> ``[("asphalt", 60.0), ("gravel", 60.0)]``."""
    out: list[tuple[str, float]] = []
    for part in text.split(","):
        name, sep, secs = part.strip().partition(":")
        try:
            seconds = plain_float(secs)  # ASCII notation, as every number option
        except ValueError:
            seconds = math.nan
        if not name or not sep or not 0 < seconds <= MAX_DURATION_S:
            raise UsageError(
                f"--sim {text!r}: expected TERRAIN:SECONDS[,TERRAIN:SECONDS...] "
                f"(0 < SECONDS <= {MAX_DURATION_S:g})"
            )
        out.append((name, seconds))
    return out


def cut_schedule(
    schedule: Sequence[tuple[str, float]], seconds: float | None
) -> list[tuple[str, float]]:
    """The schedule's first ``seconds`` of data (``--duration`` with ``--sim``): the
    simulated run ends there, and its end stops the session on the data clock, at any
    ``--speed`` (a wall-clock deadline loses what is still in flight)."""
    if seconds is None:
        return list(schedule)
    out: list[tuple[str, float]] = []
    t = 0.0
    for name, length in schedule:
        if t >= seconds:
            break
        out.append((name, min(length, seconds - t)))
        t += length
    return out


def load_model_file(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """The compiled runtime model (no scikit-learn in the process), else the estimator;
    and the LiveClassifier options the file carries: ``trained_windowing`` (the window
    length / hop it was trained with), ``trained_settings`` (its training table's
    extraction settings: the statistics bands) and ``gate`` (its out-of-distribution gate)."""
    from tracksense.classifiers.persistence import ModelFile

    model_file = ModelFile.open(path)  # read and validated once
    # answers checked: an edited manifest stops here, not mid-run
    return model_file.live_model(), {
        **model_file.live_options(),
        "trained_settings": model_file.settings,
    }


# -- command line ----------------------------------------------------------------------


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="model file (.tsm, from 'tracksense train')")
    p.add_argument("--config", help="vehicle TOML (default: seed-002 / the recording's own)")
    p.add_argument("--window", type=window_length, help="window length [s] (default: config)")
    p.add_argument("--hop", type=window_length, help="window hop [s] (default: config)")
    p.add_argument(
        "--temporal",
        choices=("auto", "hmm", "physics"),
        default="auto",
        help="temporal filter (auto: physics recursion for the physics model)",
    )
    p.add_argument(
        "--p-stay",
        type=persistence,
        default=None,
        help="HMM: probability that the terrain stays the same over one hop "
        "(default: exp(-hop / classification.terrain_dwell_s) of the vehicle config)",
    )


def _foxglove_option(p: argparse.ArgumentParser) -> None:
    from tracksense.pipeline.foxglove_view import foxglove_address

    p.add_argument(
        "--foxglove",
        type=foxglove_address,
        metavar="[HOST:]PORT",
        help="serve decisions, features and decoded streams to Foxglove over its WebSocket "
        "protocol (host 127.0.0.1 unless named; open docs/foxglove-live-layout.json)",
    )


def add_live_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "live",
        help="classify the terrain live on the vehicle (or --sim without hardware)",
        description="Read CAN + IMU, classify every window, print JSON lines, send the "
        "TerrainStatus CAN frame and (with -o) record everything into MCAP.",
    )
    _common(p)
    p.add_argument(
        "-o", "--output", type=output_file, help="record raw, decoded and classifier output"
    )
    p.add_argument(
        "--duration",
        type=positive_duration,
        help="seconds of data to run (default: Ctrl-C, or the --sim schedule's end); with "
        "--speed N that is duration / N seconds of wall-clock time",
    )
    p.add_argument("--sim", metavar="SCHEDULE", help="no hardware: e.g. asphalt:60,gravel:60")
    p.add_argument(
        "--speed",
        type=playback_speed,
        help="--sim playback speed: data seconds per wall-clock second (default: 1)",
    )
    p.add_argument("--seed", type=seed, help="--sim random seed (default: 1)")
    p.add_argument(
        "--stale-periods",
        type=positive_float,
        default=DEFAULT_STALE_PERIODS,
        help="a stream is stale after this many sample periods without data",
    )
    p.add_argument("--can-interface", help="python-can interface (default: config)")
    p.add_argument("--can-channel", help="CAN channel (default: config)")
    p.add_argument("--imu-port", help="IMU serial port (default: config)")
    p.add_argument("--imu-baud", type=positive_int, help="IMU baud rate (default: config)")
    p.add_argument("--no-status-frame", action="store_true", help="do not send TerrainStatus")
    _foxglove_option(p)
    p.set_defaults(func=run_live)

    p = sub.add_parser(
        "replay",
        help="run the live pipeline on a recording (same JSON lines as 'live')",
        description="Replay a recording through the live pipeline: raw frames through the "
        "decoders again when the file has them, else the decoded streams.",
    )
    p.add_argument(
        "file", nargs="+", help="recording (.mcap), or the splits of one run (any order)"
    )
    _common(p)
    p.add_argument("--realtime", action="store_true", help="pace the data at its own rate")
    p.add_argument(
        "--speed",
        type=playback_speed,
        default=1.0,
        help="--realtime playback speed (data seconds per wall second)",
    )
    p.add_argument(
        "--source",
        choices=("auto", "raw", "decoded"),
        default="auto",
        help="raw: decode the raw CAN/serial streams again; decoded: the recorded decoded "
        "streams; auto: raw when the file has them (default)",
    )
    _foxglove_option(p)
    p.set_defaults(func=run_replay)


def _start_view(address: tuple[str, int], model: Any, config: VehicleConfig) -> Any:
    """A started FoxgloveView for this model and vehicle; its address line on stderr."""
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.foxglove_view import FoxgloveView, serve_line

    view = FoxgloveView(
        *address,
        classes=[str(c) for c in model.classes_],
        feature_names=FEATURE_COLUMNS,
        welch_segment_s=config.features.welch_segment_s,
    ).start()
    print(serve_line(view), file=sys.stderr)
    return view


def _stop_view(view: Any) -> None:
    if view is not None:
        summary = view.stop()
        print(f"foxglove: {sum(summary['published'].values())} messages published, "
              f"{summary['drops']} dropped", file=sys.stderr)  # fmt: skip


class _Console:
    """The JSON lines on stdout. A reader that went away (a closed pipe, the terminal of
    an ssh session that dropped: EIO) stops the printing, not the session: the recording
    and the CAN status frames go on."""

    def __init__(self) -> None:
        self.lost = False

    def __call__(self, d: Decision) -> None:
        if self.lost:
            return
        try:
            print(d.to_json(), flush=True)
        except OSError:  # BrokenPipeError, EIO
            self.lost = True


def _say(line: str) -> None:
    """A summary line on stderr, which may be gone as stdout may."""
    with contextlib.suppress(OSError):
        print(line, file=sys.stderr)


def run_replay(args: argparse.Namespace) -> int:
    from tracksense.config import load_vehicle_config

    if args.foxglove and not args.realtime:
        raise UsageError("--foxglove needs --realtime: no browser keeps up with a replay "
                              "at full speed")  # fmt: skip
    if args.speed != 1.0 and not args.realtime:
        raise UsageError("--speed needs --realtime: without it the replay runs as fast "
                              "as it reads")  # fmt: skip
    from tracksense.pipeline.replay import replay_paths, replay_recording

    paths = replay_paths(args.file)  # one run, in split order: checked before the model loads
    config = load_vehicle_config(args.config) if args.config else None
    model, extras = load_model_file(args.model)
    check_temporal(args.temporal, model, args.model)
    view = None
    said: list[Decision] = []  # what was printed, for the summary of an interrupted replay
    console = _Console()
    hooks: dict[str, Any] = {"on_decision": lambda d: (console(d), said.append(d))}
    if args.foxglove:
        from tracksense.drivers.recording.reader import (
            embedded_vehicle,
            open_stream,
            vehicle_toml_of,
        )

        info = open_stream(paths[0], on_warning=lambda _line: None).info
        embedded = embedded_vehicle(paths[0], vehicle_toml_of(info.metadata))
        view = _start_view(args.foxglove, model, config or embedded or load_vehicle_config())
        hooks = {
            "on_decision": lambda d: (console(d), said.append(d), view.on_decision(d)),
            "on_row": view.on_row,
            "on_block": view.on_block,
        }
    try:
        decisions = replay_recording(
            paths,
            model,
            config=config,
            window_s=args.window,
            hop_s=args.hop,
            temporal=args.temporal,
            p_stay=args.p_stay,
            realtime=args.realtime,
            speed=args.speed,
            source=args.source,
            **hooks,
            **extras,
        )
    except KeyboardInterrupt:  # Ctrl-C: what was decided so far, as live says it
        _replay_summary(said, paths, "interrupted after ")
        return 130
    finally:
        _stop_view(view)
    _replay_summary(decisions, paths)
    from tracksense.pipeline.invalid_windows import no_valid_note

    windows = [d for d in decisions if not d.reason.startswith("stale")]  # not stream reports
    # a gated window is a valid one the model does not know: not "0 valid, no reason"
    valid = [d.valid or d.reason == REASON_OUT_OF_DISTRIBUTION for d in windows]
    note = no_valid_note(valid, [d.detail for d in windows])
    if note:  # why no window was valid, once (a missing stream is an error)
        _say(f"replay: {'error' if note[1] else 'warning'}: {note[0]}")
    return 1 if note and note[1] else 0


def _replay_summary(
    decisions: Sequence[Decision], paths: Sequence[str | Path], how: str = ""
) -> None:
    gated = sum(d.reason == REASON_OUT_OF_DISTRIBUTION for d in decisions)
    valid = sum(d.valid for d in decisions) + gated
    files = " + ".join(str(p) for p in paths)
    counts = f"{valid} valid" + (f", {gated} of them out_of_distribution" if gated else "")
    _say(f"replay: {how}{len(decisions)} decisions ({counts}) from {files}")


def check_temporal(kind: str, model: Any, path: str | Path) -> None:
    """``--temporal physics`` asks for the physics bank's own recursion: refused in one
    line, before any work, for a model that has none."""
    from tracksense.classifiers.temporal import physics_model_of

    if kind == "physics" and physics_model_of(model) is None:
        inner = getattr(model, "inner", None) or getattr(model, "estimator_", None) or model
        raise TracksenseError(  # the classifier behind a calibration, as --classifier names it
            f"--temporal physics needs a physics model; {path} is a {_kind_name(inner)} "
            "model (use --temporal hmm, or auto)"
        )


def _kind_name(model: Any) -> str:
    """The classifier's name as the user gives it (gbm, bayesnet, physics)."""
    kind = getattr(model, "kind", None)  # a runtime model's
    if isinstance(kind, str) and kind:
        return kind
    from tracksense.classifiers.persistence import kind_of

    try:
        return kind_of(model)
    except TracksenseError:
        return type(model).__name__


def output_target(output: str | Path) -> tuple[Path, Path | None]:
    """``-o``'s file with links resolved (a link keeps pointing at the recording), and the
    :func:`partial_path` to write until the session starts; None for a file that is no
    regular one (``/dev/null``, a FIFO), written in place as it always was."""
    target = Path(os.path.realpath(output))
    if target.exists() and not target.is_file():
        return target, None
    return target, partial_path(target)


def _take_name(partial: Path, target: Path, runner: Any) -> None:
    """The started session's file renamed to ``target``; a rename that fails (a folder put
    there meanwhile, another session's file) stops the session, its file removed, in one
    line."""
    try:
        if output_busy(target):  # another session's recording, being written: not replaced
            raise BlockingIOError(0, "another live or record session is writing it")
        os.replace(partial, target)
    except OSError as err:
        runner.stop()
        partial.unlink(missing_ok=True)
        raise TracksenseError(
            f"{target}: cannot write the recording there: {err.strerror}"
        ) from err


def _discard(writer: Any, partial: Path | None) -> None:
    """A session that did not start: its file closed and removed."""
    if writer is not None:
        writer.close()
    if partial is not None:
        partial.unlink(missing_ok=True)


def _sim_schedule(
    args: argparse.Namespace, config: VehicleConfig
) -> list[tuple[str, float]] | None:
    """The ``--sim`` schedule, checked before anything opens (its terrains known, the
    simulation within budget), or None on the vehicle."""
    if not args.sim:
        return None
    if args.imu_port or args.can_interface or args.can_channel:
        raise TracksenseError("--sim brings its own bus and port; drop --imu-port/--can-*")
    from tracksense.errors import ConfigError
    from tracksense.pipeline.simulate.run import check_simulation_budget
    from tracksense.pipeline.simulate.terrain import get_terrain

    schedule = cut_schedule(parse_schedule(args.sim), args.duration)
    for name, _ in schedule:
        try:
            get_terrain(name)
        except ConfigError as err:  # a typo on the command line: bad usage (exit 2)
            raise UsageError(f"--sim {args.sim!r}: {err}") from err
    # the simulated vehicle computes the whole schedule up front
    seconds = sum(s for _, s in schedule)
    check_simulation_budget(config, seconds, runs=1, workers=1, out=args.output or ".")
    return schedule


def _check_sim_options(args: argparse.Namespace) -> None:
    """``--speed`` / ``--seed`` are the simulator's: refused without ``--sim`` (on the
    vehicle they would be ignored), before anything opens."""
    for given, option in ((args.speed, "--speed"), (args.seed, "--seed")):
        if given is not None and not args.sim:
            raise UsageError(f"{option} needs --sim: the vehicle's bus plays at its own pace")


def _label_schedule(target: Path, schedule: Sequence[tuple[str, float]]) -> None:
    """The finished recording of a ``--sim`` session labelled with its schedule, the run's
    ground truth: ``/terrain/label`` messages from the recording's start, as ``tracksense
    label`` writes them (the schedule cut at the end of the data a session stopped early
    recorded)."""
    from tracksense.drivers.recording.segments import (
        Segment,
        label_recording,
        recording_span,
    )

    span = recording_span(target)
    segments, t = [], 0.0
    for k, (name, seconds) in enumerate(schedule):
        # the last terrain holds to the end of the data (its last sample's period, the
        # bus latency of the last frames, past the schedule's round end)
        last = k == len(schedule) - 1
        end = span.duration_s if last else min(t + seconds, span.duration_s)
        if end > t:
            segments.append(Segment(t, end, name))
        t += seconds
    if not segments:
        return
    labelled = target.with_name(f".{target.name}.labelled")
    label_recording(target, segments, labelled, span=span)
    os.replace(labelled, target)


def run_live(args: argparse.Namespace) -> int:
    _check_sim_options(args)
    target = partial = None  # -o (links resolved), and where it is written until started
    lock = None
    if args.output:  # one session at a time on a file: refused before the work
        target, partial = output_target(args.output)
        lock = OutputLock(target) if partial is not None else None
    try:
        return _run_live(args, target, partial)
    finally:
        if lock is not None:
            lock.release(remove=True)


def _run_live(args: argparse.Namespace, target: Path | None, partial: Path | None) -> int:
    from tracksense.config import load_vehicle_config
    from tracksense.drivers.can_driver import CanDriver
    from tracksense.drivers.logger import open_recording
    from tracksense.drivers.serial_imu import XsensImuDriver
    from tracksense.drivers.stop_signals import StopSignals
    from tracksense.pipeline.live_runner import LiveRunner

    config = load_vehicle_config(args.config)
    schedule = _sim_schedule(args, config)
    model, extras = load_model_file(args.model)
    check_temporal(args.temporal, model, args.model)
    speed = args.speed if schedule and args.speed is not None else 1.0
    clf = LiveClassifier(
        model,
        config,
        window_s=args.window,
        hop_s=args.hop,
        temporal=args.temporal,
        p_stay=args.p_stay,
        stale_periods=args.stale_periods,
        speed=speed,
        **extras,
    )
    writer = None
    if target is not None:
        meta = {"source": "live --sim" if schedule else "live", "model": Path(args.model).name}
        if schedule:  # what was driven: cut at --duration
            meta["terrain_schedule"] = ",".join(f"{name}:{secs:g}" for name, secs in schedule)
        writer = open_recording(str(partial or target), config, metadata=meta)
    signals = StopSignals().install()
    sim = None
    view = None
    sinks: list[Callable[[Decision], None]] = [_Console()]
    try:
        try:  # until the drivers are open, a failure leaves -o as it was
            seed_ = 1 if args.seed is None else args.seed
            sim = LiveSim(config, schedule, speed=speed, seed=seed_) if schedule else None
            if args.foxglove:
                view = _start_view(args.foxglove, model, config)
                sinks.append(view.attach(clf))
            if sim is not None:
                can_driver, imu_driver = sim.drivers()
            else:
                can_driver = CanDriver.from_config(config, args.can_interface, args.can_channel)
                imu_driver = XsensImuDriver.from_config(config, args.imu_port, args.imu_baud)
            runner = LiveRunner(
                clf,
                config,
                can_driver,
                imu_driver,
                writer=writer,
                sinks=sinks,
                speed=speed,
                send_status=not args.no_status_frame,
                model_name=Path(args.model).name,
            )
            runner.start()
        except BaseException:
            _discard(writer, partial)
            raise
        if signals.received is not None:  # Ctrl-C while starting: -o as it was
            runner.stop()
            _discard(writer, partial)
            _say("live: interrupted while starting; nothing recorded")
            return 130
        if partial is not None and target is not None:  # started: the file takes its name
            _take_name(partial, target, runner)
        try:
            if sim is not None:
                sim.start(runner.clock)  # the data clock ends where the schedule does
            # --duration counts data seconds: with --sim the schedule is cut there (its
            # end stops the session); on the vehicle (speed 1) a wall-clock deadline
            wall_s = None if args.duration is None or sim is not None else args.duration
            deadline = None if wall_s is None else time.monotonic() + wall_s
            while signals.received is None:
                time.sleep(0.05)
                if runner.failed or (deadline is not None and time.monotonic() >= deadline):
                    break
                if sim is not None and sim.done:
                    time.sleep(SIM_DRAIN_S)
                    break
        finally:
            # whatever stopped the loop, the queued windows are decided and the file
            # finished; a second Ctrl-C interrupts a stop that hangs
            signals.restore()
            summary = runner.stop()
    finally:
        if sim is not None:
            sim.close()
        _stop_view(view)
        signals.restore()
    if schedule and target is not None and partial is not None:
        try:
            _label_schedule(target, schedule)
        except TracksenseError as err:  # a session stopped before any data: nothing to label
            _say(f"live: warning: the recording is not labelled with the schedule: {err}")
    _say(_summary_line(summary))
    return 0


def _summary_line(summary: dict[str, Any]) -> str:
    return (
        f"live: {summary['windows']} windows, {summary['classified']} classified, "
        f"{summary['invalid']} invalid, {summary['out_of_distribution']} out of distribution, "
        f"{summary['stale']} stale reports, {summary['late_samples']} late samples left out; "
        f"drops {summary['drops']}"
    )
