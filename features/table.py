"""The feature-table column contract: names, order, units, its validation, and the
extraction settings a table carries (:class:`TableSettings`).

One row per window. The first columns (``CONTRACT_COLUMNS[:20]``) are the public core the
classifiers and reports rely on; further features follow in a fixed order. Units:
currents A, speeds m/s, angles rad, rates rad/s, accelerations m/s^2, PSD levels dB re
unit^2/Hz, band powers dB re unit^2, equivalent track m (variance m^2), mu_R dimensionless.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.class_labels import label_problem
from tracksense.errors import FeatureError
from tracksense.features.currents import CURRENT_STATS
from tracksense.features.labels import LABEL_COLUMNS

__all__ = [
    "ACC_BANDS_HZ",
    "CONTRACT_COLUMNS",
    "CORE_COLUMNS",
    "FEATURE_COLUMNS",
    "HARMONIC_ORDERS",
    "IMU_AXES",
    "IMU_BANDS_HZ",
    "META_COLUMNS",
    "PAPER_FEATURES",
    "SETTINGS_KEY",
    "TableSettings",
    "attach_settings",
    "band_column",
    "check_learnable",
    "merge_settings",
    "read_table_settings",
    "rows_to_frame",
    "settings_metadata",
    "statistics_mismatch",
    "table_digest",
    "table_settings",
    "table_windowing",
    "validate_table",
]

# t_end - t_start of windows of one length agree to this share (the models' own tolerance)
WINDOW_TOLERANCE = 0.02

HARMONIC_ORDERS = (1, 3, 5, 7)
IMU_AXES = ("ax", "ay", "az", "gx", "gy", "gz")
# Bands of the vertical acceleration [Hz]: around the track-pitch harmonics (10, 30, 50,
# 70 Hz at 0.75 m/s) and between them. A band above Nyquist is NaN.
ACC_BANDS_HZ: tuple[tuple[float, float], ...] = (
    (0.5, 5.0),
    (5.0, 15.0),
    (15.0, 25.0),
    (25.0, 35.0),
    (35.0, 45.0),
    (45.0, 55.0),
    (55.0, 65.0),
    (65.0, 75.0),
    (75.0, 100.0),
    (100.0, 200.0),
)
# Octave-like bands for every IMU axis [Hz].
IMU_BANDS_HZ: tuple[tuple[float, float], ...] = (
    (0.5, 2.0),
    (2.0, 5.0),
    (5.0, 10.0),
    (10.0, 20.0),
    (20.0, 40.0),
    (40.0, 80.0),
    (80.0, 160.0),
)


def _fmt(x: float) -> str:
    return f"{x:g}".replace(".", "p")


def band_column(prefix: str, band: tuple[float, float]) -> str:
    """Column name of a band power, e.g. ``acc_bp_5_15_db`` or ``imu_gz_bp_0p5_2_db``."""
    return f"{prefix}_bp_{_fmt(band[0])}_{_fmt(band[1])}_db"


CORE_COLUMNS: tuple[str, ...] = (
    "recording",
    "label",
    "t_start",
    "t_end",
    "maneuver",
    "valid",
    "current_mean",
    "current_std",
    "current_psd_db",
    "equivalent_track",
    "equivalent_track_var",
    "mu_r",
    "acc_h1_hz",
    "acc_h1_db",
    "acc_h3_hz",
    "acc_h3_db",
    "acc_h5_hz",
    "acc_h5_db",
    "acc_h7_hz",
    "acc_h7_db",
)

_EXTRA_FEATURES: tuple[str, ...] = (
    "speed_mean",
    "yaw_rate_mean",
    "yaw_rate_abs_mean",
    "dv_mean",
    "pitch_mean",
    "roll_mean",
    "acc_x_mean",
    # the current statistics not already in the core columns, in their own order
    *(c for c in CURRENT_STATS if c not in CORE_COLUMNS),
    "turning_fraction",
    "straight_fraction",
    "acc_z_std",
    *(f"{a}_std" for a in IMU_AXES if a != "az"),
    *(band_column("acc", b) for b in ACC_BANDS_HZ),
    *(band_column(f"imu_{a}", b) for a in IMU_AXES for b in IMU_BANDS_HZ),
    # Normalised for how hard the vehicle moves (see window_features._normalised): per unit of
    # "motion" |v| + |w_z| B/2 + v0 [m/s], so runs driven at other speeds compare.
    "current_per_speed",
    "current_per_motion",
    "acc_z_std_per_motion",
    "gz_std_per_motion",
    *(f"{band_column('imu_az', b)}_per_motion" for b in IMU_BANDS_HZ),
)

# Bookkeeping columns after the features: sample counts and why features are NaN.
_TAIL_COLUMNS: tuple[str, ...] = ("n_imu", "n_motor", "invalid_reason", "nan_reasons")

CONTRACT_COLUMNS: tuple[str, ...] = (*CORE_COLUMNS, *_EXTRA_FEATURES, *_TAIL_COLUMNS)
META_COLUMNS: tuple[str, ...] = (
    "recording",
    "label",
    "t_start",
    "t_end",
    "maneuver",
    "valid",
    *_TAIL_COLUMNS,
    *LABEL_COLUMNS,  # set from the label messages (features.labels), never features
)
# Numeric features a classifier may use (everything except bookkeeping and times).
FEATURE_COLUMNS: tuple[str, ...] = tuple(c for c in CONTRACT_COLUMNS if c not in META_COLUMNS)
PAPER_FEATURES: tuple[str, ...] = (
    "equivalent_track",
    "current_mean",
    "acc_h1_db",
    "current_psd_db",
)

_STRING_COLUMNS = ("recording", "label", "maneuver", "invalid_reason", "nan_reasons")


def rows_to_frame(rows: Iterable[Mapping[str, Any]] | Mapping[str, Sequence[Any]]) -> Any:
    """Build a feature table (``pandas.DataFrame``) in contract order.

    Parameters
    ----------
    rows : iterable of mappings, or a mapping of columns
        Window rows as produced by the extractor, or a column dict.

    Returns
    -------
    pandas.DataFrame
        Columns exactly :data:`CONTRACT_COLUMNS` (an empty frame keeps them with their dtypes).
    """
    import pandas as pd

    if isinstance(rows, Mapping):
        frame = pd.DataFrame({c: rows[c] for c in CONTRACT_COLUMNS})
    else:
        frame = pd.DataFrame(list(rows), columns=list(CONTRACT_COLUMNS))
    for c in _STRING_COLUMNS:
        frame[c] = frame[c].astype(object)
    frame["valid"] = frame["valid"].astype(bool)
    for c in ("n_imu", "n_motor"):
        frame[c] = frame[c].astype(np.int64)
    for c in (*FEATURE_COLUMNS, "t_start", "t_end"):
        frame[c] = frame[c].astype(float)
    return frame


def validate_table(df: Any) -> None:
    """Check that a feature table has every contract column.

    Raises
    ------
    FeatureError
        One line naming the missing columns (or saying the input is not a table).
    """
    columns = getattr(df, "columns", None)
    if columns is None:
        raise FeatureError(f"feature table expected, got {type(df).__name__}")
    present = set(columns)
    missing = [c for c in CONTRACT_COLUMNS if c not in present]
    if missing:
        raise FeatureError(f"feature table is missing columns: {', '.join(missing)}")


def check_learnable(table: Any, label_column: str = "label") -> None:
    """Refuse a feature table no classifier can learn from (or be scored on), in one line.

    Every column that is not bookkeeping (:data:`META_COLUMNS`) is a feature. Refused: no
    feature column; a feature column that is not numeric (a string feature would be left
    out of the fit without a word); an infinite value (no measurement is infinite: inf is
    invalid input, where NaN marks a feature the window could not compute); no finite
    feature value at all; fewer than two classes.

    Parameters
    ----------
    table : pandas.DataFrame
        Labelled windows (valid ones: what a model would be fitted on).
    label_column : str
        Name of the class column.

    Raises
    ------
    FeatureError
        One line naming the problem (and the offending columns).
    """
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    # bookkeeping the fit reads: window times [s] are numbers, validity is true/false
    for c in ("t_start", "t_end"):
        if c in table.columns and not is_numeric_dtype(table[c].dtype):
            raise FeatureError(f"feature table column {c} is not numeric (window times in s)")
    if "valid" in table.columns and not is_bool_dtype(table["valid"].dtype):
        raise FeatureError("feature table column valid is not true/false")
    columns = [c for c in table.columns if str(c) not in META_COLUMNS and c != label_column]
    if not columns:
        raise FeatureError("feature table has no feature column (only bookkeeping columns)")
    text = [str(c) for c in columns if not is_numeric_dtype(table[c].dtype)]
    if text:
        example = table[text[0]].dropna()
        shown = f" (e.g. {str(example.iloc[0])[:20]!r})" if len(example) else ""
        raise FeatureError(
            f"feature column(s) not numeric: {_first(text)}{shown}; a feature is a number"
        )
    numeric = [c for c in columns if not is_bool_dtype(table[c].dtype)]
    if not numeric:
        raise FeatureError("feature table has no numeric feature column")
    values = table[numeric].to_numpy(dtype=np.float64)
    infinite = np.isinf(values)
    if infinite.any():
        bad = [str(c) for c, hit in zip(numeric, infinite.any(axis=0), strict=True) if hit]
        raise FeatureError(
            f"feature column(s) with infinite values in {int(infinite.any(axis=1).sum())} "
            f"window(s): {_first(bad)}; inf is not a measurement (NaN marks a missing one)"
        )
    if not np.isfinite(values).any():
        raise FeatureError(
            f"no usable feature: all {len(numeric)} feature columns are NaN in every window"
        )
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        spread = np.nanmax(values, axis=0) > np.nanmin(values, axis=0)
    if not spread.any():
        raise FeatureError(
            f"no usable feature: every one of the {len(numeric)} feature columns holds one "
            f"value (or NaN) in all {len(table)} windows; nothing tells the classes apart"
        )
    _check_duplicates(table)
    labels = table[label_column].astype(str)
    classes = sorted(set(labels))
    for c in classes:
        problem = label_problem(c)
        if problem is not None:
            n = int((labels == c).sum())
            raise FeatureError(f"feature table label {c!r} ({n} windows) {problem}")
    folded: dict[str, list[str]] = {}
    for c in classes:
        folded.setdefault(c.casefold(), []).append(c)
    for same in folded.values():
        if len(same) > 1:
            counts = ", ".join(f"{c!r} ({int((labels == c).sum())} windows)" for c in same)
            raise FeatureError(
                f"feature table labels {counts} differ only in case: one terrain would be "
                "learnt as separate classes; give them one spelling"
            )
    if len(classes) < 2:
        shown = repr(classes[0]) if classes else "none"
        raise FeatureError(
            f"feature table has a single class ({shown}): a classifier needs >= 2 classes"
        )


def _check_duplicates(table: Any) -> None:
    """Refuse windows listed twice (every column the same: recording, times, features): a
    table joined with itself would weigh them double, and under ``--cv window`` a copy
    would sit in the test fold of the window it was trained on."""
    if "t_start" not in table.columns:
        return
    dup = table.duplicated(keep="first").to_numpy()
    if dup.any():
        first = table[dup].iloc[0]
        run = f"{str(first['recording'])!r} " if "recording" in table.columns else ""
        raise FeatureError(
            f"feature table lists {int(dup.sum())} window(s) twice (every column the same; "
            f"e.g. {run}at {float(first['t_start']):g} s): a table joined with itself? "
            "drop the repeats (pandas drop_duplicates)"
        )


def _first(names: Sequence[str], n: int = 3) -> str:
    more = f" (and {len(names) - n} more)" if len(names) > n else ""
    return ", ".join(names[:n]) + more


# -- settings that travel with the table ---------------------------------------------------
# Parquet schema-metadata key (one JSON object) and DataFrame.attrs key of the settings.
SETTINGS_KEY = "tracksense"
_SETTINGS_FORMAT = 1


@dataclass(frozen=True)
class TableSettings:
    """How a feature table was extracted: what a model trained on it must be fed.

    Written by ``tracksense extract`` into the Parquet file's schema metadata (key
    :data:`SETTINGS_KEY`), copied by ``train`` into the model file, read by live and evaluate.

    Attributes
    ----------
    window_s, hop_s : float
        Window length and hop [s] (PSD levels and band powers depend on the length).
    context_windows : int
        Causal context length k of the ``ctx_`` columns (0: none).
    vehicle : str
        Vehicle name(s) of the config(s) the recordings were extracted with.
    config_digest : str
        sha256 prefix of the vehicle TOML (comma-separated when recordings differ).
    version : str
        tracksense version that extracted the table.
    imu_statistics_hz, current_statistics_hz : float or None
        Upper edges [Hz] of the bands the IMU and current statistics were taken in
        (:meth:`~tracksense.config.VehicleConfig.statistics_hz`): live must take them in
        the same bands. None: a table extracted before they were (over all samples).
    vehicle_toml : str
        The TOML text of the vehicle config (its digest is ``config_digest``) when every
        recording was extracted with the same one; "" when they differ, or in a table
        written before it was carried. ``train``/``evaluate`` take the vehicle from it.
    """

    window_s: float
    hop_s: float
    context_windows: int
    vehicle: str = ""
    config_digest: str = ""
    version: str = ""
    imu_statistics_hz: float | None = None
    current_statistics_hz: float | None = None
    vehicle_toml: str = field(default="", compare=False, repr=False)

    @classmethod
    def of_extraction(
        cls, config: Any, window_s: float | None = None, hop_s: float | None = None
    ) -> TableSettings:
        """The settings of an extraction with vehicle ``config`` (window/hop overrides)."""
        from tracksense._version import __version__

        imu_hz, current_hz = config.statistics_hz()
        return cls(
            window_s=float(window_s if window_s is not None else config.features.window_s),
            hop_s=float(hop_s if hop_s is not None else config.features.hop_s),
            context_windows=int(config.features.context_windows),
            vehicle=str(config.name),
            config_digest=str(config.digest),
            version=__version__,
            imu_statistics_hz=imu_hz,
            current_statistics_hz=current_hz,
            vehicle_toml=str(getattr(config, "toml_text", "")),
        )

    @classmethod
    def from_dict(cls, data: Any, where: str = "feature table") -> TableSettings:
        """Parse :meth:`to_dict` output; FeatureError (one line) when malformed."""
        if not isinstance(data, Mapping):
            raise FeatureError(f"{where}: tracksense settings must be an object")
        try:
            out = cls(
                window_s=float(data["window_s"]),
                hop_s=float(data["hop_s"]),
                context_windows=int(data["context_windows"]),
                vehicle=str(data.get("vehicle", "")),
                config_digest=str(data.get("config_digest", "")),
                version=str(data.get("version", "")),
                imu_statistics_hz=_band(data.get("imu_statistics_hz")),
                current_statistics_hz=_band(data.get("current_statistics_hz")),
                vehicle_toml=data.get("vehicle_toml", ""),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise FeatureError(f"{where}: malformed tracksense settings: {err}") from err
        for key in ("imu_statistics_hz", "current_statistics_hz"):
            value = getattr(out, key)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise FeatureError(f"{where}: settings {key} must be > 0 Hz, not {value}")
        if not (math.isfinite(out.window_s) and out.window_s > 0):
            raise FeatureError(f"{where}: settings window_s must be > 0, not {out.window_s}")
        if not (math.isfinite(out.hop_s) and out.hop_s > 0):
            raise FeatureError(f"{where}: settings hop_s must be > 0, not {out.hop_s}")
        if out.context_windows < 0:
            raise FeatureError(f"{where}: settings context_windows must be >= 0")
        if not isinstance(out.vehicle_toml, str):
            raise FeatureError(f"{where}: settings vehicle_toml must be TOML text")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"format": _SETTINGS_FORMAT, **asdict(self)}

    def statistics(self) -> tuple[float | None, float | None]:
        """The IMU and current statistics bands [Hz] (None: over all samples)."""
        return self.imu_statistics_hz, self.current_statistics_hz

    def windowing(self) -> dict[str, float | int]:
        """``window_s``, ``hop_s`` and ``context_windows``: the model file's windowing."""
        return {
            "window_s": self.window_s,
            "hop_s": self.hop_s,
            "context_windows": self.context_windows,
        }


