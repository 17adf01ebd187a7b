"""``tracksense import``: field-team data in, tracksense recordings out.

One command for every format, each through its maintained library (the readers live in
``drivers/recording/``): ROS 2 bags (MCAP, sqlite3, folders with split files) and ROS 1
bags through rosbags; CAN logs (candump, ASC, BLF, TRC) through python-can, decoded with the
vehicle's DBC, with the IMU from a second source (a bag or a CSV file) on the same clock or
``--imu-offset`` seconds behind; CSV data sets through a layout (``--format csv``; the old
``import-csv`` command is the same). The output is a recording like the recorder's (raw CAN
frames kept where the source has them), so everything downstream is unchanged.
"""

from __future__ import annotations

import argparse
import sys
import time
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tracksense.errors import ConfigError, RecordingError, UsageError
from tracksense.pipeline.argtypes import class_label

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from tracksense.config import VehicleConfig
    from tracksense.drivers.recording.blocks import ImportedRun, WriteStats

__all__ = ["add_import_parser", "import_source", "run_import"]

FORMAT_CHOICES = ("auto", "ros2", "ros1", "canlog", "csv")
# An offset may be a whole epoch (an IMU logger counting from its own start); int64 ns hold
# +-292 years, so a century is room enough and no overflow.
MAX_OFFSET_S = 100 * 365.25 * 86400.0


def _vehicle(name: str | None, fmt: str) -> VehicleConfig:
    from tracksense.config import load_vehicle_config

    if name is None and fmt == "csv":
        from tracksense.pipeline.import_csv import DEFAULT_VEHICLE

        name = DEFAULT_VEHICLE  # import-csv's default: the BorealTC vehicle
    return load_vehicle_config(name)


def _detect(src: Path, fmt: str) -> tuple[str, str]:
    from tracksense.drivers.recording.sniff import (
        MCAP_MAGIC,
        file_head,
        foreign_file_message,
        source_format,
    )

    if not src.exists():
        raise RecordingError(f"{src}: no such file or folder")
    found = source_format(src)
    if fmt == "auto":
        if found is None:
            why = foreign_file_message(src)
            if why is None and src.is_file():
                why = (
                    f"{src}: already a tracksense recording (an MCAP file without ROS 2 "
                    "channels): nothing to import"
                    if file_head(src, len(MCAP_MAGIC)) == MCAP_MAGIC
                    else f"{src}: not a format tracksense imports (ROS 1/2 bag, CAN log "
                    ".log/.asc/.blf/.trc, CSV data set folder)"
                )
            raise RecordingError(why or f"{src}: not a format tracksense imports")
        return found
    if found is not None and found[0] != fmt:
        raise RecordingError(f"{src}: this is a {found[1]}, not --format {fmt}")
    return fmt, found[1] if found else fmt


class _Source:
    """An opened import source: its pieces in time order and what to say about it."""

    def __init__(self, kind: str, metadata: dict[str, str], pieces: Iterator[ImportedRun]):
        self.kind, self.metadata, self.pieces = kind, metadata, pieces
        self.writer_args: dict[str, Any] = {}
        self.checks: list[Callable[[WriteStats], None]] = []
        self.closers: list[Callable[[], None]] = []


def _bag_source(path: Path, vehicle: VehicleConfig, *, imu_only: bool = False) -> _Source:
    from tracksense.drivers.recording.bagstream import BagStream

    stream = BagStream(path, config=vehicle, imu_only=imu_only)
    metadata = dict(stream.metadata)
    if stream.missing:
        metadata["ros_missing_topics"] = ",".join(stream.missing)
    source = _Source(stream.kind, metadata, stream.rounds())
    source.closers.append(stream.close)

    def skipped(_stats: WriteStats) -> None:
        if stream.skipped:  # another publisher's joints on the JointState topic
            print(
                f"tracksense import: warning: {path}: {stream.skipped} {stream.map.joint_topic} "
                "messages without the wheel joints (another publisher) left out",
                file=sys.stderr,
            )

    source.checks.append(skipped)
    return source


