"""``tracksense inspect model.tsm``: what a model file holds, read from its manifest only
(no member inflated, no estimator built): the classifier, its classes and features, the
windowing and vehicle it was trained with, the calibration, the decision fallback and the
out-of-distribution gate."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

__all__ = ["format_model", "is_model_file", "model_summary"]


def is_model_file(path: str | Path) -> bool:
    """A zip archive holding a tracksense manifest (the caller reads it, checked)."""
    from tracksense.classifiers.persistence import MANIFEST

    if not Path(path).is_file():  # a FIFO or a device would block the open: no model
        return False
    try:
        with zipfile.ZipFile(path) as zf:
            return MANIFEST in zf.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def model_summary(manifest: dict[str, Any], state: dict[str, Any] | None = None) -> dict[str, Any]:
    """The manifest's user-facing facts, as one flat dict (``inspect --json``); ``state``
    (the checked state member) names the classifier behind a calibration."""
    kind = manifest.get("kind")
    classifier = (state or {}).get("inner_kind") if kind == "calibrated" else kind
    metadata = manifest.get("metadata") or {}
    calibration = metadata.get("calibration") or {}
    settings = manifest.get("settings") or {}
    gate = manifest.get("gate") or {}
    return {
        "classifier": classifier,
        "calibrated": kind == "calibrated",
        "class": manifest.get("class"),
        "classes": list(manifest.get("classes") or []),
        "features": len(manifest.get("feature_names") or []),
        "windowing": manifest.get("windowing"),
        "vehicle": settings.get("vehicle"),
        "config_digest": settings.get("config_digest"),
        "statistics_bands_hz": {
            "imu": settings.get("imu_statistics_hz"),
            "currents": settings.get("current_statistics_hz"),
        },
        "trained_on": {
            "table": metadata.get("source_table"),
            "windows": metadata.get("windows"),
            # digest of the rows learnt (features.table.table_digest), not of the file
            "digest": manifest.get("training_digest"),
            "digest_of": "the training rows (valid labelled windows), not the file",
            "file_sha256": metadata.get("source_sha256"),
        },
        "calibration": _calibration(calibration),
        "gate": {k: gate.get(k) for k in ("kind", "threshold", "threshold_source", "quantile")}
        if gate
        else None,
        # train asked for a gate but could not fit one (no class of >= 2 runs)
        "gate_unfitted": metadata.get("gate_unfitted"),
        "libraries": manifest.get("libraries"),
    }


def _calibration(stored: dict[str, Any]) -> dict[str, Any]:
    """The calibration's fitted values; whether they ended at their bounds, judged from
    them for a file from before that was stored."""
    out = {k: stored[k] for k in ("temperature", "epsilon", "decision_fallback") if k in stored}
    if "at_bound" in stored:
        out["at_bound"] = stored["at_bound"]
    elif isinstance(out.get("temperature"), float) and isinstance(out.get("epsilon"), float):
        from tracksense.classifiers.kernels import calibration_bounds_hit

        out["at_bound"] = calibration_bounds_hit(out["temperature"], out["epsilon"])
    from tracksense.classifiers.kernels import decision_fallback_hit

    # fitted after T and epsilon, so never in a stored at_bound
    if (hit := decision_fallback_hit(out.get("decision_fallback"))) is not None:
        out["at_bound"] = [*out.get("at_bound", []), hit]
    return out


def _seconds(value: Any) -> str:
    """A stored duration to 6 significant digits (1.7, not 1.6999999999999995)."""
    return f"{value:.6g}" if isinstance(value, (int, float)) else "?"


def format_model(path: str | Path, summary: dict[str, Any]) -> str:
    """A few aligned lines of :func:`model_summary`."""
    s = summary
    w = s["windowing"] or {}
    cal = s["calibration"]
    lines = [
        f"file       {path}",
        f"model      {s['classifier']}{', calibrated' if s['calibrated'] else ''}, "
        f"{s['features']} features",
        f"classes    {', '.join(map(repr, s['classes']))}",
        f"windows    {_seconds(w.get('window_s'))} s, hop {_seconds(w.get('hop_s'))} s, "
        f"context {w.get('context_windows', 0)}",
        f"vehicle    {s['vehicle'] or 'not recorded'}"
        + (f" (config {s['config_digest']})" if s["config_digest"] else ""),
    ]
    bands = s["statistics_bands_hz"]
    if bands["imu"] is not None:
        lines.append(f"bands      IMU {bands['imu']:g} Hz, currents {bands['currents']:g} Hz")
    trained = s["trained_on"]
    if trained["table"]:
        lines.append(f"trained on {trained['table']}, {trained['windows']} windows")
        if isinstance(trained["digest"], str):
            sha = trained.get("file_sha256")
            lines.append(
                f"           rows digest {trained['digest'][:16]} (the windows learnt)"
                + (f", file sha256 {sha[:16]}" if isinstance(sha, str) else "")
            )
    if cal:
        parts = [f"T {cal['temperature']:.3g}"] if "temperature" in cal else []
        parts += [f"uniform share {cal['epsilon']:.3g}"] if "epsilon" in cal else []
        if cal.get("decision_fallback") is not None:
            parts.append(f"decision fallback {cal['decision_fallback']:.3g}")
        lines.append("calibration " + ", ".join(parts))
        if cal.get("at_bound"):
            lines.append(f"            at its bounds: {', '.join(cal['at_bound'])}")
    gate = s["gate"]
    if gate and gate.get("threshold") is not None:
        lines.append(
            f"gate       {gate['kind']}, threshold {gate['threshold']:.3g} "
            f"({gate['threshold_source']}, quantile {gate['quantile']:g})"
        )
    elif s.get("gate_unfitted"):
        lines.append(
            f"gate       none: could not be fitted, {s['gate_unfitted']} "
            "(every valid window is classified)"
        )
    else:
        lines.append("gate       none (every valid window is classified)")
    libs = s["libraries"] or {}
    lines.append("libraries  " + ", ".join(f"{k} {v}" for k, v in libs.items()))
    return "\n".join(lines)