def merge_settings(
    settings: Sequence[TableSettings | None], names: Sequence[str] = ()
) -> TableSettings | None:
    """One table's settings from those of its recordings (None if one has none).

    Raises
    ------
    FeatureError
        Recordings windowed differently: one table holds one window length, hop and
        context (the features mean something else at another length).
    """
    if not settings or any(s is None for s in settings):
        return None
    known = [s for s in settings if s is not None]
    first = known[0]
    for i, s in enumerate(known[1:], start=1):
        a = names[0] if names else "recording 1"
        b = names[i] if len(names) > i else f"recording {i + 1}"
        if s.windowing() != first.windowing():
            raise FeatureError(
                f"recordings windowed differently: {a} {_window_text(first)}, "
                f"{b} {_window_text(s)}; pass --window and --hop (and one vehicle config)"
            )
        if s.statistics() != first.statistics():
            # the statistics mean something else in another band
            raise FeatureError(
                f"recordings extracted with different statistics bands: {a} "
                f"{_band_text(first)}, {b} {_band_text(s)}; pass one vehicle config (--config)"
            )

    def joined(key: str) -> str:
        return ", ".join(dict.fromkeys(str(getattr(s, key)) for s in known))

    tomls = {s.vehicle_toml for s in known}

    return TableSettings(
        **first.windowing(),  # type: ignore[arg-type]
        vehicle=joined("vehicle"),
        config_digest=joined("config_digest"),
        version=first.version,
        imu_statistics_hz=first.imu_statistics_hz,
        current_statistics_hz=first.current_statistics_hz,
        vehicle_toml=first.vehicle_toml if len(tomls) == 1 else "",
    )