def _imu_source(path: Path, vehicle: VehicleConfig, layout: str | None) -> _Source:
    """The IMU of a CAN-log import: a bag's Imu topic or one CSV file (the layout's [imu])."""
    from tracksense.drivers.recording.blocks import ImportedRun
    from tracksense.drivers.recording.sniff import source_format

    found = source_format(path)
    if found is not None and found[0] in ("ros1", "ros2"):
        return _bag_source(path, vehicle, imu_only=True)
    if path.suffix.lower() == ".csv" and path.is_file():
        from tracksense.drivers.recording import csv_checks
        from tracksense.drivers.recording.csv_layout import (
            DEFAULT_LAYOUT,
            RunReport,
            SkipRun,
            load_layout,
            read_imu_csv,
        )

        report = RunReport(label="", run=path.stem, files={"imu": path})
        spec = load_layout(layout or DEFAULT_LAYOUT)
        try:
            imu = read_imu_csv(path, spec, report)
            # unit mistakes against the vehicle file, as import --format csv checks them
            csv_checks.check_rate(
                imu.t_ns, spec.imu, vehicle, "imu_rate_hz", path.name, "imu", report
            )
            csv_checks.check_imu(imu.acc, imu.gyro[:, 2], spec.imu, vehicle, path.name, report)
        except SkipRun as err:
            raise RecordingError(f"--imu {path}: {err}") from err
        meta = {"imu_import_issues": "; ".join(report.issues)} if report.issues else {}
        for issue in report.issues:  # kept in the metadata and said
            print(f"tracksense import: warning: --imu {path}: {issue}", file=sys.stderr)
        return _Source("IMU CSV", meta, iter([ImportedRun(imu=imu)]))
    raise RecordingError(f"--imu {path}: not a ROS bag or a CSV file")


def _merged(
    pieces: Iterator[ImportedRun], got: Any, block_ns: int, tol_ns: int, left_out: dict[str, int]
) -> Iterator[ImportedRun]:
    """The IMU's pieces (on the CAN log's clock) with the CAN frames and motor samples up
    to where each reaches, cut on their own block grids. Frames and motor samples more than
    ``tol_ns`` before the IMU's first sample or after its last (an IMU started late or
    stopped early: windows without IMU) are left out at the IMU's span; the motor time left
    out is put in ``left_out`` (``"motors"``, ns)."""
    import numpy as np

    from tracksense.drivers.recording.blocks import ImportedRun, grid_cut, slice_block

    done = {"can": 0, "motors": 0}
    streams = {"can": got.frames, "motors": got.motors}
    origin: dict[str, int] = {}  # each stream's block grid: from its first sample kept
    last_imu: int | None = None
    for piece in pieces:
        out = ImportedRun(labels=piece.labels)
        reach: int | None = None
        if piece.imu is not None and len(piece.imu):
            out.imu = piece.imu
            if last_imu is None:  # the IMU's first sample: motor time before it cut
                first = int(piece.imu.t_ns[0])
                for name, stream in streams.items():
                    t = stream.t_ns
                    if first - int(t[0]) > tol_ns:
                        done[name] = int(np.searchsorted(t, first, side="left"))
                        if name == "motors":
                            left_out["motors"] = first - int(t[0])
                    origin[name] = int(t[min(done[name], len(t) - 1)])
            last_imu = int(piece.imu.t_ns[-1])
            reach = last_imu + 1
        for name, stream in streams.items():
            t = stream.t_ns
            if reach is None:
                continue
            k = int(np.searchsorted(t, grid_cut(origin[name], reach, block_ns), side="left"))
            if k > done[name]:
                setattr(out, name, slice_block(stream, slice(done[name], k)))
                done[name] = k
        yield out
    tail = ImportedRun()
    for name, stream in streams.items():
        t, stop = stream.t_ns, len(stream)
        if last_imu is not None and int(t[-1]) - last_imu > tol_ns:
            stop = int(np.searchsorted(t, last_imu, side="right"))
            if name == "motors":
                left_out["motors"] = left_out.get("motors", 0) + int(t[-1]) - last_imu
        if done[name] < stop:
            setattr(tail, name, slice_block(stream, slice(done[name], stop)))
    yield tail


