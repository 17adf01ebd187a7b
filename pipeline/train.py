"""``tracksense train``, ``evaluate`` and ``report``: models from feature tables, honest scores.

Cross-validation is grouped by recording by default (no run has windows on both sides);
``--cv window`` is the literature's window-level stratified protocol.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from tracksense.errors import FeatureError, TracksenseError, UsageError
from tracksense.pipeline.argtypes import folds, output_dir, output_file, persistence, seed

__all__ = [
    "CLASSIFIERS",
    "PHYSICS_FEATURES",
    "REQUIRED_COLUMNS",
    "add_train_parsers",
    "gate_unfitted_note",
    "labelled_rows",
    "make_classifier",
    "mixed_windows_left_out",
    "run_evaluate",
    "run_report",
    "run_train",
    "scored_mask",
    "training_rows",
]

CLASSIFIERS = ("bayesnet", "physics", "gbm")
PHYSICS_FEATURES = (
    "mu_r",
    "current_mean",
    "equivalent_track",
    "acc_h1_db",
    "acc_h3_db",
    "acc_h5_db",
    "current_psd_db",
    "current_std",
    "acc_z_std_per_motion",
    "current_per_motion",
    "gz_std_per_motion",
)
_PROTOCOL = {"run": "grouped by run", "window": "window-level stratified"}


def make_classifier(
    name: str,
    *,
    vehicle: Any = None,
    features: str | None = None,
    calibrated: bool = True,
    calibrate_for: str = "run",
) -> Any:
    """A fresh, unfitted classifier by its CLI name, temperature-scaled unless told not to."""
    if name == "bayesnet":
        from tracksense.classifiers.bayesnet import BayesNetClassifier

        # Tree-augmented; inputs (at most 30), bins (at most 8) and each node's prior chosen
        # on inner folds grouped by run, tree edges kept where held-out runs confirm them
        # (BorealTC run-grouped 0.779 -> 0.804 per window against inputs by information).
        model: Any = BayesNetClassifier(
            features=features or "full", structure="tan", n_bins=8, max_features=30
        )
    elif name == "physics":
        from tracksense.classifiers.physics import PhysicsHypothesisClassifier

        # The four physical channels, plus vibration and drivetrain observables the bank
        # scores with per-hypothesis Gaussians (simulated campaign: 0.79 -> 0.84).
        model = PhysicsHypothesisClassifier(vehicle=vehicle, features=list(PHYSICS_FEATURES))
    elif name == "gbm":
        from tracksense.classifiers.reference import GradientBoostingReference

        model = GradientBoostingReference(features=features or "full")
    else:
        raise TracksenseError(f"unknown classifier {name!r} (use one of {', '.join(CLASSIFIERS)})")
    if not calibrated:
        return model
    from tracksense.classifiers.calibration import TemperatureScaledClassifier
    from tracksense.config import load_vehicle_config

    # the filter's decision floor is fitted on held-out runs with the vehicle's dwell
    dwell = (vehicle or load_vehicle_config()).classification.terrain_dwell_s
    return TemperatureScaledClassifier(model, group_split=calibrate_for == "run", dwell_s=dwell)


# Columns every fit reads: the class, the window times (calibration's decision floor, the
# HMM, the report's timelines, an inferred windowing) and validity (without it the invalid
# windows of an extract would be fitted as valid; a table of one's own marks its windows).
# ``maneuver`` is description only (no fit reads it); ``recording`` is checked by what
# needs runs (cv='run' refuses, train notes its window-level calibration).
REQUIRED_COLUMNS = ("label", "t_start", "t_end", "valid")


def labelled_rows(table: Any) -> Any:
    """Labelled windows, valid or not (the filter steps over the invalid ones)."""
    missing = [c for c in REQUIRED_COLUMNS if c not in table.columns]
    if missing:
        raise FeatureError(f"feature table lacks column(s): {', '.join(missing)}")
    rows = table[table["label"].astype(str).str.len() > 0].reset_index(drop=True)
    _check_window_times(rows)
    return rows


def _check_window_times(rows: Any) -> None:
    """Window times are finite seconds: a NaN or inf t_start/t_end would be found only
    after the fit (the report's JSON, the run order), so it is refused before, in one line."""
    import numpy as np
    from pandas.api.types import is_numeric_dtype

    for c in ("t_start", "t_end"):
        if not is_numeric_dtype(rows[c].dtype):
            continue  # check_learnable names a column of text
        bad = ~np.isfinite(rows[c].to_numpy(dtype=float))
        if bad.any():
            raise FeatureError(
                f"feature table column {c} is not finite in {int(bad.sum())} of {len(rows)} "
                f"labelled windows (window times are seconds); re-extract the table"
            )


def _valid_mask(table: Any) -> Any:
    import numpy as np

    if "valid" not in table.columns:
        return np.ones(len(table), dtype=bool)
    return table["valid"].to_numpy(dtype=bool)


def scored_mask(table: Any) -> Any:
    """Windows that are fitted and scored: valid, and not across a terrain change."""
    from tracksense.features.labels import mixed_mask

    return _valid_mask(table) & ~mixed_mask(table)


def mixed_windows_left_out(table: Any) -> int:
    """Valid labelled windows left out of fitting and scoring: they span a label change."""
    from tracksense.features.labels import mixed_mask

    labelled = labelled_rows(table)
    return int((_valid_mask(labelled) & mixed_mask(labelled)).sum())


def training_rows(table: Any) -> Any:
    """Windows a model may learn from: valid, labelled, within one terrain (a window
    spanning a label change is neither terrain); without the label bookkeeping columns."""
    from tracksense.features.labels import drop_label_columns

    labelled = labelled_rows(table)
    rows = labelled[scored_mask(labelled)].reset_index(drop=True)
    if rows.empty:
        mixed = mixed_windows_left_out(table)
        why = f" ({mixed} spanning a label change left out)" if mixed else ""
        raise FeatureError(f"feature table has no valid labelled window to learn from{why}")
    from tracksense.features.table import check_learnable, table_settings, table_windowing

    rows = drop_label_columns(rows)
    check_learnable(rows)  # no feature, a string or inf feature, one class: one line
    if table_settings(table) is None:  # inferred: one window length (or one line)
        table_windowing(labelled)
    return rows


def _report_dir(text: str) -> str:
    """``--report``: an existing folder, or a new one in an existing folder (as ``-o``'s
    folder must exist: a typo in its parent is refused before the fit, not created)."""
    output_dir(text)
    return text if Path(text).is_dir() else output_file(text)


def add_train_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="fit a classifier on a feature table and save it",
        description="Fit a classifier on the valid, labelled windows of a feature table.",
    )
    p.add_argument("table", help="features.parquet or .csv (from 'tracksense extract')")
    p.add_argument("--classifier", choices=CLASSIFIERS, required=True, help="model to fit")
    p.add_argument("--features", choices=("paper", "full"), help="bayesnet feature preset")
    p.add_argument(
        "--config",
        help="vehicle TOML or bundled name (default: the table's own vehicle, by its config "
        "digest); the physics bank models it, the others take its decision dwell",
    )
    p.add_argument("--no-calibration", action="store_true", help="skip temperature scaling")
    p.add_argument(
        "--no-gate",
        action="store_true",
        help="store no out-of-distribution gate (live then never answers out_of_distribution)",
    )
    p.add_argument("-o", "--output", type=output_file, required=True, help="model file (.tsm)")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)

    p = sub.add_parser(
        "evaluate",
        help="cross-validate a classifier and write a confusion-matrix report",
        description="Cross-validate; by default grouped by recording (the honest protocol).",
    )
    p.add_argument("table", help="features.parquet or .csv")
    p.add_argument("--classifier", choices=CLASSIFIERS, required=True, help="model to fit")
    p.add_argument("--features", choices=("paper", "full"), help="bayesnet feature preset")
    p.add_argument(
        "--config",
        help="vehicle TOML or bundled name (default: the table's own vehicle, by its config "
        "digest); the physics bank models it, the HMM's persistence uses its dwell",
    )
    p.add_argument(
        "--cv",
        choices=("run", "window"),
        default="run",
        help="run: folds grouped by recording (no run on both sides); window: stratified "
        "over windows, the literature's optimistic protocol (default: run)",
    )
    p.add_argument("--folds", type=folds, default=5, help="cross-validation folds (default: 5)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the fold split (default: 0)")
    p.add_argument(
        "--temporal",
        choices=("none", "hmm"),
        default="none",
        help="decide as the live loop does, over each run: the HMM forward pass, or for "
        "--classifier physics its own recursion (the model's switching_eps and kappa)",
    )
    p.add_argument(
        "--p-stay",
        type=persistence,
        default=None,
        help="HMM terrain persistence per hop (with --temporal hmm, not the physics "
        "classifier; default: exp(-hop / classification.terrain_dwell_s) of the vehicle "
        "config, as live)",
    )
    p.add_argument("--no-calibration", action="store_true", help="skip temperature scaling")
    p.add_argument("--no-gate", action="store_true", help="no out-of-distribution gate")
    p.add_argument("--report", type=_report_dir, required=True, help="output folder of the report")
    p.add_argument("--json", action="store_true", help="machine-readable summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_evaluate)

    p = sub.add_parser(
        "report",
        help="re-render a report folder from its metrics.json",
        description="Re-render the PNG figures and the HTML page of a report from metrics.json.",
    )
    p.add_argument("dir", help="report folder")
    p.set_defaults(func=run_report)


def _settings_note(command: str, table: Any, source: str) -> dict[str, Any] | None:
    """The table's extraction settings, or a one-line note that they will be inferred."""
    from tracksense.features.table import table_settings

    settings = table_settings(table)
    if settings is None:
        print(
            f"tracksense {command}: note: {source} carries no extraction settings (a CSV table "
            "or an older extract): window length, hop and context are inferred from its rows",
            file=sys.stderr,
        )
        return None
    return settings.to_dict()


def run_train(args: argparse.Namespace) -> int:
    import hashlib

    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.console import WarningsOnce, fold_bar
    from tracksense.pipeline.extract import read_table
    from tracksense.pipeline.model_checks import foreign_features_note, training_vehicle

    if Path(args.output).suffix.lower() != ".tsm":  # the format's name, before the work
        raise UsageError(f"-o {args.output}: a model file ends in .tsm")
    full = read_table(args.table)
    table, mixed = training_rows(full), mixed_windows_left_out(full)
    settings = _settings_note("train", full, args.table)
    vehicle = training_vehicle(args.config, settings, command="train", classifier=args.classifier)
    if args.features != "paper" and (foreign := foreign_features_note(table)):
        print(f"tracksense train: note: {foreign}", file=sys.stderr)  # before the fit
    _note_window_folds(table, calibrated=not args.no_calibration)
    model = make_classifier(
        args.classifier,
        vehicle=vehicle,
        features=args.features,
        calibrated=not args.no_calibration,
    )
    bar = fold_bar("train: calibration folds", None, args.quiet)
    fit_kwargs = {} if args.no_calibration else {"on_fold": lambda _k: bar.update()}
    t0 = time.perf_counter()
    with WarningsOnce("train"), bar:
        model.fit(table, table["label"].to_numpy(), **fit_kwargs)
        gate = None
        if not args.no_gate:
            from tracksense.classifiers.gate import DistanceGate

            gate = DistanceGate().fit(table)  # live answers unknown far from these windows
        bar.close()  # before the warnings are said
    gate_unfitted = None if gate is None else gate.unfit_reason_
    if gate_unfitted:  # nothing honest to store: live and replay gate nothing, as --no-gate
        gate = None
    fit_s = time.perf_counter() - t0
    path = save_model(
        model,
        args.output,
        metadata={
            "source_table": str(Path(args.table).name),
            # the file's own sha256; the manifest's training_digest is the rows learnt
            "source_sha256": hashlib.sha256(Path(args.table).read_bytes()).hexdigest(),
            "windows": len(table),
            "mixed_windows_left_out": mixed,
            # what the calibration fitted (T, uniform share, decision floor), for the reader
            "calibration": getattr(model, "calibration_", None),
            # why no gate is stored although one was asked for (inspect says it)
            **({"gate_unfitted": gate_unfitted} if gate_unfitted else {}),
        },
        training_table=table,
        gate=gate,
    )
    from tracksense.classifiers.kernels import calibration_bounds_note

    if note := calibration_bounds_note([getattr(model, "calibration_", None)]):
        print(f"tracksense train: note: {note}", file=sys.stderr)
    if gate_unfitted:
        print(f"tracksense train: note: {gate_unfitted_note(gate_unfitted)}", file=sys.stderr)
    classes = [str(c) for c in model.classes_]
    shown = ", ".join(map(repr, classes))  # quoted: a label may hold ", "
    if args.json:
        from tracksense.classifiers.persistence import read_manifest

        summary = {
            "classifier": args.classifier,
            "windows": len(table),
            "mixed_windows_left_out": mixed,
            "classes": classes,
            "fit_seconds": round(fit_s, 3),
            "model": str(path),
            "windowing": read_manifest(path).get("windowing"),
            "settings": settings,  # None: the windowing was inferred from the rows
            "gate": gate is not None,
            "gate_unfitted": gate_unfitted,
        }
        print(json.dumps(summary))
        return 0
    left_out = f" ({mixed} spanning a label change left out)" if mixed else ""
    print(
        f"{args.classifier}: {len(table)} windows{left_out}, classes {shown}, "
        f"{fit_s:.1f} s -> {path}"
    )
    return 0


def gate_unfitted_note(reason: str) -> str:
    """The one line saying why no out-of-distribution gate was stored (train, inspect)."""
    return (
        f"no out-of-distribution gate stored: {reason}: a class's between-run spread and a "
        "threshold on held-out runs of trained terrains cannot be estimated (a gate of one "
        "run's spread rejects every new run); every valid window is classified"
    )


def _note_window_folds(rows: Any, *, calibrated: bool) -> None:
    """One note when calibration cannot be fitted on held-out runs (no recording column,
    or one recording): its window-level fit is optimistic, a run's windows overlap and
    share its payload, moisture and track tension. (The gate is then not fitted at all:
    its own note.)"""
    runs = rows["recording"].nunique() if "recording" in rows.columns else 0
    if runs >= 2 or not calibrated:
        return
    what = "no recording column" if "recording" not in rows.columns else "1 recording"
    print(
        f"tracksense train: note: the table has {what}: calibration on window-level folds "
        "(no decision floor), not on held-out runs (optimistic: a run's windows share its "
        "conditions)",
        file=sys.stderr,
    )


def _figures(m: dict[str, Any]) -> str:
    return f"accuracy {_num(m.get('accuracy'))}, macro-F1 {_num(m.get('macro_f1'))}, " + (
        f"ECE {_num(m.get('ece'))}, log loss {_num(m.get('log_loss'))}"
    )


def _num(value: Any) -> str:
    return "n/a" if value is None else f"{float(value):.3f}"


def _provenance(table: Any, source: str, settings: dict[str, Any] | None) -> dict[str, Any]:
    """What the report names: tracksense version, date, data source and its digest."""
    import datetime as dt
    import hashlib

    from tracksense._version import __version__
    from tracksense.features.table import table_digest

    return {
        "tracksense": __version__,
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "table": str(source),
        # the rows scored (as a model's trained_on.digest of the rows it learnt), not the file
        "rows_digest": table_digest(training_rows(table)),
        "table_sha256": hashlib.sha256(Path(source).read_bytes()).hexdigest(),
        "settings": settings,
    }


def run_evaluate(args: argparse.Namespace) -> int:
    from tracksense.pipeline.argtypes import check_report_inputs
    from tracksense.pipeline.console import WarningsOnce, fold_bar
    from tracksense.pipeline.cross_validation import evaluate_table, evaluation_lines, gated_line
    from tracksense.pipeline.extract import read_table
    from tracksense.pipeline.model_checks import training_vehicle
    from tracksense.pipeline.report import INDEX_FILE, METRICS_FILE, decision_label, write_report

    if args.p_stay is not None and args.classifier == "physics":
        raise UsageError(
            "--p-stay is the HMM's persistence; the physics recursion uses the model's "
            "switching_eps"
        )
    if args.p_stay is not None and args.temporal != "hmm":
        raise UsageError("--p-stay is the HMM's persistence: give it with --temporal hmm")
    check_report_inputs(
        args.report, [args.table, args.config], [METRICS_FILE, INDEX_FILE], suffixes=(".png",)
    )
    table = read_table(args.table)
    _check_folds(training_rows(table), args.folds, args.cv)
    settings = _settings_note("evaluate", table, args.table)
    vehicle = training_vehicle(
        args.config, settings, command="evaluate", classifier=args.classifier
    )
    bar = fold_bar("evaluate", args.folds, args.quiet)
    notes: list[str] = []  # said once the bar is closed
    with WarningsOnce("evaluate"), bar:
        metrics = evaluate_table(
            table,
            args.classifier,
            cv=args.cv,
            folds=args.folds,
            seed=args.seed,
            vehicle=vehicle,
            features=args.features,
            calibrated=not args.no_calibration,
            gate=not args.no_gate,
            temporal=args.temporal,
            p_stay=args.p_stay,
            progress=lambda _k, _n: bar.update(),
            notes=notes,
        )
        bar.close()  # before the warnings are said (and on an error, by the with)
    for note in notes:
        print(f"tracksense evaluate: note: {note}", file=sys.stderr)
    for c in metrics.get("unmeasurable_recall", []):
        print(
            f"tracksense evaluate: warning: class {c!r} has 1 run: its recall cannot be measured "
            "with --cv run (its windows are tested only by models that never saw it)",
            file=sys.stderr,
        )
    metrics["provenance"] = _provenance(table, args.table, settings)
    page = write_report(metrics, args.report)
    decision = metrics if metrics["headline"] == "decision" else None
    per_window = metrics.get("per_window", metrics) if decision else metrics
    if args.json:
        keys = ("accuracy", "macro_f1", "ece", "log_loss", "brier")
        summary = {
            "classifier": args.classifier,
            "cv": args.cv,
            "folds": args.folds,
            "windows": metrics["n_windows"],
            "per_window": {k: per_window.get(k) for k in keys},
            "decision": None if decision is None else {k: decision.get(k) for k in keys},
            "temporal": metrics.get("temporal"),
            "unknown": metrics["unknown"]["count"],
            "mixed_windows_left_out": metrics["mixed_windows_left_out"],
            "unmeasurable_recall": metrics.get("unmeasurable_recall", []),
            "without_single_run_classes": metrics.get("without_single_run_classes"),
            "report": str(page),
        }
        print(json.dumps(summary))
        return 0
    line = f"{args.classifier} ({_PROTOCOL[args.cv]}, {args.folds} folds): "
    line += f"per-window {_figures(per_window)}"
    if decision is not None:
        line += f" | {decision_label(metrics)} {_figures(decision)}"
    print(line)
    for extra in evaluation_lines(metrics, decision_label(metrics)):
        print(extra)
    if gated := gated_line(metrics):
        print(gated)
    if metrics["mixed_windows_left_out"]:
        print(
            f"left out: {metrics['mixed_windows_left_out']} windows spanning a label change "
            "(neither fitted nor scored)"
        )
    print(f"report: {page}")
    return 0


def _check_folds(rows: Any, folds: int, cv: str) -> None:
    """Refuse more folds than the table can fill (every test fold needs every class): an
    option the data cannot take, bad usage (exit 2)."""
    if cv == "window":
        counts = rows["label"].astype(str).value_counts()
        if folds > int(counts.min()):
            raise UsageError(
                f"--folds {folds} --cv window: class {counts.idxmin()!r} has only "
                f"{int(counts.min())} valid windows; use --folds <= {int(counts.min())}"
            )
    elif "recording" in rows.columns and folds > rows["recording"].nunique():
        raise UsageError(
            f"--folds {folds}: the table has {rows['recording'].nunique()} recordings "
            "(cv grouped by run needs one per fold at least); use fewer folds or --cv window"
        )


def run_report(args: argparse.Namespace) -> int:
    from tracksense.pipeline.report import render_report

    page = render_report(args.dir)
    print(f"report: {page}")
    return 0