def statistics_mismatch(settings: TableSettings | None, config: Any) -> str | None:
    """Why features extracted with vehicle ``config`` are not those of a table (a model's
    training table) with ``settings``, in one line naming the keys; None when they are.

    They are not when the statistics bands differ, or when the table was extracted before
    the bands existed (its statistics are over all samples). ``settings`` None (a table
    without settings: CSV, or one built in memory) tells nothing and passes.
    """
    if settings is None:
        return None
    here = config.statistics_hz()
    if settings.statistics() == (None, None):
        return (
            "the model was trained on statistics over all samples (a table extracted before "
            f"features.imu_statistics_hz / current_statistics_hz; tracksense "
            f"{settings.version or '?'}): extract the table again and retrain"
        )
    if all(
        want is not None and math.isclose(want, got, rel_tol=1e-9)
        for want, got in zip(settings.statistics(), here, strict=True)
    ):
        return None
    return (
        f"the model was trained on statistics bands {_band_text(settings)}, vehicle "
        f"{config.name!r} has IMU {here[0]:g} Hz, currents {here[1]:g} Hz: set "
        "features.imu_statistics_hz and current_statistics_hz as in training"
    )


def _window_text(s: TableSettings) -> str:
    return f"{s.window_s:g} s / hop {s.hop_s:g} s / context {s.context_windows}"


