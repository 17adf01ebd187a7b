"""Import folders of per-run CSV files as labelled tracksense recordings (MCAP).

The source folder holds one folder per terrain class; each class folder holds, per run, one
IMU CSV and one motor CSV (BorealTC: ``imu_NN.csv`` and ``pro_NN.csv``). Each complete run
becomes ``<label>_<run>.mcap`` in the output folder, labelled with the class folder name.

Which columns mean what, and in which unit, comes from a *layout*: a small TOML file
(bundled: ``pipeline/layouts/<name>.toml``) parsed into :class:`CsvLayout`, so that another
CSV layout is a new description, not new code.

Bad input is reported, never silently repaired:

- a run missing one of its two files, an empty or unreadable file, a missing column, a
  negative time, or too many out-of-order timestamps: the run is **skipped** and the reason
  is in the report;
- rows whose time is NaN/inf are **dropped** (they cannot be placed) and counted;
- rows with NaN (or non-numeric) values are **kept as NaN** (``nan_policy = "keep"``; the
  feature extractor flags the windows they fall in) or dropped (``"drop"``), and counted;
- a few out-of-order timestamps (at most ``max_unsorted_fraction`` of the time steps, and
  one backward step is always tolerated) are stable-sorted and counted; more skip the run.
  Repeated timestamps are kept and counted.

Time: ``t_ns = epoch_ns + round(t * unit)`` with the layout's ``epoch_ns`` (BorealTC: 0, so
a recording starts at t = 0 ns: the CSVs carry no wall-clock time).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import re
import time
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from tracksense.config import VehicleConfig, build_dataclass, load_vehicle_config
from tracksense.errors import ConfigError, TracksenseError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "ColumnSpec",
    "CsvLayout",
    "ImportReport",
    "RunReport",
    "StreamLayout",
    "add_import_csv_parser",
    "import_csv",
    "load_layout",
    "run_import_csv",
]

DEFAULT_LAYOUT = "borealtc"
DEFAULT_VEHICLE = "husky"
RUN_FIELD = "{run}"
IMPORTER = "import_csv"
STANDARD_GRAVITY = 9.80665  # m/s^2 per g (unit definition)

IMU_ROLES = ("ax", "ay", "az", "gx", "gy", "gz")
MOTOR_ROLES = ("current_left", "current_right", "speed_left", "speed_right")
OPTIONAL_MOTOR_ROLES = ("voltage",)

# role -> unit -> factor to SI. Speeds: "m/s" is a track/wheel surface speed, the angular
# units are sprocket/wheel speeds; the other is derived with the vehicle's sprocket radius.
_ACC = {"m/s^2": 1.0, "g": STANDARD_GRAVITY}
_GYRO = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
_CURRENT = {"A": 1.0, "mA": 1e-3}
_SPEED = {"m/s": 1.0, "rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi}
UNITS: dict[str, dict[str, float]] = {
    **dict.fromkeys(("ax", "ay", "az"), _ACC),
    **dict.fromkeys(("gx", "gy", "gz"), _GYRO),
    **dict.fromkeys(("current_left", "current_right"), _CURRENT),
    **dict.fromkeys(("speed_left", "speed_right"), _SPEED),
    "voltage": {"V": 1.0, "mV": 1e-3},
}
TIME_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}


def _nonzero(value: float) -> str | None:
    return None if value != 0 else "must not be 0"


def _positive(value: float) -> str | None:
    return None if value > 0 else "must be > 0"


def _fraction(value: float) -> str | None:
    return None if 0 <= value <= 1 else "must be in [0, 1]"


# -- layout ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ColumnSpec:
    """One CSV column: its role, unit and a scale factor applied before unit conversion."""

    role: str
    unit: str = ""  # "" = the SI unit of the role (m/s^2, rad/s, A, m/s, V)
    scale: float = field(default=1.0, metadata={"check": _nonzero})


@dataclass(frozen=True)
class StreamLayout:
    """One CSV file per run: its name pattern (with ``{run}``), time column and columns."""

    file: str
    time_column: str
    time_unit: Literal["s", "ms", "us", "ns"] = "s"
    columns: dict[str, ColumnSpec] = field(default_factory=dict)

    def role_columns(self) -> dict[str, str]:
        return {spec.role: name for name, spec in self.columns.items()}


@dataclass(frozen=True)
class CsvLayout:
    """How a folder of per-run CSV files maps onto tracksense streams."""

    name: str
    imu: StreamLayout
    motors: StreamLayout
    description: str = ""
    label_case: Literal["lower", "upper", "keep"] = "lower"
    delimiter: str = ","
    epoch_ns: int = 0
    block_s: float = field(default=0.1, metadata={"check": _positive})
    nan_policy: Literal["keep", "drop"] = "keep"
    max_unsorted_fraction: float = field(default=0.01, metadata={"check": _fraction})
    source: str = field(default="", compare=False)


def _check_stream(
    stream: StreamLayout,
    required: tuple[str, ...],
    optional: tuple[str, ...],
    where: str,
    prefix: str,
) -> None:
    if RUN_FIELD not in stream.file:
        raise ConfigError(f"{where}: {prefix}.file = {stream.file!r}: must contain {RUN_FIELD}")
    seen: dict[str, str] = {}
    for name, spec in stream.columns.items():
        key = f"{prefix}.columns.{name}"
        if spec.role not in required + optional:
            known = ", ".join(required + optional)
            raise ConfigError(f"{where}: {key}.role = {spec.role!r}: unknown role (known: {known})")
        if spec.role in seen:
            other = seen[spec.role]
            raise ConfigError(f"{where}: {key}: role {spec.role!r} already given to {other}")
        seen[spec.role] = name
        units = UNITS[spec.role]
        if spec.unit and spec.unit not in units:
            raise ConfigError(
                f"{where}: {key}.unit = {spec.unit!r}: must be one of {', '.join(units)}"
            )
    missing = [r for r in required if r not in seen]
    if missing:
        raise ConfigError(f"{where}: {prefix}.columns: no column for role(s) {', '.join(missing)}")


def parse_layout(text: str, where: str = "<string>") -> CsvLayout:
    """Parse and validate the TOML text of a CSV layout (one-line ConfigError on any fault)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err
    layout = build_dataclass(CsvLayout, data, where, prefix="", skip={"source"})
    _check_stream(layout.imu, IMU_ROLES, (), where, "imu")
    _check_stream(layout.motors, MOTOR_ROLES, OPTIONAL_MOTOR_ROLES, where, "motors")
    if layout.epoch_ns < 0:
        raise ConfigError(f"{where}: epoch_ns = {layout.epoch_ns}: must be >= 0")
    return dataclasses.replace(layout, source=where)


