"""Import folders of per-run CSV files as labelled tracksense recordings (MCAP).

The source folder holds one folder per terrain class; each class folder holds, per run, one
IMU CSV and one motor CSV (BorealTC: ``imu_NN.csv`` and ``pro_NN.csv``). Each complete run
becomes ``<label>_<run>.mcap`` in the output folder, labelled with the class folder name.
The layout schema, the checks and the writing of a run are the format's side, in
:mod:`tracksense.drivers.recording.csv_layout`; this module finds the runs and reports.
``tracksense import --format csv --layout L`` runs it (``import-csv`` is its old name).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tracksense.class_labels import label_problem
from tracksense.config import VehicleConfig, load_vehicle_config
from tracksense.drivers.recording.csv_layout import (
    DEFAULT_LAYOUT,
    RUN_FIELD,
    ColumnSpec,
    CsvLayout,
    RunReport,
    SkipRun,
    StreamLayout,
    load_layout,
    parse_layout,
    write_run,
)
from tracksense.errors import ConfigError, RecordingError, TracksenseError, UsageError

__all__ = [
    "ColumnSpec",
    "CsvLayout",
    "ImportReport",
    "RunReport",
    "StreamLayout",
    "add_import_csv_parser",
    "import_csv",
    "load_layout",
    "parse_layout",
    "run_import_csv",
]

DEFAULT_VEHICLE = "husky"
IMPORTER = "import_csv"


@dataclass
class ImportReport:
    """Every run found, imported or skipped, with the issues met on the way."""

    src_dir: Path
    out_dir: Path
    runs: list[RunReport] = field(default_factory=list)
    issues: list[str] = field(default_factory=list)  # not tied to one run
    elapsed_s: float = 0.0

    @property
    def imported(self) -> list[RunReport]:
        return [r for r in self.runs if r.ok]

    @property
    def skipped(self) -> list[RunReport]:
        return [r for r in self.runs if not r.ok]

    def total(self, key: str) -> int:
        """Sum of one issue count over all runs (e.g. ``"imu_nan_rows"``)."""
        return sum(r.counts.get(key, 0) for r in self.runs)

    def summary(self) -> str:
        lines = [
            f"{len(self.imported)} of {len(self.runs)} runs imported from {self.src_dir} "
            f"to {self.out_dir} in {self.elapsed_s:.1f} s"
        ]
        lines += [f"  {msg}" for msg in self.issues]
        for r in self.runs:
            if not r.ok:
                lines.append(f"  skipped {r.label}/{r.run}: {r.skipped_reason}")
            lines += [f"  {r.label}/{r.run}: {msg}" for msg in r.issues]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


# -- discovery -------------------------------------------------------------------------
def _pattern(file: str) -> re.Pattern[str]:
    head, _, tail = file.partition(RUN_FIELD)
    return re.compile(f"{re.escape(head)}(?P<run>.+?){re.escape(tail)}")


def _label(folder: str, case: str) -> str:
    return {"lower": folder.lower(), "upper": folder.upper()}.get(case, folder)


def _discover(src: Path, layout: CsvLayout, report: ImportReport) -> list[RunReport]:
    patterns = {"imu": _pattern(layout.imu.file), "motors": _pattern(layout.motors.file)}
    files = {"imu": layout.imu.file, "motors": layout.motors.file}
    runs: list[RunReport] = []
    for folder in sorted(p for p in src.iterdir() if p.is_dir() and not p.name.startswith(".")):
        found: dict[str, set[str]] = {k: set() for k in patterns}
        for f in folder.iterdir():
            for kind, pat in patterns.items():
                m = pat.fullmatch(f.name)
                if m and (f.is_file() or f.is_symlink()):  # a broken link: named, skipped
                    found[kind].add(m["run"])
        ids = sorted(found["imu"] | found["motors"])
        if not ids:
            report.issues.append(f"{folder.name}/: no file matches {' or '.join(files.values())}")
        label = _label(folder.name, layout.label_case)
        if ids and (problem := label_problem(label)) is not None:
            raise ConfigError(f"{folder}/: class folder label {label!r} {problem}")
        for run in ids:
            paths = {k: folder / f.replace(RUN_FIELD, run) for k, f in files.items()}
            runs.append(RunReport(label=label, run=run, files=paths))
    return runs


def _check_class_folders(src: Path, layout: CsvLayout) -> None:
    """ConfigError (one line) when ``src`` has no class folder: it may be one class folder
    itself (its own files match the layout), given instead of the data set's root."""
    if any(p.is_dir() and not p.name.startswith(".") for p in src.iterdir()):
        return
    patterns = (_pattern(layout.imu.file), _pattern(layout.motors.file))
    own = sum(1 for f in src.iterdir() if any(pat.fullmatch(f.name) for pat in patterns))
    if own:
        raise ConfigError(
            f"{src}: a class folder ({own} run file(s) of layout {layout.name}), not a data "
            f"set: give the folder of class folders, e.g. {src.parent}"
        )
    raise ConfigError(
        f"{src}: no class folder: a data set is a folder of class folders (one per label) "
        f"of per-run CSV files ({layout.imu.file}, {layout.motors.file})"
    )