def _band_text(s: TableSettings) -> str:
    def hz(v: float | None) -> str:
        return "all samples" if v is None else f"{v:g} Hz"

    return f"IMU {hz(s.imu_statistics_hz)}, currents {hz(s.current_statistics_hz)}"


def _band(value: Any) -> float | None:
    return None if value is None else float(value)


def settings_metadata(settings: TableSettings) -> dict[bytes, bytes]:
    """The Parquet schema-metadata entry of ``settings``."""
    return {SETTINGS_KEY.encode(): json.dumps(settings.to_dict()).encode()}


def read_table_settings(path: str | Path) -> TableSettings | None:
    """The settings stored in a Parquet feature table (its footer only); None when it has
    none (a CSV table, or one written before the settings were stored).

    Raises
    ------
    FeatureError
        The entry exists but is not valid settings.
    """
    p = Path(path)
    if p.suffix.lower() not in (".parquet", ".pq"):
        return None
    import pyarrow.parquet as pq

    meta = pq.read_schema(p).metadata or {}
    raw = meta.get(SETTINGS_KEY.encode())
    if raw is None:
        return None
    try:
        data = json.loads(raw)
    except ValueError as err:
        raise FeatureError(f"{p}: tracksense settings are not JSON: {err}") from err
    return TableSettings.from_dict(data, str(p))


