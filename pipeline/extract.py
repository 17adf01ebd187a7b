"""``tracksense extract``: recordings -> one feature table, locally or on dask.distributed.

Every engine runs the same per-recording function
(:func:`~tracksense.pipeline.extract_recording.extract_columns`) and the rows are put in the
order of the input files, so the table is identical whatever the engine.
A recording that cannot be read is reported by name and skipped; the others go on.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Generator, Iterable, Sequence
from contextlib import closing
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tracksense.config import load_vehicle_config
from tracksense.errors import TracksenseError, UsageError
from tracksense.pipeline.argtypes import (
    output_file,
    scheduler_address,
    window_length,
    workers,
)
from tracksense.pipeline.extract_recording import extract_columns
from tracksense.pipeline.table_io import (
    load_local_parquet,
    read_table,
    release_heap,
    write_result,
    write_table,
)

if TYPE_CHECKING:
    import pandas as pd

    from tracksense.pipeline.feature_columns import FeatureColumns

__all__ = [
    "ExtractResult",
    "add_extract_parser",
    "extract_files",
    "extract_job",
    "load_local_parquet",
    "read_table",
    "release_heap",
    "require_dask",
    "run_extract",
    "why_no_windows",
    "write_result",
    "write_table",
]

ENGINES = ("local", "dask")
DASK_EXTRA = "pip install 'tracksense[dask]'"


def require_dask() -> None:
    """Check that dask.distributed is installed (an optional extra), before any work.

    Raises
    ------
    TracksenseError
        One line naming the extra that provides it.
    """
    try:
        import dask.distributed  # noqa: F401
    except ImportError as err:
        raise TracksenseError(
            f"--engine dask needs dask.distributed, which is not installed: {DASK_EXTRA}"
        ) from err


def extract_job(args: tuple[Any, ...]) -> tuple[str, Any, str]:
    """Worker entry point: (path, FeatureColumns or None, error line).

    ``args``: (path, vehicle TOML or None, window, hop[, the run's name in the table]).
    """
    path, config_src, window_s, hop_s, *rest = args
    name = rest[0] if rest else None
    try:
        config = load_vehicle_config(config_src) if config_src else None
        cols = extract_columns(path, config=config, window_s=window_s, hop_s=hop_s, recording=name)
        return path, cols, ""
    except TracksenseError as err:
        return path, None, str(err)


@dataclass
class ExtractResult:
    """The recordings' feature columns in input order (:attr:`table` joins them into one
    DataFrame when asked), the error lines of those that failed, and the settings."""

    parts: list[FeatureColumns] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    files: int = 0
    settings: Any = None  # TableSettings of the whole table (None when unknown or empty)
    runs: list[Any] = field(default_factory=list)  # the runs (pipeline.runs.Run), input order

    @cached_property
    def table(self) -> pd.DataFrame:
        import pandas as pd

        from tracksense.features.table import attach_settings, rows_to_frame

        nonempty = [p.frame() for p in self.parts if len(p)]
        table = pd.concat(nonempty, ignore_index=True) if nonempty else rows_to_frame([])
        return attach_settings(table, self.settings) if nonempty else table

    @property
    def rows(self) -> int:
        return sum(len(p) for p in self.parts)

    @property
    def valid(self) -> int:
        return int(sum(np.count_nonzero(p.columns["valid"]) for p in self.parts if len(p)))

    @property
    def recordings(self) -> set[str]:
        """Names (``recording`` column) of the runs that gave a window."""
        return {p.recording for p in self.parts if len(p)}


def extract_files(
    paths: Sequence[str | Path],
    *,
    config_source: str | None = None,
    window_s: float | None = None,
    hop_s: float | None = None,
    workers: int = 1,
    engine: str = "local",
    scheduler: str | None = None,
    progress: bool = True,
    on_error: Callable[[str], None] | None = None,
) -> ExtractResult:
    """Extract every recording; rows in input order, identical whatever the engine.

    Each run gets a distinct name (:func:`~tracksense.pipeline.runs.plan_runs`); a file
    given twice is refused before any work.
    """
    from tracksense.features.table import merge_settings
    from tracksense.pipeline.runs import plan_runs

    if engine not in ENGINES:
        raise TracksenseError(f"unknown engine {engine!r} (use one of {', '.join(ENGINES)})")
    if engine == "dask":
        require_dask()
    runs = plan_runs(paths)
    jobs = [
        (r.paths[0] if len(r.paths) == 1 else r.paths, config_source, window_s, hop_s, r.name)
        for r in runs
    ]
    bar = _progress(len(jobs), progress)
    results: dict[str, tuple[Any, str]] = {}

    def collect(items: Iterable[tuple[str, Any, str]]) -> None:
        for path, table, error in items:
            results[path] = (table, error)
            if error and on_error is not None:
                on_error(error)
            bar.update()

    try:
        if engine == "dask":
            # closed here, not when collected: its cluster shuts down before the CLI's line
            with closing(_run_dask(jobs, workers=workers, scheduler=scheduler)) as items:
                collect(items)
        elif workers > 1 and len(jobs) > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=workers) as pool:
                collect(pool.map(extract_job, jobs))
        else:
            collect(map(extract_job, jobs))
    finally:  # also on Ctrl-C: drawn for the last time before the CLI's "interrupted"
        bar.close()
    parts = [results[j[0]][0] for j in jobs if results[j[0]][0] is not None]
    errors = [results[j[0]][1] for j in jobs if results[j[0]][1]]
    nonempty = [p for p in parts if len(p)]
    # one window length, hop and context for the whole table, or an error
    names = [p.recording for p in nonempty]
    settings = merge_settings([p.settings for p in nonempty], names) if nonempty else None
    return ExtractResult(parts=parts, errors=errors, files=len(jobs), settings=settings, runs=runs)


class _NoBar:
    def update(self) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, shown: bool) -> Any:
    """A tqdm bar on stderr, or (``--quiet``) a stand-in that imports nothing."""
    if not shown:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc="extract", unit="rec", file=sys.stderr)


def _run_dask(
    jobs: list[tuple[Any, ...]],
    *,
    workers: int,
    scheduler: str | None,
) -> Generator[tuple[str, Any, str], None, None]:
    """Run the jobs on a dask.distributed cluster (a LocalCluster when no scheduler is given),
    each job's warning lines said on this side as its result comes in."""
    from tracksense.pipeline.fleet import run_on_dask

    return run_on_dask(extract_job, jobs, workers=workers, scheduler=scheduler)


def add_extract_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "extract",
        help="recordings -> feature table (one row per window)",
        description="Extract the features of every recording into one table (Parquet or CSV).",
    )
    p.add_argument("files", nargs="+", help="recordings (.mcap)")
    p.add_argument(
        "-o", "--output", type=output_file, required=True, help="features.parquet or .csv"
    )
    p.add_argument("--config", help="vehicle TOML (default: the one stored in each recording)")
    p.add_argument(
        "--window", type=window_length, help="window length [s] (default: from the config)"
    )
    p.add_argument("--hop", type=window_length, help="window hop [s] (default: the config)")
    p.add_argument("--workers", type=workers, default=1, help="processes (or dask workers)")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help="local: a process pool on this machine; dask: a dask.distributed cluster "
        "(needs tracksense[dask]; default: local)",
    )
    p.add_argument(
        "--scheduler",
        type=scheduler_address,
        help="dask scheduler address, e.g. tcp://127.0.0.1:8786 (with --engine dask)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_extract)


def why_no_windows(
    path: str | Path | Sequence[str | Path], window_s: float | None
) -> tuple[str, bool]:
    """Why a readable recording (or the splits of one run) gave no window: (reason, whether
    it is an error).

    The channels come from the MCAP summary; the span is the duration of the decoded
    samples, as ``inspect`` shows it (a block's log time is its first sample's, so the
    summary's message span misses the last block). A file without a tracksense IMU or motor
    stream is an error; one shorter than a window is not.
    """
    from mcap.reader import make_reader

    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.ros2 import is_ros2_bag
    from tracksense.pipeline.inspection import records_problem

    paths = [path] if isinstance(path, str | Path) else list(path)
    window = f"one {window_s:g} s window" if window_s else "one window (features.window_s)"
    names: set[str] = set()
    for p in paths:
        problem = "" if is_ros2_bag(p) else records_problem(p)
        if problem:  # written over by a second writer: its index hides the damage
            return f"{problem}; see tracksense inspect {p} --recover", True
        try:
            with open(p, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception:  # the mcap library raises bare errors on damaged files
            summary = None
        if summary is None or is_ros2_bag(p):
            return f"no data stream as long as {window}", False
        names |= {c.topic for c in summary.channels.values()}
    if not {topics.TOPIC_IMU, topics.TOPIC_MOTORS} & names:
        shown = ", ".join(sorted(names)[:5]) or "none"
        return f"no tracksense IMU or motor stream (channels: {shown})", True
    span = _sample_span_s(paths)
    return f"{span:.3f} s of data, shorter than {window}", False


def _sample_span_s(paths: Sequence[str | Path]) -> float:
    """The recording's duration over the files [s], as ``inspect`` and ``label`` quote it:
    its first IMU or motor sample to the latest stream's last sample plus one period
    (:func:`~tracksense.drivers.recording.segments.stream_end_ns`); one pass, times only."""
    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.reader import open_stream
    from tracksense.drivers.recording.segments import stream_end_ns

    seen: dict[str, list[int]] = {}  # topic -> [first, last, samples]
    for p in paths:
        times = {t: () for t in topics.DECODED_TOPICS}
        stream = open_stream(p, columns=times, on_warning=lambda _line: None)
        for chunk in stream:
            for topic, (t, _cols) in chunk.blocks.items():
                if len(t):
                    got = seen.setdefault(topic, [int(t[0]), int(t[-1]), 0])
                    got[0], got[1] = min(got[0], int(t[0])), max(got[1], int(t[-1]))
                    got[2] += len(t)
    if not seen:
        return 0.0
    start = min(first for first, _, _ in seen.values())
    return (max(stream_end_ns(*v) for v in seen.values()) - start) / 1e9


def _empty_files(args: argparse.Namespace, result: ExtractResult) -> list[tuple[str, bool]]:
    """Every readable file that gave no window: ("path: 0 windows: reason", is_error)."""
    produced = result.recordings
    out = []
    for run in result.runs:
        path = run.paths[0] if len(run.paths) == 1 else " + ".join(run.paths)
        if run.name in produced or any(p in e for e in result.errors for p in run.paths):
            continue
        reason, is_error = why_no_windows(run.paths, args.window)
        out.append((f"{path}: 0 windows: {reason}", is_error))
    return out


def _no_valid_lines(result: ExtractResult) -> int:
    """Say why no window of a recording is valid, once per recording; the number of them
    missing a whole stream (failed: none of their windows can be valid)."""
    from tracksense.pipeline.invalid_windows import no_valid_note

    missing = 0
    for part in result.parts:
        if not len(part):
            continue
        note = no_valid_note(part.columns["valid"], part.columns["invalid_reason"])
        if note:
            kind = "error" if note[1] else "warning"
            print(f"tracksense extract: {kind}: {part.recording}: {note[0]}", file=sys.stderr)
            missing += note[1]
    return missing


def run_extract(args: argparse.Namespace) -> int:
    if args.scheduler and args.engine != "dask":
        raise UsageError("--scheduler needs --engine dask")
    if Path(args.output).suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise UsageError(f"{args.output}: output must end in .parquet or .csv")
    if args.config:  # a bad vehicle file stops here, not once per recording
        load_vehicle_config(args.config)
    result = extract_files(
        args.files,
        config_source=args.config,
        window_s=args.window,
        hop_s=args.hop,
        workers=args.workers,
        engine=args.engine,
        scheduler=args.scheduler,
        progress=not args.quiet,
        on_error=None
        if len(args.files) == 1
        else lambda line: print(f"tracksense extract: skipped: {line}", file=sys.stderr),
    )
    single = len(args.files) == 1  # one file: its own error is the one line
    if single and result.errors:
        raise TracksenseError(result.errors[0])
    if not result.rows and result.errors and len(result.errors) == result.files:
        raise TracksenseError(f"no recording could be read ({len(result.errors)} failed)")
    empty = _empty_files(args, result)
    if not result.rows and single:  # 0 windows is never a silent success
        raise TracksenseError(f"{empty[0][0]}; nothing written" if empty else "0 windows")
    for line, is_error in empty:
        print(f"tracksense extract: {'skipped' if is_error else 'note'}: {line}", file=sys.stderr)
    if not result.rows:
        raise TracksenseError(f"0 windows from {result.files} recordings; nothing written")
    release_heap()  # the extraction's blocks are freed: their pages go before pyarrow's come
    if Path(args.output).suffix.lower() != ".csv":
        load_local_parquet()
    write_result(result, args.output)
    failed = len(result.errors) + sum(is_error for _, is_error in empty)
    failed += _no_valid_lines(result)
    print(
        f"{result.rows} windows ({result.valid} valid) from "
        f"{result.files - failed}/{result.files} recordings -> {args.output}"
    )
    return 1 if failed else 0