def import_csv(
    src_dir: str | Path,
    *,
    layout: str | Path | CsvLayout = DEFAULT_LAYOUT,
    vehicle: str | Path | VehicleConfig = DEFAULT_VEHICLE,
    out_dir: str | Path,
    progress: bool = True,
    overwrite: bool = False,
) -> ImportReport:
    """Import every run under ``src_dir`` as ``<out_dir>/<label>_<run>.mcap``.

    Parameters
    ----------
    src_dir : path
        Folder of class folders, each holding the run files the layout names.
    layout : str, path or CsvLayout
        Bundled layout name (``"borealtc"``), a TOML path, or a parsed layout.
    vehicle : str, path or VehicleConfig
        Vehicle config stored in each recording; its sprocket (wheel) radius converts
        between track speed (m/s) and sprocket speed (rad/s).
    out_dir : path
        Created if needed.
    progress : bool
        Show a tqdm progress bar over the runs.
    overwrite : bool
        Replace recordings of the names this import writes; without it, such a recording
        is refused before any run is written (a second import would give the same runs
        new run ids beside what was extracted from the first).

    Returns
    -------
    ImportReport
        Per run: output path or the reason it was skipped, and every issue met.

    Raises
    ------
    ConfigError
        Bad layout or vehicle config, or ``src_dir`` is not a folder.
    """
    from tqdm import tqdm

    started = time.perf_counter()
    src, out = Path(src_dir), Path(out_dir)
    if not src.is_dir():
        raise ConfigError(f"{src}: not a folder of CSV class folders")
    lay = layout if isinstance(layout, CsvLayout) else load_layout(layout)
    config = vehicle if isinstance(vehicle, VehicleConfig) else load_vehicle_config(vehicle)
    _check_class_folders(src, lay)
    if out.suffix.lower() == ".mcap" and not out.is_dir():
        raise UsageError(f"-o {out}: a folder of recordings, not a .mcap file name")
    report = ImportReport(src_dir=src, out_dir=out)
    report.runs = _discover(src, lay, report)
    there = [out / f"{r.label}_{r.run}.mcap" for r in report.runs]
    there = [p for p in there if p.exists()]
    if there and not overwrite:
        raise RecordingError(
            f"{out} already holds {len(there)} of the recordings this import writes (e.g. "
            f"{there[0].name}): choose another -o, or --overwrite to replace them"
        )
    out.mkdir(parents=True, exist_ok=True)
    taken: set[str] = set()
    for run in tqdm(report.runs, desc="import-csv", unit="run", disable=not progress):
        name = f"{run.label}_{run.run}.mcap"
        rel = [f"{p.parent.name}/{p.name}" for p in run.files.values()]
        try:
            if name in taken:
                raise SkipRun(f"{name} already written by another class folder")
            missing = [
                f"{p.name} (a broken link to {os.readlink(p)})" if p.is_symlink() else p.name
                for p in run.files.values()
                if not p.exists()
            ]
            if missing:
                raise SkipRun(f"{', '.join(missing)} missing")
            metadata = {
                "importer": lay.name,
                "import_tool": IMPORTER,
                "layout": lay.source,
                "source_dir": str(src.resolve()),
                "source_files": ",".join(rel),
                "class_folder": run.files["imu"].parent.name,
                "run": run.run,
                "time_epoch_ns": str(lay.epoch_ns),
            }
            write_run(run, lay, config, out / name, metadata)
            taken.add(name)
        except SkipRun as skip:
            run.skipped_reason = str(skip)
    report.elapsed_s = time.perf_counter() - started
    return report


# -- CLI -------------------------------------------------------------------------------
def add_import_csv_parser(subparsers: Any) -> None:
    """Add ``import-csv DIR --layout L --vehicle V -o OUTDIR`` to an argparse subparsers."""
    from tracksense.pipeline.argtypes import output_dir

    p = subparsers.add_parser(
        "import-csv",
        help="import folders of per-run CSV files as labelled recordings",
        description="Each class folder of DIR holds per-run CSV pairs; each complete run "
        "becomes OUTDIR/<label>_<run>.mcap. Exit status 1 if any run was skipped.",
    )
    p.add_argument("src_dir", metavar="DIR", type=Path, help="folder of class folders")
    p.add_argument(
        "--layout",
        default=DEFAULT_LAYOUT,
        help=f"bundled layout name or TOML path (default: {DEFAULT_LAYOUT})",
    )
    p.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE,
        help=f"bundled vehicle name or TOML path (default: {DEFAULT_VEHICLE})",
    )
    p.add_argument("-o", "--out-dir", type=output_dir, required=True, help="output folder")
    p.add_argument(
        "--overwrite", action="store_true", help="replace recordings of the same names in -o"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    # the old name, kept so existing scripts still run
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(func=run_import_csv)


def run_import_csv(args: argparse.Namespace) -> int:
    """Run the import; print the report. 0: every run imported, 1: some runs skipped."""
    report = import_csv(
        args.src_dir,
        layout=args.layout,
        vehicle=args.vehicle,
        out_dir=args.out_dir,
        progress=not args.quiet,
        overwrite=args.overwrite,
    )
    if getattr(args, "silent", False) and report.runs and not report.skipped:
        # import --quiet: nothing on success but what went wrong on the way (stderr)
        for line in report.summary().splitlines()[1:]:
            print(f"tracksense import: warning: {line.strip()}", file=sys.stderr)
    else:
        print(report.summary())
    if not report.runs:
        raise TracksenseError(f"{args.src_dir}: no runs found")
    if report.skipped:  # the report above names each; stderr gets the one line
        first = report.skipped[0]
        raise TracksenseError(
            f"{len(report.skipped)} of {len(report.runs)} runs skipped, first "
            f"{first.label}/{first.run}: {first.skipped_reason}"
        )
    return 0