def attach_settings(table: Any, settings: TableSettings | None) -> Any:
    """Store ``settings`` on the DataFrame (``attrs``: row selections keep them)."""
    if settings is None:
        table.attrs.pop(SETTINGS_KEY, None)
    else:
        table.attrs[SETTINGS_KEY] = settings.to_dict()
    return table


def table_settings(table: Any) -> TableSettings | None:
    """The settings a DataFrame carries (:func:`attach_settings`), or None.

    A FeatureError (one line) when its rows' windows (``t_end - t_start``) are not the
    settings' length: tables of two lengths concatenated keep the first one's settings."""
    data = getattr(table, "attrs", {}).get(SETTINGS_KEY)
    if data is None:
        return None
    settings = TableSettings.from_dict(data)
    if all(c in getattr(table, "columns", ()) for c in ("t_start", "t_end")):
        length = table["t_end"].to_numpy(dtype=float) - table["t_start"].to_numpy(dtype=float)
        # NaN times compare False: not a length to refuse
        if (np.abs(length - settings.window_s) > WINDOW_TOLERANCE * settings.window_s).any():
            ok = length[np.isfinite(length)]
            mixed = np.unique(np.round(ok, 3)).size > 1
            raise FeatureError(
                f"feature table {'mixes window lengths' if mixed else 'has windows of'} "
                f"(t_end - t_start: {_lengths_text(ok)}) but its extraction settings say "
                f"{settings.window_s:g} s windows: one table holds one window length "
                "(extract each length to its own table)"
            )
    return settings