class _ImuTrim:
    """The IMU's pieces cut to the CAN log's motor span ``[a0, a1]`` on a side where the
    IMU runs over it by more than ``tol_ns`` (a log started late or cut short: those
    windows would have no motor samples); within ``tol_ns`` the IMU is kept whole. The
    IMU past ``a1`` is held (at most ``tol_ns`` of it) until it is known which."""

    def __init__(self, a0: int, a1: int, tol_ns: int) -> None:
        self.a0, self.a1, self.tol = a0, a1, tol_ns
        self.first: int | None = None  # the IMU's own span, before any cut
        self.last = 0
        self.lead = self.tail = False  # a side cut

    def cut_ns(self) -> int:
        """IMU time left out."""
        if self.first is None:
            return 0
        lead = min(self.a0, self.last) - self.first if self.lead else 0
        return max(0, lead) + (self.last - max(self.a1, self.first) if self.tail else 0)

    def pieces(self, pieces: Iterator[ImportedRun], offset_ns: int) -> Iterator[ImportedRun]:
        import numpy as np

        from tracksense.drivers.recording.blocks import ImportedRun, concat_runs, slice_block

        held: list[ImportedRun] = []  # IMU past a1, not yet known to be kept
        for piece in pieces:
            imu = piece.imu
            if imu is None or not len(imu):
                yield piece
                continue
            imu.t_ns = t = imu.t_ns + offset_ns
            if self.first is None:
                self.first = int(t[0])
                self.lead = self.a0 - self.first > self.tol
            self.last = int(t[-1])
            start = int(np.searchsorted(t, self.a0, side="left")) if self.lead else 0
            stop = int(np.searchsorted(t, self.a1, side="right"))
            if not self.tail and self.last - self.a1 > self.tol:
                self.tail, held = True, []
            elif not self.tail and stop < len(t):
                held.append(ImportedRun(imu=slice_block(imu, slice(max(start, stop), len(t)))))
            start = min(start, stop)
            piece.imu = slice_block(imu, slice(start, stop)) if stop > start else None
            yield piece
        if held:
            yield concat_runs(held)


def _check_track_speed(
    src: Path, motors: Any, vehicle: VehicleConfig, metadata: dict[str, str]
) -> None:
    """A warning (and ``can_speed_implausible``) for decoded track speeds far over the
    vehicle's no-load speed, as a CSV data set's are checked: another unit, another bus's
    frames, or another vehicle's DBC."""
    import numpy as np

    from tracksense.drivers.recording.csv_checks import KINEMATIC_MARGIN
    from tracksense.plausibility import no_load_speed_m_s

    v_max = KINEMATIC_MARGIN * no_load_speed_m_s(vehicle)
    for side in ("left", "right"):
        v = np.abs(getattr(motors, f"track_speed_{side}"))
        v = v[np.isfinite(v)]
        if len(v) == 0 or (p99 := float(np.percentile(v, 99))) <= v_max:
            continue
        metadata["can_speed_implausible"] = side
        print(
            f"tracksense import: warning: {src}: 99th percentile {side} track speed "
            f"{p99:.3g} m/s is over {KINEMATIC_MARGIN:g}x the no-load speed "
            f"{v_max / KINEMATIC_MARGIN:.3g} m/s of {vehicle.vehicle.name}: the DBC's speed "
            "unit or can.speed_unit, or another bus's frames?",
            file=sys.stderr,
        )
        return


