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
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tracksense.errors import ConfigError, RecordingError

if TYPE_CHECKING:
    from tracksense.config import VehicleConfig
    from tracksense.drivers.recording.blocks import ImportedRun

__all__ = ["add_import_parser", "import_source", "run_import"]

FORMAT_CHOICES = ("auto", "ros2", "ros1", "canlog", "csv")
# An offset may be a whole epoch (an IMU logger counting from its own start); int64 ns hold
# +-292 years, so a century is room enough and no overflow.
MAX_OFFSET_S = 100 * 365.25 * 86400.0


def _vehicle(name: str | None, fmt: str) -> VehicleConfig:
    from tracksense.config import load_vehicle_config

    if name is None and fmt == "csv":
        name = "husky"  # import-csv's default: the BorealTC vehicle
    return load_vehicle_config(name)


def _detect(src: Path, fmt: str) -> tuple[str, str]:
    from tracksense.drivers.recording.sniff import foreign_file_message, source_format

    if not src.exists():
        raise RecordingError(f"{src}: no such file or folder")
    found = source_format(src)
    if fmt == "auto":
        if found is None:
            why = foreign_file_message(src)
            if why is None and src.is_file():
                head = src.read_bytes()[:8] if src.stat().st_size else b""
                why = (
                    f"{src}: already a tracksense recording (an MCAP file without ROS 2 "
                    "channels): nothing to import"
                    if head.startswith(b"\x89MCAP")
                    else f"{src}: not a format tracksense imports (ROS 1/2 bag, CAN log "
                    ".log/.asc/.blf/.trc, CSV data set folder)"
                )
            raise RecordingError(why or f"{src}: not a format tracksense imports")
        return found
    if found is not None and found[0] != fmt:
        raise RecordingError(f"{src}: this is a {found[1]}, not --format {fmt}")
    return fmt, found[1] if found else fmt


def _imu_from(path: Path, vehicle: VehicleConfig, layout: str | None) -> ImportedRun:
    """The IMU of a CAN-log import: a bag's Imu topic or one CSV file (the layout's [imu])."""
    from tracksense.drivers.recording.blocks import ImportedRun
    from tracksense.drivers.recording.sniff import source_format

    found = source_format(path)
    if found is not None and found[0] in ("ros1", "ros2"):
        from tracksense.drivers.recording.bags import read_bag

        return read_bag(path, config=vehicle, imu_only=True).run
    if path.suffix.lower() == ".csv" and path.is_file():
        from tracksense.drivers.recording.csv_layout import (
            DEFAULT_LAYOUT,
            RunReport,
            SkipRun,
            load_layout,
            read_imu_csv,
        )

        report = RunReport(label="", run=path.stem, files={"imu": path})
        try:
            imu = read_imu_csv(path, load_layout(layout or DEFAULT_LAYOUT), report)
        except SkipRun as err:
            raise RecordingError(f"--imu {path}: {err}") from err
        meta = {"imu_import_issues": "; ".join(report.issues)} if report.issues else {}
        return ImportedRun(imu=imu, metadata=meta)
    raise RecordingError(f"--imu {path}: not a ROS bag or a CSV file")


def _can_run(src: Path, args: argparse.Namespace, vehicle: VehicleConfig) -> tuple[Any, dict]:
    from tracksense.drivers.recording.canlog import read_can_log
    from tracksense.drivers.samples import ImuBlock

    if args.imu is None:
        raise ConfigError("a CAN log carries no IMU: give the IMU source with --imu BAG_OR_CSV")
    got = read_can_log(src, vehicle)
    run = _imu_from(Path(args.imu), vehicle, args.layout)
    imu = run.imu
    assert imu is not None
    if len(imu) == 0:
        raise RecordingError(f"--imu {args.imu}: no IMU sample")
    offset_ns = round(args.imu_offset * 1e9)
    imu = ImuBlock(t_ns=imu.t_ns + offset_ns, acc=imu.acc, gyro=imu.gyro, quaternion=imu.quaternion)
    a0, a1 = int(got.motors.t_ns[0]), int(got.motors.t_ns[-1])
    b0, b1 = int(imu.t_ns[0]), int(imu.t_ns[-1])
    if b1 < a0 or a1 < b0:
        raise RecordingError(
            f"{src}: the CAN log ({a0 / 1e9:.3f}-{a1 / 1e9:.3f} s) and the IMU "
            f"({b0 / 1e9:.3f}-{b1 / 1e9:.3f} s) do not overlap: not the same clock; "
            "give the IMU's offset with --imu-offset SECONDS (added to its times)"
        )
    run.imu, run.motors, run.can = imu, got.motors, got.frames
    run.metadata.update(
        {
            "source": "can_log",
            "source_kind": got.kind,
            "source_files": f"{src.resolve()},{Path(args.imu).resolve()}",
            "imu_offset_s": repr(float(args.imu_offset)),
        }
    )
    if got.skipped:
        run.metadata["can_skipped_frames"] = ",".join(f"{k}={v}" for k, v in got.skipped.items())
    if got.decode_errors:
        run.metadata["can_decode_errors"] = str(got.decode_errors)
    return run, {"dbc_name": got.dbc_name, "dbc_digest": got.dbc_digest}


