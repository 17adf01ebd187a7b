"""CSV data sets: the layout schema, the checks and cleaning of one run, its recording.

A *layout* is a small TOML file (bundled: ``drivers/recording/layouts/<name>.toml``)
parsed into :class:`CsvLayout`: which file of a run holds which stream, which columns mean
what and in which unit, so that another CSV layout is a new description, not new code.
``tracksense import --format csv`` (``pipeline/import_csv.py``) finds the runs of a folder;
this module reads, checks and writes one run.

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

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from tracksense.config import VehicleConfig, build_dataclass
from tracksense.drivers.samples import ImuBlock, MotorBlock
from tracksense.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "DEFAULT_LAYOUT",
    "IMU_ROLES",
    "MOTOR_ROLES",
    "TIME_UNITS",
    "UNITS",
    "ColumnSpec",
    "CsvLayout",
    "RunReport",
    "SkipRun",
    "StreamLayout",
    "bundled_layouts",
    "clean_stream",
    "exact_time_ns",
    "load_layout",
    "motor_speeds",
    "parse_layout",
    "read_imu_csv",
    "read_table",
    "write_run",
]

DEFAULT_LAYOUT = "borealtc"
RUN_FIELD = "{run}"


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
    """A layout from a TOML path or a bundled name (``drivers/recording/layouts/<name>.toml``)."""
    path = Path(layout)
    if path.suffix != ".toml" and not path.exists():
        bundled = resources.files("tracksense.drivers.recording") / "layouts" / f"{layout}.toml"
        if not bundled.is_file():
            names = ", ".join(bundled_layouts())
            raise ConfigError(f"no CSV layout {str(layout)!r} (bundled: {names})")
        return parse_layout(bundled.read_text(encoding="utf-8"), f"<bundled {layout}.toml>")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read CSV layout: {err.strerror}") from err
    return parse_layout(text, str(path))


def bundled_layouts() -> list[str]:
    """Names of the CSV layouts shipped with tracksense."""
    folder = resources.files("tracksense.drivers.recording") / "layouts"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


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


class SkipRun(Exception):
    """A run cannot be imported; the message is the reason."""


# -- reading ---------------------------------------------------------------------------
def read_table(path: Path, stream: StreamLayout, delimiter: str) -> pd.DataFrame:
    import pandas as pd

    if not path.exists():
        raise SkipRun(f"{path.name}: missing")
    if path.stat().st_size == 0:
        raise SkipRun(f"{path.name}: empty file")
    wanted = [stream.time_column, *stream.columns]
    try:
        table = pd.read_csv(path, sep=delimiter, engine="pyarrow")
    except (ValueError, OSError) as err:  # EmptyDataError, ParserError, ArrowInvalid
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise SkipRun(f"{path.name}: unreadable CSV: {first}") from err
    missing = [c for c in wanted if c not in table.columns]
    if missing:
        raise SkipRun(f"{path.name}: missing column(s) {', '.join(missing)}")
    if len(table) == 0:
        raise SkipRun(f"{path.name}: no data rows")
    table = table[wanted]
    time = table[stream.time_column]
    unit_ns = TIME_UNITS[stream.time_unit]
    t = pd.to_numeric(time, errors="coerce").to_numpy(np.float64)
    if float(np.nanmax(np.abs(t), initial=0.0)) * unit_ns >= EXACT_NS:
        # float64 seconds since 1970 hold only ~0.2 us: the ns from the column's text,
        # read as Arrow strings (no Python objects), kept beside the table for clean_stream
        text = _time_text(path, stream.time_column, delimiter)
        if len(text) == len(table):
            table.attrs[_EXACT_ATTR] = _ExactTimes(exact_time_ns(text, unit_ns, t * unit_ns))
    return table


# Times at or over 2**53 ns are not exact in float64: parsed from their decimal text.
EXACT_NS = float(2**53)
_EXACT_ATTR = "tracksense_exact_t_ns"
_PLAIN = r"^(?P<sign>[+-]?)(?P<whole>\d{1,18})(?:\.(?P<frac>\d*))?$"


class _ExactTimes:
    """A table's exact int64 ns times in ``DataFrame.attrs``, shared (not deep-copied) by
    the frames pandas derives from it."""

    def __init__(self, t_ns: np.ndarray) -> None:
        self.t_ns = t_ns

    def __deepcopy__(self, memo: dict) -> _ExactTimes:
        return self


def _time_text(path: Path, column: str, delimiter: str) -> Any:
    """The time column of a CSV as an Arrow string array."""
    import pyarrow as pa
    from pyarrow import csv

    table = csv.read_csv(
        path,
        parse_options=csv.ParseOptions(delimiter=delimiter),
        convert_options=csv.ConvertOptions(
            include_columns=[column], column_types={column: pa.string()}
        ),
    )
    return table.column(column)


def exact_time_ns(text: Any, unit_ns: float, approx_ns: np.ndarray | None = None) -> np.ndarray:
    """Decimal times (text: an Arrow string array or a pandas Series) times ``unit_ns``, in
    int64 ns: plain decimals exact to the ns however large (integer and fraction digits
    apart, in Arrow compute and int64), other forms (exponents) ``approx_ns`` (float64
    ns, computed from the text if not given); what does not parse gives 0 (the caller has
    dropped non-finite times)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    if not isinstance(text, pa.Array | pa.ChunkedArray):
        text = pa.array(np.asarray(text, dtype=object).astype(str), type=pa.string())
    s = pc.utf8_trim_whitespace(text)
    if approx_ns is None:
        number = r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$"
        valid = pc.match_substring_regex(s, number)
        approx = pc.cast(pc.if_else(valid, s, pa.scalar(None, pa.string())), pa.float64())
        approx_ns = approx.to_numpy(zero_copy_only=False) * unit_ns
    approx_ns = np.where(np.isfinite(approx_ns), np.rint(approx_ns), 0.0)
    out = approx_ns.astype(np.int64)
    digits = round(np.log10(unit_ns))
    if unit_ns != 10.0**digits:
        return out  # not a power of ten: float64 is all there is
    parts = pc.extract_regex(s, _PLAIN)
    plain = pc.fill_null(pc.is_valid(parts), False).to_numpy(zero_copy_only=False)
    if not plain.any():
        return out
    parts = pc.filter(parts, plain)
    whole = pc.cast(pc.struct_field(parts, "whole"), pa.int64()).to_numpy(zero_copy_only=False)
    # the fraction's first digits+1 digits: ns and a rounding digit
    frac = pc.utf8_slice_codeunits(
        pc.utf8_rpad(pc.struct_field(parts, "frac"), digits + 1, "0"), 0, digits + 1
    )
    frac_ns = (pc.cast(frac, pa.int64()).to_numpy(zero_copy_only=False) + 5) // 10
    ns = whole * np.int64(10**digits) + frac_ns
    neg = pc.equal(pc.struct_field(parts, "sign"), "-").to_numpy(zero_copy_only=False)
    out[plain] = np.where(neg, -ns, ns)
    return out


