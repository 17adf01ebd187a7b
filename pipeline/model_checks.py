"""Whether a trained model fits this run: its features, windowing and statistics bands;
and the vehicle a model is trained with (:func:`training_vehicle`).

Each check raises a one-line :class:`~tracksense.errors.FeatureError` naming what differs
and how to fix it; the live loop and replay run them before the first sample.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from tracksense.config import VehicleConfig
from tracksense.errors import FeatureError, TracksenseError
from tracksense.features.context import PREFIX as CONTEXT_PREFIX
from tracksense.features.context import context_columns
from tracksense.features.table import FEATURE_COLUMNS, TableSettings, statistics_mismatch

__all__ = [
    "check_features",
    "check_model",
    "check_statistics",
    "check_windowing",
    "model_features",
    "table_config",
    "table_vehicle",
    "trained_vehicles",
    "training_vehicle",
    "uses_context",
]


def uses_context(features: Sequence[str]) -> bool:
    """Whether the model reads causal context columns (means over the last windows)."""
    return any(f.startswith(CONTEXT_PREFIX) for f in features)


def produced_features(config: VehicleConfig | None = None) -> set[str]:
    """The feature columns this config's extractor computes (None: any config's, causal
    context included)."""
    produced = set(FEATURE_COLUMNS)
    if config is None or config.features.context_windows > 0:
        produced |= set(context_columns(FEATURE_COLUMNS))
    return produced


def foreign_features_note(table: Any) -> str | None:
    """A note naming the numeric feature columns of ``table`` that no tracksense extraction
    computes (a column added or renamed by hand), or None: a model fitted on them works
    offline, but live and replay refuse it (they cannot compute its inputs)."""
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    from tracksense.features.labels import LABEL_COLUMNS
    from tracksense.features.table import META_COLUMNS

    known = produced_features() | set(META_COLUMNS) | set(LABEL_COLUMNS) | {"label"}
    foreign = [
        str(c)
        for c in table.columns
        if str(c) not in known
        and is_numeric_dtype(table[c].dtype)
        and not is_bool_dtype(table[c].dtype)
    ]
    if not foreign:
        return None
    more = f" (and {len(foreign) - 3} more)" if len(foreign) > 3 else ""
    return (
        f"column(s) {', '.join(foreign[:3])}{more} are not features tracksense extracts: "
        "the model reads them, so live and replay will refuse it (offline use only)"
    )


def check_features(features: Sequence[str], config: VehicleConfig) -> None:
    """Refuse a model needing features this config's extractor never computes.

    Filling them with NaN would classify every window on evidence the model never had.
    """
    produced = produced_features(config)
    missing = [f for f in features if f not in produced]
    if missing:
        more = f" (and {len(missing) - 3} more)" if len(missing) > 3 else ""
        hint = (
            "; the model was trained with causal context: set features.context_windows"
            if uses_context(missing)
            else ""
        )
        raise FeatureError(
            f"model needs features that vehicle {config.name!r} does not produce: "
            f"{', '.join(missing[:3])}{more}{hint}"
        )


def check_windowing(
    features: Sequence[str],
    config: VehicleConfig,
    trained: Mapping[str, float] | None,
    *,
    window_s: float,
    hop_s: float,
) -> None:
    """Refuse another window length than the model's (and another hop or context length
    for a model with context features, whose meaning depends on both)."""
    if not trained:
        return
    checks = [("window", "window_s", window_s)]
    if uses_context(features):
        checks.append(("hop", "hop_s", hop_s))
    for what, key, here in checks:
        want = trained.get(key)
        if want is not None and not math.isclose(here, want, rel_tol=0.02):
            raise FeatureError(
                f"the model was trained on a {what} of {want:g} s, this run uses {here:g} s: "
                f"pass --{what} {want:g} (or train on {here:g} s windows)"
            )
    k_trained = trained.get("context_windows")
    k_here = config.features.context_windows
    if uses_context(features) and k_trained is not None and int(k_trained) != k_here:
        raise FeatureError(
            f"the model was trained with a causal context of {int(k_trained)} windows, "
            f"vehicle {config.name!r} has {k_here}: set features.context_windows = "
            f"{int(k_trained)}"
        )


def check_statistics(trained: TableSettings | None, config: VehicleConfig) -> None:
    """Refuse a model trained on statistics taken in other bands (or over all samples):
    its std and shape features would mean something else here."""
    reason = statistics_mismatch(trained, config)
    if reason is not None:
        raise FeatureError(reason)


def model_features(model: Any) -> list[str]:
    """The feature columns a fitted model reads (``feature_names()`` or sklearn's
    ``feature_names_in_``)."""
    if hasattr(model, "feature_names"):
        return [str(n) for n in model.feature_names()]
    names = getattr(model, "feature_names_in_", None)
    if names is None:
        raise FeatureError(f"{type(model).__name__}: model was not fitted on a feature table")
    return [str(n) for n in names]


def trained_vehicles(trained: TableSettings | None) -> list[str]:
    """The vehicle names of the model's training table (several for a mixed table)."""
    if trained is None or not trained.vehicle:
        return []
    return [v.strip() for v in trained.vehicle.split(",") if v.strip()]