def load_layout(layout: str | Path = DEFAULT_LAYOUT) -> CsvLayout:
    """A layout from a TOML path or a bundled name (``pipeline/layouts/<name>.toml``)."""
    path = Path(layout)
    if path.suffix != ".toml" and not path.exists():
        folder = resources.files("tracksense.pipeline") / "layouts"
        bundled = folder / f"{layout}.toml"
        if not bundled.is_file():
            names = sorted(
                p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
            )
            raise ConfigError(f"no CSV layout {str(layout)!r} (bundled: {', '.join(names)})")
        return parse_layout(bundled.read_text(encoding="utf-8"), f"<bundled {layout}.toml>")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read CSV layout: {err.strerror}") from err
    return parse_layout(text, str(path))


# -- report ----------------------------------------------------------------------------
@dataclass
class RunReport:
    """What happened to one run. ``counts`` keys: ``<stream>_<what>`` (see ``issues``)."""

    label: str
    run: str
    files: dict[str, Path]
    output: Path | None = None
    skipped_reason: str = ""
    issues: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    n_imu: int = 0
    n_motors: int = 0
    duration_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.output is not None

    def count(self, key: str, n: int, message: str) -> None:
        if n:
            self.counts[key] = self.counts.get(key, 0) + n
            self.issues.append(message)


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


class _SkipRun(Exception):
    """A run cannot be imported; the message is the reason."""


# -- reading ---------------------------------------------------------------------------
def _read_table(path: Path, stream: StreamLayout, delimiter: str) -> pd.DataFrame:
    import pandas as pd

    if not path.exists():
        raise _SkipRun(f"{path.name}: missing")
    if path.stat().st_size == 0:
        raise _SkipRun(f"{path.name}: empty file")
    wanted = [stream.time_column, *stream.columns]
    try:
        table = pd.read_csv(path, sep=delimiter, engine="pyarrow")
    except (ValueError, OSError) as err:  # EmptyDataError, ParserError, ArrowInvalid
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise _SkipRun(f"{path.name}: unreadable CSV: {first}") from err
    missing = [c for c in wanted if c not in table.columns]
    if missing:
        raise _SkipRun(f"{path.name}: missing column(s) {', '.join(missing)}")
    if len(table) == 0:
        raise _SkipRun(f"{path.name}: no data rows")
    return table[wanted]