def _can_source(src: Path, args: argparse.Namespace, vehicle: VehicleConfig) -> _Source:
    from tracksense.drivers.recording.blocks import BLOCK_S
    from tracksense.drivers.recording.canlog import read_can_log

    if args.imu is None:
        raise ConfigError("a CAN log carries no IMU: give the IMU source with --imu BAG_OR_CSV")
    got = read_can_log(src, vehicle)
    imu = _imu_source(Path(args.imu), vehicle, args.layout)
    metadata = {
        **imu.metadata,
        "source": "can_log",
        "source_kind": got.kind,
        "source_files": f"{src.resolve()},{Path(args.imu).resolve()}",
        "imu_offset_s": str(args.imu_offset),
    }
    if got.skipped:
        metadata["can_skipped_frames"] = ",".join(f"{k}={v}" for k, v in got.skipped.items())
    if got.decode_errors:  # frames of mapped messages cantools could not decode
        metadata["can_decode_errors"] = str(got.decode_errors)
        print(
            f"tracksense import: warning: {src}: {got.decode_errors} frames of the DBC's "
            "motor messages undecodable (left out; kept as can_decode_errors)",
            file=sys.stderr,
        )
    if got.other_channels:  # a log of several buses: can.channel's frames only
        others = ", ".join(f"{n} of {c}" for c, n in got.other_channels.items())
        metadata["can_other_channel_frames"] = str(sum(got.other_channels.values()))
        print(
            f"tracksense import: warning: {src}: read the {len(got.frames)} frames of "
            f"can.channel {vehicle.can.channel!r} only; left out: frames {others}",
            file=sys.stderr,
        )
    for note in got.role_notes:  # optional roles (voltage, ...) without frames: NaN
        print(f"tracksense import: warning: {src}: {note}", file=sys.stderr)
    for note in got.time_fixes.notes():  # frames dropped or sorted by their times
        print(f"tracksense import: warning: {src}: {got.kind}: {note}", file=sys.stderr)
    fixes = got.time_fixes
    left = fixes.unrepresentable + fixes.outliers + fixes.repeats
    if left:
        metadata["can_time_dropped_frames"] = str(left)
    if got.skipped_lines.events:  # records of no CAN frame (bus statistics, chip status)
        metadata["can_event_lines"] = str(got.skipped_lines.events)
    if got.skipped_lines.count:  # data the user must know was left out
        metadata["can_skipped_lines"] = str(got.skipped_lines.count)
        print(
            f"tracksense import: warning: {src}: {got.kind}: {got.skipped_lines.describe()}",
            file=sys.stderr,
        )
    _check_track_speed(src, got.motors, vehicle, metadata)
    offset_ns = round(Decimal(args.imu_offset) * 10**9)
    a0, a1 = int(got.motors.t_ns[0]), int(got.motors.t_ns[-1])
    # IMU time the CAN log does not cover, over one window on a side, is left out: those
    # windows have no motor samples (a log started late or cut short); said on stderr
    window_ns = round(vehicle.features.window_s * 1e9)
    trim = _ImuTrim(a0, a1, window_ns)
    left_out: dict[str, int] = {}  # motor time without IMU left out [ns]
    pieces = _merged(
        trim.pieces(imu.pieces, offset_ns), got, round(BLOCK_S * 1e9), window_ns, left_out
    )
    source = _Source(got.kind, metadata, pieces)
    source.writer_args = {"dbc_name": got.dbc_name, "dbc_digest": got.dbc_digest}
    source.closers += imu.closers

    def overlap(stats: WriteStats) -> None:
        if trim.first is None:
            raise RecordingError(f"--imu {args.imu}: no IMU sample")
        b0, b1 = trim.first, trim.last
        spans = (
            f"the CAN log ({a0 / 1e9:.3f}-{a1 / 1e9:.3f} s) and the IMU "
            f"({b0 / 1e9:.3f}-{b1 / 1e9:.3f} s)"
        )
        if b1 < a0 or a1 < b0:
            raise RecordingError(
                f"{src}: {spans} do not overlap: not the same clock; "
                "give the IMU's offset with --imu-offset SECONDS (added to its times)"
            )
        cut, motor_cut = trim.cut_ns(), left_out.get("motors", 0)
        if cut or motor_cut:
            parts = [f"{cut / 1e9:.1f} s of IMU without motor data left out"] if cut else []
            if motor_cut:
                parts.append(f"{motor_cut / 1e9:.1f} s of motor data without IMU left out")
            kept = [stats.first_ns[k] for k in ("imu", "motors") if k in stats.first_ns]
            ends = [stats.last_ns[k] for k in ("imu", "motors") if k in stats.last_ns]
            span = f" ({min(kept) / 1e9:.3f}-{max(ends) / 1e9:.3f} s)" if kept else ""
            print(
                f"tracksense import: warning: {src}: the CAN log spans {(a1 - a0) / 1e9:.1f} s "
                f"({a0 / 1e9:.3f}-{a1 / 1e9:.3f} s), its IMU {(b1 - b0) / 1e9:.1f} s "
                f"({b0 / 1e9:.3f}-{b1 / 1e9:.3f} s): {', '.join(parts)}, their overlap"
                f"{span} imported (a log started late or cut short?)",
                file=sys.stderr,
            )

    source.checks.append(overlap)
    return source