def _segment_labels(path: str, run: ImportedRun) -> list[tuple[int, str, str]]:
    from tracksense.drivers.recording.segments import (
        SEGMENTS_SOURCE,
        check_segments_within,
        read_segments,
        segment_label_messages,
    )

    segments = read_segments(path)
    origin = run.start_ns()
    if origin is None:
        raise RecordingError("no IMU or motor sample to place the segments on")
    ends = [int(s.t_ns[-1]) for s in (run.imu, run.motors) if s is not None and len(s)]
    check_segments_within(segments, (max(ends) - origin) / 1e9, what="the imported data")
    return [(t, lab, SEGMENTS_SOURCE) for t, lab in segment_label_messages(segments, origin)]


def import_source(args: argparse.Namespace) -> tuple[Path, str]:
    """Import ``args.src`` into the recording ``args.output``; returns it and a summary."""
    from tracksense.drivers.recording.blocks import write_imported

    started = time.perf_counter()
    src = Path(args.src)
    fmt, kind = _detect(src, args.format)
    vehicle = _vehicle(args.vehicle, fmt)
    out = Path(args.output)
    if out.resolve() == src.resolve():
        raise ConfigError(f"-o {out}: the output would overwrite the source")
    writer_args: dict[str, Any] = {}
    if fmt in ("ros1", "ros2"):
        from tracksense.drivers.recording.bags import read_bag

        if args.imu is not None:
            raise ConfigError("--imu is for CAN logs; a bag's IMU comes from its ros.imu topic")
        got = read_bag(src, config=vehicle)
        run = got.run
        if got.missing:
            run.metadata["ros_missing_topics"] = ",".join(got.missing)
    else:
        run, writer_args = _can_run(src, args, vehicle)
    if args.segments:
        run.labels = [lab for lab in run.labels if lab[2] != "bag"]  # the CSV decides
        run.labels += _segment_labels(args.segments, run)
    run.metadata["importer"] = "tracksense import"
    write_imported(run, out, vehicle=vehicle, label=args.label, **writer_args)
    n_imu = len(run.imu) if run.imu is not None else 0
    n_mot = len(run.motors) if run.motors is not None else 0
    span = (
        (
            max(int(s.t_ns[-1]) for s in (run.imu, run.motors) if s is not None and len(s))
            - (run.start_ns() or 0)
        )
        / 1e9
        if n_imu or n_mot
        else 0.0
    )
    raw = f", {len(run.can)} raw CAN frames" if run.can is not None else ""
    summary = (
        f"{kind} {src} -> {out}: {span:.1f} s, {n_imu} IMU and {n_mot} motor samples{raw} "
        f"in {time.perf_counter() - started:.1f} s"
    )
    return out, summary


# -- CLI -------------------------------------------------------------------------------
def _offset(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not math.isfinite(value) or abs(value) > MAX_OFFSET_S:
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
    p.add_argument("--label", default=None, help="terrain label of the whole run")
    p.add_argument("--segments", default=None, help="CSV t_start,t_end,label [s from the start]")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run_import)


def run_import(args: argparse.Namespace) -> int:
    if args.format == "csv" or (
        args.format == "auto" and Path(args.src).is_dir() and _is_csv(Path(args.src))
    ):
        return _run_csv(args)
    from tracksense.pipeline.argtypes import output_file

    args.output = _checked(output_file, args.output)  # before the work
    if args.label is not None and args.segments:
        raise ConfigError("--label and --segments both label the run: give one")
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
    from tracksense.pipeline.argtypes import output_dir
    from tracksense.pipeline.import_csv import run_import_csv

    for option in ("imu", "segments", "label"):
        if getattr(args, option):
            raise ConfigError(f"--{option.replace('_', '-')} is not used by --format csv")
    csv_args = argparse.Namespace(
        src_dir=Path(args.src),
        layout=args.layout or "borealtc",
        vehicle=args.vehicle or "husky",
        out_dir=_checked(output_dir, args.output),
        quiet=args.quiet,
    )
    return run_import_csv(csv_args)