def clean_stream(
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
    # an infinite reading is no measurement: NaN, as the non-numeric ones (counted, said)
    inf = np.isinf(values.to_numpy())
    n_inf = int((inf & ~bad_t[:, None]).sum())
    report.count(f"{prefix}_infinite", n_inf, f"{name}: {n_inf} infinite value(s) read as NaN")
    if inf.any():
        values = values.mask(inf)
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
        raise SkipRun(f"{name}: no usable rows")
    exact = table.attrs.get(_EXACT_ATTR)
    if isinstance(exact, _ExactTimes):  # large times: read_table parsed them from the text
        t_ns = layout.epoch_ns + exact.t_ns[keep]
    else:
        t_ns = layout.epoch_ns + np.rint(t * TIME_UNITS[stream.time_unit]).astype(np.int64)
    if t_ns.min() < 0:
        raise SkipRun(f"{name}: negative time {t.min()!r} {stream.time_unit} before the epoch")
    dt = np.diff(t_ns)
    backwards = int((dt < 0).sum())
    if backwards:
        if backwards > max(1.0, layout.max_unsorted_fraction * len(dt)):
            raise SkipRun(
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


def motor_speeds(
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


def read_imu_csv(path: str | Path, layout: CsvLayout, report: RunReport) -> ImuBlock:
    """The IMU stream of one CSV file, as the layout's ``[imu]`` describes it."""
    p = Path(path)
    table = read_table(p, layout.imu, layout.delimiter)
    t_imu, imu = clean_stream(table, layout.imu, layout, p.name, "imu", report)
    acc = np.column_stack([imu["ax"], imu["ay"], imu["az"]])
    gyro = np.column_stack([imu["gx"], imu["gy"], imu["gz"]])
    return ImuBlock(t_ns=t_imu, acc=acc, gyro=gyro)


def _common_span(
    imu: ImuBlock,
    t_mot: np.ndarray,
    mot: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    files: tuple[Path, Path],
    report: RunReport,
) -> tuple[ImuBlock, np.ndarray, dict[str, np.ndarray]]:
    """The two streams over their common time span, as import from a CAN log keeps them:
    files that do not overlap are not on one clock (the run is skipped); time one stream
    covers alone, more than one window (``features.window_s``) beyond the other, is left
    out and said (its windows would have one stream only)."""
    a0, a1 = int(imu.t_ns[0]), int(imu.t_ns[-1])
    b0, b1 = int(t_mot[0]), int(t_mot[-1])
    spans = (
        f"{files[0].name} ({a0 / 1e9:.3f}-{a1 / 1e9:.3f} s) and {files[1].name} "
        f"({b0 / 1e9:.3f}-{b1 / 1e9:.3f} s)"
    )
    if a1 < b0 or b1 < a0:
        raise SkipRun(f"{spans} do not overlap: not the same clock")
    margin = round(vehicle.features.window_s * 1e9)
    lo, hi = max(a0, b0) - margin, min(a1, b1) + margin
    keep_imu = (imu.t_ns >= lo) & (imu.t_ns <= hi)
    keep_mot = (t_mot >= lo) & (t_mot <= hi)
    if keep_imu.all() and keep_mot.all():
        return imu, t_mot, mot
    cut = [
        f"{dropped / 1e9:.1f} s of {name} alone"
        for name, t, keep in (("IMU", imu.t_ns, keep_imu), ("motor data", t_mot, keep_mot))
        if (dropped := int(t[-1] - t[0]) - int(t[keep][-1] - t[keep][0])) > 0
    ]
    report.issues.append(
        f"{spans} overlap in part: {', '.join(cut)} left out, their overlap imported"
    )
    trimmed = ImuBlock(t_ns=imu.t_ns[keep_imu], acc=imu.acc[keep_imu], gyro=imu.gyro[keep_imu])
    return trimmed, t_mot[keep_mot], {k: v[keep_mot] for k, v in mot.items()}


def write_run(
    report: RunReport,
    layout: CsvLayout,
    vehicle: VehicleConfig,
    out_path: Path,
    metadata: dict[str, str],
) -> None:
    """Read, check and write one run (its ``report.files``); the report says what happened."""
    from tracksense.drivers.recording import csv_checks
    from tracksense.drivers.recording.blocks import ImportedRun, write_imported
    from tracksense.drivers.recording.segments import stream_end_ns

    imu_file, motor_file = report.files["imu"], report.files["motors"]
    imu = read_imu_csv(imu_file, layout, report)
    # unit mistakes against the vehicle file (csv_checks): before anything is written
    csv_checks.check_rate(
        imu.t_ns, layout.imu, vehicle, "imu_rate_hz", imu_file.name, "imu", report
    )
    csv_checks.check_imu(imu.acc, imu.gyro[:, 2], layout.imu, vehicle, imu_file.name, report)
    motor_table = read_table(motor_file, layout.motors, layout.delimiter)
    t_mot, mot = clean_stream(motor_table, layout.motors, layout, motor_file.name, "motors", report)
    csv_checks.check_rate(
        t_mot, layout.motors, vehicle, "motor_rate_hz", motor_file.name, "motors", report
    )
    imu, t_mot, mot = _common_span(imu, t_mot, mot, vehicle, (imu_file, motor_file), report)
    speeds = motor_speeds(mot, layout.motors, vehicle.drivetrain.sprocket_radius_m)
    track = {side: speeds[f"track_speed_{side}"] for side in ("left", "right")}
    csv_checks.check_motors(mot, track, layout.motors, vehicle, motor_file.name, report)
    motors = MotorBlock(
        t_ns=t_mot,
        current_left=mot["current_left"],
        current_right=mot["current_right"],
        voltage=mot.get("voltage", np.full(len(t_mot), np.nan)),
        **speeds,
    )
    if report.issues:
        metadata = {**metadata, "import_issues": "; ".join(report.issues)}
    run = ImportedRun(imu=imu, motors=motors, metadata=metadata)
    write_imported(run, out_path, vehicle=vehicle, label=report.label, block_s=layout.block_s)
    report.output = out_path
    report.n_imu, report.n_motors = len(imu), len(t_mot)
    start = min(imu.t_ns[0], t_mot[0])
    # the duration inspect, label and read_recording quote (segments.stream_end_ns)
    ends = [stream_end_ns(int(t[0]), int(t[-1]), len(t)) for t in (imu.t_ns, t_mot)]
    report.duration_s = float(max(ends) - start) / 1e9