def _segment_labels(path: str, stats: WriteStats) -> list[tuple[int, str, str]]:
    from tracksense.drivers.recording.segments import (
        SEGMENTS_SOURCE,
        check_segments_within,
        read_segments,
        segment_label_messages,
    )

    segments = read_segments(path)
    span = stats.span()
    if span is None:
        raise RecordingError("no IMU or motor sample to place the segments on")
    origin, end = span
    check_segments_within(segments, (end - origin) / 1e9, what="the imported data")
    return [(t, lab, SEGMENTS_SOURCE) for t, lab in segment_label_messages(segments, origin)]


def _without_bag_labels(pieces: Iterator[ImportedRun], dropped: list[str]) -> Iterator[ImportedRun]:
    """The pieces without the source's own label messages (their labels go to ``dropped``):
    --label or --segments decides the run's labels."""
    for piece in pieces:
        dropped += [lab[1] for lab in piece.labels if lab[2] == "bag"]
        piece.labels = [lab for lab in piece.labels if lab[2] != "bag"]
        yield piece


def import_source(args: argparse.Namespace) -> tuple[Path, str]:
    """Import ``args.src`` into the recording ``args.output``; returns it and a summary.

    The source is read and written piece by piece (a bag in rounds of a few batches, a CAN
    log's frames beside the IMU's rounds), so memory stays a few batches of messages.
    """
    from tracksense.drivers.recording.blocks import write_pieces

    started = time.perf_counter()
    src = Path(args.src)
    fmt, _ = _detect(src, args.format)
    vehicle = _vehicle(args.vehicle, fmt)
    out = Path(args.output)
    if out.resolve() == src.resolve():
        raise ConfigError(f"-o {out}: the output would overwrite the source")
    if fmt in ("ros1", "ros2"):
        if args.imu is not None:
            raise ConfigError("--imu is for CAN logs; a bag's IMU comes from its ros.imu topic")
        source = _bag_source(src, vehicle)
    else:
        source = _can_source(src, args, vehicle)
    pieces = source.pieces
    dropped: list[str] = []
    if args.segments or args.label is not None:
        pieces = _without_bag_labels(pieces, dropped)

    def finish(stats: WriteStats) -> list[tuple[int, str, str]]:
        for check in source.checks:
            check(stats)
        return _segment_labels(args.segments, stats) if args.segments else []

    try:
        stats = write_pieces(
            pieces,
            out,
            vehicle=vehicle,
            metadata={**source.metadata, "importer": "tracksense import"},
            label=args.label,
            finish=finish,
            **source.writer_args,
        )
    finally:
        for close in source.closers:
            close()
    if dropped:
        given = f"--label {args.label}" if args.label is not None else "--segments"
        names = ", ".join(repr(lab) for lab in dict.fromkeys(dropped))
        print(
            f"tracksense import: warning: {src}: {given} labels the run: the source's own "
            f"{len(dropped)} label messages ({names}) left out",
            file=sys.stderr,
        )
    span = stats.span()
    seconds = (span[1] - span[0]) / 1e9 if span else 0.0
    n = stats.samples
    raw = f", {n['can']} raw CAN frames" if "can" in n else ""
    default = " (the default; --vehicle to choose)" if args.vehicle is None else ""
    summary = (
        f"{source.kind} {src} -> {out}: {seconds:.1f} s, {n.get('imu', 0)} IMU and "
        f"{n.get('motors', 0)} motor samples{raw}, vehicle {vehicle.vehicle.name}{default}, "
        f"in {time.perf_counter() - started:.1f} s"
    )
    return out, summary