def table_windowing(table: Any) -> dict[str, float] | None:
    """Window length, hop [s] and context length of a feature table.

    From the settings it carries (:func:`table_settings`; refused in one line when its
    rows' window lengths contradict them). A table without them (CSV, an
    older extract, one built in memory) falls back to inference from its rows: medians
    of ``t_end - t_start`` and of the steps of ``t_start`` within a recording, and the
    context length k that explains its ``ctx_`` columns
    (:func:`~tracksense.features.context.infer_context_windows`; absent if none does).
    None without window-time columns; a FeatureError (one line) when the inferred window
    lengths disagree (a table of several lengths concatenated).
    """
    settings = table_settings(table)
    if settings is not None:
        return settings.windowing()  # type: ignore[return-value]
    from tracksense.features.context import infer_context_windows

    if not all(c in getattr(table, "columns", ()) for c in ("t_start", "t_end")) or not len(table):
        return None
    length = (table["t_end"] - table["t_start"]).to_numpy(dtype=float)
    out: dict[str, Any] = {"window_s": _one_window_length(length)}
    if "recording" in table.columns:
        ordered = table.sort_values("t_start", kind="stable")
        steps = ordered.groupby("recording", sort=False)["t_start"].diff().to_numpy(dtype=float)
        steps = steps[np.isfinite(steps) & (steps > 0)]
        if steps.size:
            out["hop_s"] = float(np.median(steps))
    k = infer_context_windows(table)
    if k is not None:
        out["context_windows"] = k
    return out


def _one_window_length(length: np.ndarray) -> float:
    """The window length [s] of windows ``t_end - t_start``: their median, or a one-line
    error when they disagree beyond :data:`WINDOW_TOLERANCE` (tables of two window
    lengths concatenated: taken as the median, the others' features would mean another
    thing)."""
    ok = length[np.isfinite(length)]
    if not ok.size:
        return float("nan")
    median = float(np.median(ok))
    if np.all(np.abs(ok - median) <= WINDOW_TOLERANCE * abs(median)):
        return median
    raise FeatureError(
        f"feature table mixes window lengths (t_end - t_start: {_lengths_text(ok)}) "
        "and carries no extraction settings: one table holds one window length (extract "
        "each length to its own table)"
    )


def _lengths_text(length: np.ndarray) -> str:
    """'n windows of a s, m of b s' for the most frequent window lengths (finite) [s]."""
    values, counts = np.unique(np.round(length, 3), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    shown = [f"{counts[i]} of {values[i]:g} s" for i in order[:3]]
    shown[0] = shown[0].replace(" of ", " windows of ", 1)
    more = f" (and {len(values) - 3} more lengths)" if len(values) > 3 else ""
    return f"{', '.join(shown)}{more}"


def table_digest(table: Any) -> str:
    """sha256 of a feature table's content (values, column names and index)."""
    import pandas as pd

    h = hashlib.sha256()
    h.update(json.dumps([str(c) for c in table.columns]).encode())
    h.update(pd.util.hash_pandas_object(table, index=True).to_numpy().tobytes())
    return h.hexdigest()
