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
import math
import re
import zipfile
import zlib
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
    "CappedZipFile",
    "check_model_answers",
    "load_model",
    "load_npz",
    "manifest_problem",
    "read_manifest",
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
GATE_KIND = "class_gaussian"  # the gate's kind, in its manifest entry
GATE_ARRAY_NAMES = ("mean", "scale", "locations", "covariances")
# Size caps, checked before inflating anything: 256 MiB is 33 million float64 values, far
# beyond the few MB of fitted arrays of any model trained here; a manifest is a few kB.
MAX_MEMBER_BYTES = 256 << 20
MAX_MANIFEST_BYTES = 1 << 20
MAX_MEMBERS = 64
_CHUNK = 1 << 20
_SHA256 = re.compile(r"[0-9a-f]{64}")
# manifest key -> (allowed JSON types, required); "gate" belongs to classifiers/gate.py's
# format, so only its type is checked here
_MANIFEST_SCHEMA: dict[str, tuple[tuple[type, ...], bool]] = {
    "format": ((str,), True),
    "version": ((int,), True),
    "kind": ((str,), True),
    "class": ((str,), False),
    "params": ((dict,), True),
    "feature_names": ((list,), True),
    "fitted_on_table": ((bool,), False),
    "n_features_in": ((int,), True),
    "classes": ((list,), True),
    "vehicle": ((str, type(None)), False),
    "training_digest": ((str, type(None)), False),
    "windowing": ((dict, type(None)), False),
    "gate": ((dict, type(None)), False),
    "libraries": ((dict,), False),
    "metadata": ((dict,), False),
    "members": ((dict,), True),
}
_WINDOWING_KEYS = ("window_s", "hop_s", "context_windows")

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
    nov = gate.novelty_
    meta = {
        "kind": GATE_KIND,
        "features": [str(n) for n in names],
        "threshold": float(gate.threshold_),
        "threshold_source": str(gate.threshold_source_),
        "quantile": float(gate.quantile),
    }
    arrays = {
        "mean": nov.mean,
        "scale": nov.scale,
        "locations": nov.locations,
        "covariances": nov.covariances,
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
    if meta.get("kind") != GATE_KIND:
        raise ModelError(
            f"{path}: its out-of-distribution gate is of an older kind (kNN distance): "
            "train the model again to store the current gate"
        )
    try:
        npz = load_npz(blob)  # every array's size checked before it is allocated
        arrays = {k: npz[k] for k in GATE_ARRAY_NAMES}
    except (KeyError, ValueError, OSError, zipfile.BadZipFile) as err:
        raise ModelError(f"{path}: corrupt gate content: {err}") from err
    return meta, arrays


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a ``.tsm`` file, after checking the format (no member digests)."""
    with _open(path) as zf:
        return _manifest(zf, path)


class CappedZipFile(zipfile.ZipFile):
    """A zip archive whose members are size-checked before they are inflated.

    ``read`` refuses a member whose declared size exceeds the cap, then inflates it in
    chunks and stops at the cap whatever the header claimed: a 1 MB file listing a 1 GiB
    member costs 1 MB of reading, not 1 GiB of memory.
    """

    def __init__(self, file: str | Path, cap: int | None = None) -> None:
        super().__init__(file)
        self.cap = MAX_MEMBER_BYTES if cap is None else cap
        self.where = str(file)
        if len(self.infolist()) > MAX_MEMBERS:
            raise ModelError(
                f"{file}: {len(self.infolist())} members, a model file has at most {MAX_MEMBERS}"
            )

    def read(self, name: Any, pwd: bytes | None = None) -> bytes:
        cap = MAX_MANIFEST_BYTES if name == MANIFEST else self.cap
        info = self.getinfo(name)  # KeyError when absent, as zipfile does
        if info.file_size > cap:
            raise ModelError(
                f"{self.where}: member {name} declares {info.file_size} bytes "
                f"(a model member has at most {cap})"
            )
        parts, size = [], 0
        try:
            with self.open(info, pwd=pwd) as member:
                while chunk := member.read(min(_CHUNK, cap + 1 - size)):
                    parts.append(chunk)
                    size += len(chunk)
                    if size > cap:
                        raise ModelError(f"{self.where}: member {name} inflates beyond {cap} bytes")
        except (zlib.error, zipfile.BadZipFile, EOFError, OSError, NotImplementedError) as err:
            # a damaged deflate stream, a bad CRC, a cut file, an unknown compression
            raise ModelError(f"{self.where}: member {name} is unreadable: {err}") from err
        return b"".join(parts)


def _open(path: str | Path) -> CappedZipFile:
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: no such model file")
    if not zipfile.is_zipfile(path):
        raise ModelError(f"{path}: not a tracksense model file (not a zip archive)")
    try:
        return CappedZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise ModelError(f"{path}: not a tracksense model file: {err}") from err


def _manifest(zf: zipfile.ZipFile, path: str | Path) -> dict[str, Any]:
    try:
        manifest = json.loads(zf.read(MANIFEST))
    except KeyError as err:
        raise ModelError(f"{path}: not a tracksense model file (no {MANIFEST})") from err
    except (ValueError, zipfile.BadZipFile, OSError, EOFError) as err:
        raise ModelError(f"{path}: unreadable {MANIFEST}: {err}") from err
    except RecursionError as err:
        raise ModelError(f"{path}: unreadable {MANIFEST}: nested too deeply") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise ModelError(f"{path}: not a tracksense model file (format is not {FORMAT_NAME!r})")
    if manifest.get("version") != FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format version {manifest.get('version')!r} is not supported "
            f"(this tracksense reads version {FORMAT_VERSION})"
        )
    kind = manifest.get("kind")
    if not isinstance(kind, str) or kind not in REGISTRY:
        raise ModelError(f"{path}: unknown classifier kind {manifest.get('kind')!r}")
    problem = manifest_problem(manifest)
    if problem:
        raise ModelError(f"{path}: malformed {MANIFEST}: {problem}")
    return manifest


def manifest_problem(manifest: Mapping[str, Any]) -> str | None:
    """What is wrong with a manifest's schema (checked as a whole), or None.

    Types of every known key, the member table (name -> sha256, the state and arrays
    present), feature names and classes (flat lists of scalars) and the windowing entry
    (finite positive seconds, a non-negative context length). The gate entry is only
    checked to be an object or null: its content is the gate's own format.
    """
    for key, (types, required) in _MANIFEST_SCHEMA.items():
        if key not in manifest:
            if required:
                return f"missing key {key!r}"
            continue
        value = manifest[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            names = " or ".join(_json_type(t) for t in types)
            return f"{key} must be {names}, not {_json_type(type(value))}"
    members = manifest["members"]
    if len(members) > MAX_MEMBERS:
        return f"members: {len(members)} entries (at most {MAX_MEMBERS})"
    for name, digest in members.items():
        if not isinstance(digest, str) or not _SHA256.fullmatch(digest):
            return f"members: {name!r} has no sha256 digest"
    missing = [m for m in (STATE, ARRAYS) if m not in members]
    if missing:
        return f"members: missing {', '.join(missing)}"
    for key in ("feature_names", "classes"):
        if not all(isinstance(v, str | int) and not isinstance(v, bool) for v in manifest[key]):
            return f"{key} must be a list of names"
    if not manifest["classes"]:
        return "classes is empty"
    if len({str(c) for c in manifest["classes"]}) != len(manifest["classes"]):
        return "classes has duplicate names"
    if manifest["n_features_in"] < 1:
        return f"n_features_in must be >= 1, not {manifest['n_features_in']}"
    if len(manifest["feature_names"]) != manifest["n_features_in"]:
        return (
            f"{len(manifest['feature_names'])} feature_names for "
            f"n_features_in = {manifest['n_features_in']}"
        )
    if not all(isinstance(k, str) for k in manifest["params"]):
        return "params must be an object of named values"
    return _windowing_problem(manifest.get("windowing"))


def _json_type(t: type) -> str:
    names = {dict: "object", list: "list", str: "string", bool: "boolean", int: "integer"}
    return "null" if t is type(None) else names.get(t, "number" if t is float else t.__name__)


def _windowing_problem(windowing: Mapping[str, Any] | None) -> str | None:
    if windowing is None:
        return None
    unknown = sorted(set(windowing) - set(_WINDOWING_KEYS))
    if unknown:
        return f"windowing: unknown key(s) {', '.join(unknown)}"
    for key, value in windowing.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"windowing.{key} must be a number, not {_json_type(type(value))}"
        if key == "context_windows":
            if not isinstance(value, int) or value < 0:
                return f"windowing.context_windows must be an integer >= 0, not {value!r}"
        elif not (math.isfinite(value) and value > 0):
            return f"windowing.{key} must be a finite number of seconds > 0, not {value!r}"
    return None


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
        arrays = load_npz(data[ARRAYS])
        texts = {
            k.removeprefix(TEXT_PREFIX): v.decode()
            for k, v in data.items()
            if k.startswith(TEXT_PREFIX)
        }
    except (KeyError, ValueError, OSError, EOFError, zipfile.BadZipFile) as err:
        raise ModelError(f"{path}: corrupt model content: {err}") from err
    except RecursionError as err:
        raise ModelError(f"{path}: corrupt model content: {STATE} nested too deeply") from err
    if not isinstance(state, dict):
        raise ModelError(f"{path}: corrupt model content: {STATE} is not an object")
    return manifest, state, arrays, texts


def load_npz(blob: bytes, cap: int | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` blob, without pickle, each entry size-checked first.

    An npz is itself a zip: an entry whose declared size exceeds ``cap``, or whose array
    header asks for more than the entry holds, is refused before numpy allocates it.

    Raises
    ------
    ValueError
        Over the cap, or not an npz of plain arrays (also zipfile.BadZipFile, OSError).
    """
    cap = MAX_MEMBER_BYTES if cap is None else cap
    with zipfile.ZipFile(io.BytesIO(blob)) as inner:
        if len(inner.infolist()) > MAX_MEMBERS * 16 or any(
            i.file_size > cap for i in inner.infolist()
        ):
            raise ValueError(f"an array entry is larger than {cap} bytes")
        sizes = {i.filename.removesuffix(".npy"): i.file_size for i in inner.infolist()}
    out: dict[str, np.ndarray] = {}
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        for key in npz.files:
            with npz.zip.open(f"{key}.npy") as f:
                version = np.lib.format.read_magic(f)
                read_header = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read_header(f)
            need = math.prod(shape) * dtype.itemsize
            if need > sizes.get(key, 0):
                raise ValueError(f"array {key!r} claims {need} bytes, its entry holds less")
            out[key] = npz[key]
    return out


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
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise ModelError(f"{path}: cannot rebuild the {name}: {err}") from err
    check_model_answers(model, path)
    return model


def check_model_answers(model: Any, path: str | Path) -> None:
    """Refuse a model whose manifest and state disagree, before it classifies anything.

    The manifest is not covered by the member digests: an edited class list or feature
    list would otherwise surface mid-run as a shape error. One window of NaN features
    (every feature missing) must give one probability per class the model names.

    Raises
    ------
    ModelError
        One line naming the file and what the model answered.
    """
    from tracksense.features.table import FEATURE_COLUMNS

    names = [str(n) for n in model.feature_names()]
    X: Any = np.full((1, len(names)), np.nan)
    if getattr(model, "feature_names_in_", None) is not None:
        import pandas as pd

        # every feature column, as the live loop's 1-row table (a model may read more)
        columns = list(dict.fromkeys([*map(str, model.feature_names_in_), *FEATURE_COLUMNS]))
        X = pd.DataFrame(np.full((1, len(columns)), np.nan), columns=columns)
    try:
        with np.errstate(all="ignore"):
            proba = np.asarray(model.predict_proba(X), dtype=float)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise ModelError(f"{path}: the model's state does not match its manifest: {err}") from err
    n_classes = len(model.classes_)
    if proba.shape != (1, n_classes):
        raise ModelError(
            f"{path}: the model answers {proba.shape[-1]} probabilities for the "
            f"{n_classes} classes of its manifest (state and manifest disagree)"
        )
