"""Save and load fitted tracksense classifiers as one ``.tsm`` file, without pickle.

A ``.tsm`` file is a zip archive of plain data:

- ``manifest.json``: format name and version, classifier kind, constructor parameters,
  feature names, classes, vehicle name, training-data digest, library versions, user
  metadata and the sha256 of every other member;
- ``state.json``: the model's fitted scalars and small tables;
- ``arrays.npz``: its fitted arrays (loaded with ``allow_pickle=False``);
- text members a model adds (the vehicle TOML of a physics model).

A temperature-scaled model (kind ``calibrated``) stores its wrapped model's state and
parameters inside its own.

Loading never executes anything from the file: the class to rebuild comes from a fixed
registry keyed by the manifest's ``kind``, and every member is checked against its digest.
A foreign file, an unknown format or version, or a tampered member raises
:class:`~tracksense.errors.ModelError` with one line.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Mapping
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.errors import ModelError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MODEL_SUFFIX",
    "load_model",
    "read_model_data",
    "save_model",
    "table_digest",
]

FORMAT_NAME = "tracksense-model"
FORMAT_VERSION = 1
MODEL_SUFFIX = ".tsm"
MANIFEST = "manifest.json"
STATE = "state.json"
ARRAYS = "arrays.npz"
TEXT_PREFIX = "text/"
GATE_ARRAYS = "gate.npz"  # optional: the out-of-distribution gate fitted with the model

# kind -> (module, class): the only classes a model file can name.
REGISTRY: dict[str, tuple[str, str]] = {
    "gbm": ("tracksense.classifiers.reference", "GradientBoostingReference"),
    "bayesnet": ("tracksense.classifiers.bayesnet", "BayesNetClassifier"),
    "physics": ("tracksense.classifiers.physics", "PhysicsHypothesisClassifier"),
    "calibrated": ("tracksense.classifiers.calibration", "TemperatureScaledClassifier"),
}


def _kind_of(model: Any) -> str:
    for kind, (module, name) in REGISTRY.items():
        cls = getattr(import_module(module), name)
        if type(model) is cls:
            return kind
    raise ModelError(f"cannot save a {type(model).__name__}: not a tracksense classifier")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def table_windowing(table: Any) -> dict[str, float] | None:
    """Window length and hop [s] of a feature table (medians), or None without the columns.

    Features such as PSD levels depend on the window length: a model file records it, so
    the live loop can refuse windows of another length. ``context_windows`` is the causal
    context length k of the ``ctx_`` columns (0 without them; absent if no k explains them).
    """
    from tracksense.features.context import infer_context_windows

    if not all(c in getattr(table, "columns", ()) for c in ("t_start", "t_end")) or not len(table):
        return None
    length = (table["t_end"] - table["t_start"]).to_numpy(dtype=float)
    out = {"window_s": float(np.nanmedian(length))}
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


def table_digest(table: Any) -> str:
    """sha256 of a feature table's content (values, column names and index)."""
    import pandas as pd

    h = hashlib.sha256()
    h.update(json.dumps([str(c) for c in table.columns]).encode())
    h.update(pd.util.hash_pandas_object(table, index=True).to_numpy().tobytes())
    return h.hexdigest()


def _library_versions() -> dict[str, str]:
    import scipy
    import sklearn

    from tracksense._version import __version__

    versions = {
        "tracksense": __version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
    }
    try:
        import pgmpy

        versions["pgmpy"] = pgmpy.__version__
    except ImportError:  # pragma: no cover - only the Bayesian network needs it
        pass
    return versions


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value