# -- CLI -------------------------------------------------------------------------------
def _offset(text: str) -> Decimal:
    """Seconds as a Decimal: an epoch offset keeps its ns (float64 holds ~0.2 us there)."""
    from tracksense.inputs import plain_float

    try:
        plain_float(text)  # ASCII notation: Decimal too reads 1_0 as 10, and non-ASCII digits
        value = Decimal(text.strip())
    except (InvalidOperation, ValueError):
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value.is_finite() or abs(value) > Decimal(MAX_OFFSET_S):
        raise argparse.ArgumentTypeError(f"{text}: must be finite, within a century")
    return value


def add_import_parser(subparsers: Any) -> None:
    """Add ``import SRC -o OUT [--format F] ...`` to an argparse subparsers."""
    p = subparsers.add_parser(
        "import",
        help="import ROS bags, CAN logs or CSV data sets as recordings",
        description="Turn field data into a tracksense recording: a ROS 2 bag (folder, .mcap "
        "or .db3) or ROS 1 .bag (topics from the vehicle's [ros] table), a CAN log (.log, "
        ".asc, .blf, .trc; decoded with the vehicle's DBC, IMU from --imu), or a CSV data set "
        "(--format csv --layout L; OUT is then a folder).",
    )
    p.add_argument("src", metavar="SRC", help="bag file or folder, CAN log, or CSV data set folder")
    p.add_argument("-o", "--output", required=True, help="output .mcap (a folder for csv)")
    p.add_argument("--format", choices=FORMAT_CHOICES, default="auto", help="default: auto")
    p.add_argument("--vehicle", default=None, help="bundled vehicle name or TOML path")
    p.add_argument("--imu", default=None, help="IMU source of a CAN log: a bag or a CSV file")
    p.add_argument(
        "--imu-offset",
        type=_offset,
        default=0.0,
        metavar="SECONDS",
        help="added to the IMU's times to put them on the CAN log's clock (default 0)",
    )
    p.add_argument("--layout", default=None, help="CSV layout: bundled name or TOML path")
    p.add_argument("--label", type=class_label, default=None, help="terrain label of the whole run")
    p.add_argument("--segments", default=None, help="CSV t_start,t_end,label [s from the start]")
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o recording")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run_import)


def run_import(args: argparse.Namespace) -> int:
    if args.format == "csv" or (
        args.format == "auto" and Path(args.src).is_dir() and _is_csv(Path(args.src))
    ):
        return _run_csv(args)
    from tracksense.pipeline.argtypes import check_output, output_file

    args.output = _checked(output_file, args.output)  # before the work
    if Path(args.output).suffix.lower() != ".mcap":  # a recording is an MCAP file
        raise ConfigError(f"-o {args.output}: the output must end in .mcap (a recording)")
    check_output(args.output, [args.src, args.imu, args.segments], overwrite=args.overwrite)
    if args.label is not None and args.segments:
        raise UsageError("--label and --segments both label the run: give one")
    if args.segments:
        from tracksense.drivers.recording.segments import read_segments

        read_segments(args.segments)  # a bad CSV stops here, before the import
    _, summary = import_source(args)
    if not args.quiet:
        print(summary)
    return 0


def _checked(check: Any, text: str) -> str:
    try:
        return str(check(text))
    except argparse.ArgumentTypeError as err:
        raise ConfigError(f"-o {err}") from err


def _is_csv(src: Path) -> bool:
    from tracksense.drivers.recording.sniff import source_format

    found = source_format(src)
    return found is not None and found[0] == "csv"


def _run_csv(args: argparse.Namespace) -> int:
    from tracksense.drivers.recording.csv_layout import DEFAULT_LAYOUT
    from tracksense.pipeline.argtypes import output_dir
    from tracksense.pipeline.import_csv import DEFAULT_VEHICLE, run_import_csv

    for option in ("imu", "segments", "label"):
        if getattr(args, option):
            raise ConfigError(f"--{option.replace('_', '-')} is not used by --format csv")
    csv_args = argparse.Namespace(
        src_dir=Path(args.src),
        layout=args.layout or DEFAULT_LAYOUT,
        vehicle=args.vehicle or DEFAULT_VEHICLE,
        out_dir=_checked(output_dir, args.output),
        quiet=args.quiet,
        silent=args.quiet,  # import's --quiet: print nothing on success
        overwrite=getattr(args, "overwrite", False),
    )
    return run_import_csv(csv_args)