def _clean_stream(
    table: pd.DataFrame,
    stream: StreamLayout,
    layout: CsvLayout,
    name: str,
    prefix: str,
    report: RunReport,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time in int ns and role columns in SI units, after the checks of the module doc."""
    import pandas as pd

    numeric = table.apply(pd.to_numeric, errors="coerce").astype(np.float64)
    bad_text = int((numeric.isna() & table.notna()).to_numpy().sum())
    report.count(
        f"{prefix}_non_numeric", bad_text, f"{name}: {bad_text} non-numeric value(s) read as NaN"
    )
    t = numeric[stream.time_column].to_numpy()
    bad_t = ~np.isfinite(t)
    report.count(
        f"{prefix}_dropped_rows",
        int(bad_t.sum()),
        f"{name}: {int(bad_t.sum())} row(s) without a finite time dropped",
    )
    values = numeric.drop(columns=stream.time_column)
    nan_rows = values.isna().any(axis=1).to_numpy() & ~bad_t
    n_nan = int(nan_rows.sum())
    keep = ~bad_t
    if layout.nan_policy == "drop":
        keep &= ~nan_rows
        report.count(f"{prefix}_dropped_rows", n_nan, f"{name}: {n_nan} row(s) with NaN dropped")
    else:
        report.count(
            f"{prefix}_nan_rows",
            n_nan,
            f"{name}: {n_nan} row(s) with NaN kept as NaN (windows get flagged)",
        )
    t, values = t[keep], values[keep]
    if len(t) == 0:
        raise _SkipRun(f"{name}: no usable rows")
    t_ns = layout.epoch_ns + np.rint(t * TIME_UNITS[stream.time_unit]).astype(np.int64)
    if t_ns.min() < 0:
        raise _SkipRun(f"{name}: negative time {t.min()!r} {stream.time_unit} before the epoch")
    dt = np.diff(t_ns)
    backwards = int((dt < 0).sum())
    if backwards:
        if backwards > max(1.0, layout.max_unsorted_fraction * len(dt)):
            raise _SkipRun(
                f"{name}: {backwards} of {len(dt)} timestamps go backwards "
                f"(more than max_unsorted_fraction = {layout.max_unsorted_fraction})"
            )
        order = np.argsort(t_ns, kind="stable")
        t_ns, values = t_ns[order], values.iloc[order]
        report.count(
            f"{prefix}_unsorted",
            backwards,
            f"{name}: {backwards} timestamp(s) out of order, rows sorted by time",
        )
        dt = np.diff(t_ns)
    repeats = int((dt == 0).sum())
    report.count(
        f"{prefix}_repeated_times", repeats, f"{name}: {repeats} repeated timestamp(s) kept"
    )
    out: dict[str, np.ndarray] = {}
    for column, spec in stream.columns.items():
        unit = spec.unit or next(iter(UNITS[spec.role]))
        out[spec.role] = values[column].to_numpy(np.float64) * spec.scale * UNITS[spec.role][unit]
    return t_ns, out


def _block_slices(t_ns: np.ndarray, block_ns: int) -> list[slice]:
    """Consecutive slices of sorted ``t_ns``, each spanning less than ``block_ns``."""
    index = (t_ns - t_ns[0]) // block_ns
    cuts = np.flatnonzero(np.diff(index)) + 1
    edges = [0, *cuts.tolist(), len(t_ns)]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


def _motor_speeds(
    role_values: dict[str, np.ndarray], motors: StreamLayout, radius_m: float
) -> dict[str, np.ndarray]:
    """Track (m/s) and sprocket (rad/s) speeds from whichever the CSV carries."""
    units = {spec.role: spec.unit or "m/s" for spec in motors.columns.values()}
    out = {}
    for side in ("left", "right"):
        v = role_values[f"speed_{side}"]
        if units[f"speed_{side}"] == "m/s":
            out[f"track_speed_{side}"], out[f"sprocket_speed_{side}"] = v, v / radius_m  # w = v/r
        else:
            out[f"track_speed_{side}"], out[f"sprocket_speed_{side}"] = v * radius_m, v  # v = w r
    return out


def _write_run(
    report: RunReport,
    layout: CsvLayout,
    vehicle: VehicleConfig,
    out_path: Path,
    metadata: dict[str, str],
) -> None:
    from tracksense.drivers.recording.writer import RecordingWriter
    from tracksense.drivers.samples import ImuBlock, MotorBlock

    imu_file, motor_file = report.files["imu"], report.files["motors"]
    imu_table = _read_table(imu_file, layout.imu, layout.delimiter)
    motor_table = _read_table(motor_file, layout.motors, layout.delimiter)
    t_imu, imu = _clean_stream(imu_table, layout.imu, layout, imu_file.name, "imu", report)
    t_mot, mot = _clean_stream(
        motor_table, layout.motors, layout, motor_file.name, "motors", report
    )
    speeds = _motor_speeds(mot, layout.motors, vehicle.drivetrain.sprocket_radius_m)
    nan = np.full(len(t_mot), np.nan)
    acc = np.column_stack([imu["ax"], imu["ay"], imu["az"]])
    gyro = np.column_stack([imu["gx"], imu["gy"], imu["gz"]])
    block_ns = round(layout.block_s * 1e9)
    blocks: list[tuple[int, int, ImuBlock | MotorBlock]] = []
    for s in _block_slices(t_imu, block_ns):
        blocks.append((int(t_imu[s.start]), 0, ImuBlock(t_ns=t_imu[s], acc=acc[s], gyro=gyro[s])))
    for s in _block_slices(t_mot, block_ns):
        blocks.append(
            (
                int(t_mot[s.start]),
                1,
                MotorBlock(
                    t_ns=t_mot[s],
                    current_left=mot["current_left"][s],
                    current_right=mot["current_right"][s],
                    sprocket_speed_left=speeds["sprocket_speed_left"][s],
                    sprocket_speed_right=speeds["sprocket_speed_right"][s],
                    track_speed_left=speeds["track_speed_left"][s],
                    track_speed_right=speeds["track_speed_right"][s],
                    voltage=mot.get("voltage", nan)[s],
                ),
            )
        )
    blocks.sort(key=lambda b: (b[0], b[1]))  # interleave streams in time order
    if report.issues:
        metadata = {**metadata, "import_issues": "; ".join(report.issues)}
    tmp = out_path.with_name(out_path.name + ".part")
    try:
        with RecordingWriter(tmp, vehicle=vehicle, label=report.label, metadata=metadata) as w:
            for _, _, block in blocks:
                if isinstance(block, ImuBlock):
                    w.write_imu_block(block)
                else:
                    w.write_motor_block(block)
        tmp.replace(out_path)  # no half-written recording under the final name
    finally:
        tmp.unlink(missing_ok=True)
    report.output = out_path
    report.n_imu, report.n_motors = len(t_imu), len(t_mot)
    start = min(t_imu[0], t_mot[0])
    report.duration_s = float(max(t_imu[-1], t_mot[-1]) - start) / 1e9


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
                if m and f.is_file():
                    found[kind].add(m["run"])
        ids = sorted(found["imu"] | found["motors"])
        if not ids:
            report.issues.append(f"{folder.name}/: no file matches {' or '.join(files.values())}")
        label = _label(folder.name, layout.label_case)
        for run in ids:
            paths = {k: folder / f.replace(RUN_FIELD, run) for k, f in files.items()}
            runs.append(RunReport(label=label, run=run, files=paths))
    return runs


def import_csv(
    src_dir: str | Path,
    *,
    layout: str | Path | CsvLayout = DEFAULT_LAYOUT,
    vehicle: str | Path | VehicleConfig = DEFAULT_VEHICLE,
    out_dir: str | Path,
    progress: bool = True,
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
        Created if needed; existing recordings of the same name are replaced.
    progress : bool
        Show a tqdm progress bar over the runs.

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
    out.mkdir(parents=True, exist_ok=True)
    report = ImportReport(src_dir=src, out_dir=out)
    report.runs = _discover(src, lay, report)
    taken: set[str] = set()
    for run in tqdm(report.runs, desc="import-csv", unit="run", disable=not progress):
        name = f"{run.label}_{run.run}.mcap"
        rel = [f"{p.parent.name}/{p.name}" for p in run.files.values()]
        try:
            if name in taken:
                raise _SkipRun(f"{name} already written by another class folder")
            missing = [p.name for p in run.files.values() if not p.exists()]
            if missing:
                raise _SkipRun(f"{', '.join(missing)} missing")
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
            _write_run(run, lay, config, out / name, metadata)
            taken.add(name)
        except _SkipRun as skip:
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
    )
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