def save_model(
    model: Any,
    path: str | Path,
    *,
    metadata: Mapping[str, Any] | None = None,
    training_table: Any = None,
    gate: Any = None,
) -> Path:
    """Write a fitted classifier to one ``.tsm`` file.

    Parameters
    ----------
    model : GradientBoostingReference, BayesNetClassifier or PhysicsHypothesisClassifier
        A fitted model.
    path : path-like
        Destination; ``.tsm`` is appended when the suffix is missing.
    metadata : mapping, optional
        JSON-able user metadata stored in the manifest.
    training_table : DataFrame, optional
        The training table; its sha256 (:func:`table_digest`) goes in the manifest.
    gate : DistanceGate, optional
        A fitted out-of-distribution gate, stored beside the model (its scaling, the
        standardised training windows, k and the threshold) for the live loop.

    Returns
    -------
    Path of the written file.
    """
    from sklearn.utils.validation import check_is_fitted

    kind = _kind_of(model)
    try:
        check_is_fitted(model)
    except Exception as err:
        raise ModelError(f"cannot save an unfitted {type(model).__name__}") from err
    path = Path(path)
    if path.suffix != MODEL_SUFFIX:
        path = path.with_name(path.name + MODEL_SUFFIX)
    state, arrays, texts = model._state()
    skip = getattr(model, "_non_json_params", ())
    params = {k: _jsonable(v) for k, v in model.get_params(deep=False).items() if k not in skip}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    members = {STATE: json.dumps(_jsonable(state)).encode(), ARRAYS: buf.getvalue()}
    for name, text in texts.items():
        members[TEXT_PREFIX + name] = text.encode()
    gate_meta = None
    if gate is not None:
        gate_meta, gate_arrays = _gate_state(gate)
        buf = io.BytesIO()
        np.savez(buf, **gate_arrays)
        members[GATE_ARRAYS] = buf.getvalue()
    classes = model.classes_
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "kind": kind,
        "class": type(model).__name__,
        "params": params,
        "feature_names": model.feature_names(),
        "fitted_on_table": getattr(model, "feature_names_in_", None) is not None,
        "n_features_in": int(model.n_features_in_),
        "classes": _jsonable(list(classes)),
        "vehicle": getattr(model, "vehicle_name_", None),
        "training_digest": None if training_table is None else table_digest(training_table),
        "windowing": None if training_table is None else table_windowing(training_table),
        "gate": gate_meta,
        "libraries": _library_versions(),
        "metadata": _jsonable(dict(metadata or {})),
        "members": {name: _sha256(data) for name, data in members.items()},
    }
    try:
        json.dumps(manifest)
    except TypeError as err:
        raise ModelError(f"model metadata is not JSON-serialisable: {err}") from err
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(MANIFEST, json.dumps(manifest, indent=1))
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _gate_state(gate: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    from sklearn.utils.validation import check_is_fitted

    try:
        check_is_fitted(gate)
    except Exception as err:
        raise ModelError(f"cannot save an unfitted {type(gate).__name__}") from err
    names = getattr(gate, "feature_names_in_", None)
    if names is None:
        raise ModelError("the gate must be fitted on a feature table (its column names)")
    meta = {
        "features": [str(n) for n in names],
        "n_neighbors": int(gate.nn_.n_neighbors),
        "threshold": float(gate.threshold_),
    }
    arrays = {
        "mean": np.asarray(gate.scaler_.mean_, dtype=np.float64),
        "scale": np.asarray(gate.scaler_.scale_, dtype=np.float64),
        "train": np.asarray(gate.reference_, dtype=np.float64),
    }
    return meta, arrays


def read_gate_data(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """The gate stored with a model (manifest entry and arrays, digest checked), or None."""
    with _open(path) as zf:
        manifest = _manifest(zf, path)
        meta = manifest.get("gate")
        if not meta:
            return None
        digest = manifest.get("members", {}).get(GATE_ARRAYS)
        try:
            blob = zf.read(GATE_ARRAYS)
        except (KeyError, zipfile.BadZipFile, OSError) as err:
            raise ModelError(f"{path}: member {GATE_ARRAYS} is unreadable: {err}") from err
    if digest is None or _sha256(blob) != digest:
        raise ModelError(f"{path}: member {GATE_ARRAYS} was modified (sha256 mismatch)")
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in ("mean", "scale", "train")}
    except (KeyError, ValueError, OSError) as err:
        raise ModelError(f"{path}: corrupt gate content: {err}") from err
    return meta, arrays


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a ``.tsm`` file, after checking the format (no member digests)."""
    with _open(path) as zf:
        return _manifest(zf, path)


def _open(path: str | Path) -> zipfile.ZipFile:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: no such model file")
    if not zipfile.is_zipfile(path):
        raise ModelError(f"{path}: not a tracksense model file (not a zip archive)")
    try:
        return zipfile.ZipFile(path)
    except zipfile.BadZipFile as err:
        raise ModelError(f"{path}: not a tracksense model file: {err}") from err


def _manifest(zf: zipfile.ZipFile, path: str | Path) -> dict[str, Any]:
    try:
        manifest = json.loads(zf.read(MANIFEST))
    except KeyError as err:
        raise ModelError(f"{path}: not a tracksense model file (no {MANIFEST})") from err
    except (ValueError, zipfile.BadZipFile) as err:
        raise ModelError(f"{path}: unreadable {MANIFEST}: {err}") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise ModelError(f"{path}: not a tracksense model file (format is not {FORMAT_NAME!r})")
    if manifest.get("version") != FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format version {manifest.get('version')!r} is not supported "
            f"(this tracksense reads version {FORMAT_VERSION})"
        )
    if manifest.get("kind") not in REGISTRY:
        raise ModelError(f"{path}: unknown classifier kind {manifest.get('kind')!r}")
    return manifest


def read_model_data(
    path: str | Path,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
    """The checked plain content of a ``.tsm`` file: manifest, state, arrays, texts.

    Nothing is rebuilt (no scikit-learn import): :func:`load_model` rebuilds the estimator,
    :func:`~tracksense.classifiers.runtime.load_runtime` the live loop's runtime model.

    Raises
    ------
    ModelError
        Foreign file, unsupported format/version, missing or extra member, digest mismatch.
    """
    with _open(path) as zf:
        manifest = _manifest(zf, path)
        expected = manifest.get("members", {})
        present = set(zf.namelist()) - {MANIFEST}
        if set(expected) != present:
            diff = sorted(set(expected) ^ present)
            raise ModelError(f"{path}: model members do not match the manifest: {', '.join(diff)}")
        data: dict[str, bytes] = {}
        for name, digest in expected.items():
            try:
                blob = zf.read(name)
            except (zipfile.BadZipFile, OSError) as err:
                raise ModelError(f"{path}: member {name} is unreadable: {err}") from err
            if _sha256(blob) != digest:
                raise ModelError(f"{path}: member {name} was modified (sha256 mismatch)")
            data[name] = blob
    try:
        state = json.loads(data[STATE])
        with np.load(io.BytesIO(data[ARRAYS]), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        texts = {
            k.removeprefix(TEXT_PREFIX): v.decode()
            for k, v in data.items()
            if k.startswith(TEXT_PREFIX)
        }
    except (KeyError, ValueError, OSError) as err:
        raise ModelError(f"{path}: corrupt model content: {err}") from err
    return manifest, state, arrays, texts


def load_model(path: str | Path) -> Any:
    """Load a classifier written by :func:`save_model`.

    Raises
    ------
    ModelError
        Foreign file, unsupported format/version, missing or extra member, digest mismatch.
    """
    manifest, state, arrays, texts = read_model_data(path)
    module, name = REGISTRY[manifest["kind"]]
    cls = getattr(import_module(module), name)
    try:
        # A wrapper's inner model comes from its state, not from the parameters.
        params = dict(manifest["params"])
        if manifest["kind"] == "calibrated":
            params["estimator"] = None
        model = cls(**params)
        model.classes_ = np.asarray(manifest["classes"])
        model.n_features_in_ = int(manifest["n_features_in"])
        if manifest.get("fitted_on_table"):
            model.feature_names_in_ = np.asarray(manifest["feature_names"], dtype=object)
        model._restore(state, arrays, texts)
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"{path}: cannot rebuild the {name}: {err}") from err
    return model