def check_model(
    features: Sequence[str],
    config: VehicleConfig,
    trained_windowing: Mapping[str, float] | None,
    trained_settings: TableSettings | None,
    *,
    window_s: float,
    hop_s: float,
) -> None:
    """Every check of a model against this run; a model of another vehicle names that first.

    A model trained on another vehicle's recordings usually fails on its windowing or its
    context settings too, but those are symptoms: the line says which vehicle and windows
    it was trained on and which this run has, then the first difference found. A model of
    another vehicle that passes every check is not refused here.
    """
    try:
        check_features(features, config)
        check_windowing(features, config, trained_windowing, window_s=window_s, hop_s=hop_s)
        check_statistics(trained_settings, config)
    except FeatureError as err:
        vehicles = trained_vehicles(trained_settings)
        if not vehicles or config.name in vehicles:
            raise
        want = (trained_windowing or {}).get("window_s") or (
            trained_settings.window_s if trained_settings is not None else None
        )
        theirs = f" with {want:g} s windows" if want else ""
        raise FeatureError(
            f"the model was trained on vehicle {', '.join(map(repr, vehicles))}{theirs}, this "
            f"run is vehicle {config.name!r} with {window_s:g} s windows: use a model trained "
            f"on {config.name} recordings (first difference: {err})"
        ) from err


def table_vehicle(settings: dict[str, Any] | None) -> tuple[list[str], list[str]]:
    """The vehicle names and config digests of a table's settings (several: mixed)."""

    def split(key: str) -> list[str]:
        items = str((settings or {}).get(key, "")).split(",")
        return list(dict.fromkeys(x.strip() for x in items if x.strip()))

    return split("vehicle"), split("config_digest")


def table_config(settings: dict[str, Any] | None) -> Any:
    """The vehicle config whose TOML text a table's settings carry (None when none)."""
    from tracksense.config import parse_vehicle_config

    text = (settings or {}).get("vehicle_toml") or ""
    if not isinstance(text, str) or not text:
        return None
    name = (settings or {}).get("vehicle", "")
    # extracted with it: an implausible quantity is said, the table still trains
    return parse_vehicle_config(text, f"the table's vehicle {name!r}", implausible="warn")


def training_vehicle(
    source: str | None,
    settings: dict[str, Any] | None = None,
    *,
    command: str = "train",
    classifier: str = "",
) -> Any:
    """The vehicle: ``--config``, else the bundled one the table was extracted with (its
    config digest; another version of a bundled vehicle, same name, takes the bundled file
    with a note), else the vehicle file the table carries (:func:`table_config`), else
    the default (a note says so).

    The physics bank's forward models are the vehicle's: it refuses a table of a vehicle
    not bundled without ``--config``, a table of several configs without it, and ``--config`` of
    another vehicle than the table's (another version of the table's own vehicle file,
    same name, is how a corrected config is used). The others take only the decision
    dwell from the vehicle: another vehicle's is one warning line naming both, as
    ``extract`` says it.
    """
    from tracksense.config import bundled_vehicles, load_vehicle_config

    names, digests = table_vehicle(settings)
    theirs = f"vehicle {', '.join(map(repr, names))} (config {', '.join(digests) or '?'})"
    if source:
        config = load_vehicle_config(source)
        if names and config.name not in names and config.digest not in digests:
            given = f"--config is vehicle {config.name!r} ({config.digest})"
            if classifier == "physics":
                raise TracksenseError(
                    f"the table was extracted with {theirs} but {given}: the physics bank "
                    f"would model {names[0]}'s data with {config.name}'s constants; give the "
                    "table's own vehicle (or no --config)"
                )
            print(
                f"tracksense {command}: warning: the table was extracted with {theirs} but "
                f"{given}: the decision dwell (classification.terrain_dwell_s) is {config.name}'s",
                file=sys.stderr,
            )
        return config
    if classifier == "physics" and len(digests) > 1:
        raise TracksenseError(
            f"the table was extracted with {theirs}: the physics bank models one vehicle "
            "config (give it with --config, or use one vehicle's table)"
        )
    if len(digests) > 1:
        print(
            f"tracksense {command}: note: the table was extracted with {theirs}; its decision "
            f"dwell is taken from {load_vehicle_config(None).name!r} (--config to choose)",
            file=sys.stderr,
        )
    if len(digests) != 1:  # no settings, or recordings of several configs
        return None
    bundled = [load_vehicle_config(name) for name in bundled_vehicles()]
    for config in bundled:
        if config.digest == digests[0]:
            return config
    vehicle = (settings or {}).get("vehicle", "")
    own = table_config(settings)
    if own is not None and own.digest == digests[0]:
        vehicle = own.name
    same_name = [c for c in bundled if c.name == vehicle]
    if same_name:
        # a bundled vehicle whose file has changed since the extraction: the bundled
        # file is the maintained one (its corrections apply); --config picks another
        print(
            f"tracksense {command}: note: the table was extracted with another version of "
            f"the bundled {vehicle!r} (config {digests[0]}); using the bundled file (config "
            f"{same_name[0].digest}): pass --config FILE to use another",
            file=sys.stderr,
        )
        return same_name[0]
    if own is not None and own.digest == digests[0]:
        return own  # the table carries its vehicle file (tables since it is written)
    default = load_vehicle_config(None)
    if classifier == "physics":
        raise TracksenseError(
            f"the table was extracted with vehicle {vehicle!r} (config {digests[0]}), not a "
            "bundled one: give its file with --config (the physics bank models that vehicle)"
        )
    print(
        f"tracksense {command}: note: the table was extracted with vehicle {vehicle!r} (config "
        f"{digests[0]}); its decision dwell is taken from {default.name!r} (--config to choose)",
        file=sys.stderr,
    )
    return None
