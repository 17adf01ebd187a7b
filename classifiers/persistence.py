"""Save and load fitted tracksense classifiers as one ``.tsm`` file, without pickle.

A ``.tsm`` file is a zip archive of plain data:

- ``manifest.json``: format name and version, classifier kind, constructor parameters,
  feature names, classes, vehicle name, training-data digest, the training table's
  windowing and extraction settings, library versions, user metadata and the sha256 of
  every other member (schema: :mod:`.manifest`);
- ``state.json``: the model's fitted scalars and small tables;
- ``arrays.npz``: its fitted arrays (loaded with ``allow_pickle=False``);
- text members a model adds (the vehicle TOML of a physics model).

A temperature-scaled model (kind ``calibrated``) stores its wrapped model's state and
parameters inside its own.

A file is opened and validated once (:meth:`ModelFile.open`); the object gives the
estimator, the compiled runtime model, the gate and the windowing. Loading never executes
anything from the file: the class to rebuild comes from a fixed registry keyed by the
manifest's ``kind``, and every member is checked against its digest. A foreign file, an
unknown format or version, or a tampered member raises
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

from tracksense.classifiers.manifest import manifest_problem
from tracksense.classifiers.model_archive import (
    MANIFEST,
    MAX_MEMBER_BYTES,
    CappedZipFile,
    load_npz,
    open_archive,
)
from tracksense.errors import ModelError
from tracksense.features.table import TableSettings, table_digest, table_settings, table_windowing
from tracksense.outputs import atomic_path

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MAX_MEMBER_BYTES",
    "MODEL_SUFFIX",
    "CappedZipFile",
    "ModelFile",
    "check_model_answers",
    "jsonable",
    "kind_of",
    "load_model",
    "load_npz",
    "manifest_problem",
    "plain_params",
    "read_manifest",
    "read_model_data",
    "save_model",
    "table_digest",
]

FORMAT_NAME = "tracksense-model"
FORMAT_VERSION = 1
MODEL_SUFFIX = ".tsm"
STATE = "state.json"
ARRAYS = "arrays.npz"
TEXT_PREFIX = "text/"
GATE_ARRAYS = "gate.npz"  # optional: the out-of-distribution gate fitted with the model
GATE_KIND = "class_gaussian"  # the gate's kind, in its manifest entry
GATE_ARRAY_NAMES = ("mean", "scale", "locations", "covariances")
# kind -> (module, class): the only classes a model file can name.
REGISTRY: dict[str, tuple[str, str]] = {
    "gbm": ("tracksense.classifiers.reference", "GradientBoostingReference"),
    "bayesnet": ("tracksense.classifiers.bayesnet", "BayesNetClassifier"),
    "physics": ("tracksense.classifiers.physics", "PhysicsHypothesisClassifier"),
    "calibrated": ("tracksense.classifiers.calibration", "TemperatureScaledClassifier"),
}


def kind_of(model: Any) -> str:
    """The registry kind of a tracksense classifier (ModelError for anything else)."""
    for kind, (module, name) in REGISTRY.items():
        cls = getattr(import_module(module), name)
        if type(model) is cls:
            return kind
    raise ModelError(f"cannot save a {type(model).__name__}: not a tracksense classifier")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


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


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars as Python ones and tuples as lists (JSON-ready)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | list):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    return value


def plain_params(model: Any) -> dict[str, Any]:
    """A model's constructor parameters as JSON-able values (those it marks non-JSON
    in ``_non_json_params``, such as a wrapped estimator, left out)."""
    skip = getattr(model, "_non_json_params", ())
    return {k: jsonable(v) for k, v in model.get_params(deep=False).items() if k not in skip}


def save_model(
    model: Any,
    path: str | Path,
    *,
    metadata: Mapping[str, Any] | None = None,
    training_table: Any = None,
    gate: Any = None,
    settings: TableSettings | None = None,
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
        The training table; its sha256 (:func:`table_digest`) goes in the manifest, and
        its windowing: from the settings it carries (``settings``, else
        :func:`~tracksense.features.table.table_settings`), inferred from its rows only
        for a table without them (:func:`~tracksense.features.table.table_windowing`).
    gate : DistanceGate, optional
        A fitted out-of-distribution gate, stored beside the model (its scaling, the
        standardised training windows, k and the threshold) for the live loop.
    settings : TableSettings, optional
        How the training table was extracted (default: the settings it carries).

    Returns
    -------
    Path of the written file.
    """
    from sklearn.utils.validation import check_is_fitted

    kind = kind_of(model)
    try:
        check_is_fitted(model)
    except Exception as err:
        raise ModelError(f"cannot save an unfitted {type(model).__name__}") from err
    path = Path(path)
    if path.suffix != MODEL_SUFFIX:
        path = path.with_name(path.name + MODEL_SUFFIX)
    state, arrays, texts = model._state()
    params = plain_params(model)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    members = {STATE: json.dumps(jsonable(state)).encode(), ARRAYS: buf.getvalue()}
    for name, text in texts.items():
        members[TEXT_PREFIX + name] = text.encode()
    gate_meta = None
    if gate is not None:
        gate_meta, gate_arrays = _gate_state(gate)
        buf = io.BytesIO()
        np.savez(buf, **gate_arrays)
        members[GATE_ARRAYS] = buf.getvalue()
    classes = model.classes_
    if settings is None and training_table is not None:
        settings = table_settings(training_table)
    windowing: Any = settings.windowing() if settings is not None else None
    if windowing is None and training_table is not None:
        windowing = table_windowing(training_table)  # a table without settings
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "kind": kind,
        "class": type(model).__name__,
        "params": params,
        "feature_names": model.feature_names(),
        "fitted_on_table": getattr(model, "feature_names_in_", None) is not None,
        "n_features_in": int(model.n_features_in_),
        "classes": jsonable(list(classes)),
        "vehicle": getattr(model, "vehicle_name_", None),
        "training_digest": None if training_table is None else table_digest(training_table),
        "windowing": windowing,
        # None: the windowing was inferred from the rows (or there was no table)
        "settings": None if settings is None else settings.to_dict(),
        "gate": gate_meta,
        "libraries": _library_versions(),
        "metadata": jsonable(dict(metadata or {})),
        "members": {name: _sha256(data) for name, data in members.items()},
    }
    try:
        json.dumps(manifest)
    except TypeError as err:
        raise ModelError(f"model metadata is not JSON-serialisable: {err}") from err
    path.parent.mkdir(parents=True, exist_ok=True)
    # under a temporary name, renamed when whole: a full disk leaves no cut model file
    with (
        atomic_path(path) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf,
    ):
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


def _gate_of(
    manifest: Mapping[str, Any], blob: bytes | None, path: str | Path
) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """The gate entry and arrays of a model file (its member already digest-checked)."""
    meta = manifest.get("gate")
    if not meta:
        return None
    if blob is None:
        raise ModelError(f"{path}: the manifest names a gate but {GATE_ARRAYS} is missing")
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
    return dict(meta), arrays


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a ``.tsm`` file, after checking the format (no member digests)."""
    with open_archive(path) as zf:
        return _manifest(zf, path)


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


def _read_members(path: str | Path) -> tuple[dict[str, Any], dict[str, bytes]]:
    """The checked manifest and every member's bytes (each digest verified)."""
    with open_archive(path) as zf:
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
    return manifest, data


def _model_content(
    data: Mapping[str, bytes], path: str | Path
) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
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
    return state, arrays, texts


class ModelFile:
    """A ``.tsm`` file opened and validated once: model, gate and windowing from one read.

    :meth:`open` checks the format, the manifest schema and every member's digest, and
    parses the plain content; nothing is rebuilt until asked (:meth:`estimator` imports
    scikit-learn, :meth:`runtime` does not).

    Attributes
    ----------
    path : Path
    manifest : dict
    state, arrays, texts
        The model's plain state (JSON), arrays (NPZ, no pickle) and text members.
    """

    def __init__(
        self,
        path: str | Path,
        manifest: dict[str, Any],
        state: dict[str, Any],
        arrays: dict[str, np.ndarray],
        texts: dict[str, str],
        gate_blob: bytes | None = None,
    ) -> None:
        self.path = Path(path)
        self.manifest = manifest
        self.state = state
        self.arrays = arrays
        self.texts = texts
        self._gate_blob = gate_blob
        self._estimator: Any = None
        self._runtime: Any = None
        self._compiled = False

    @classmethod
    def open(cls, path: str | Path) -> ModelFile:
        """Read and check ``path``.

        Raises
        ------
        ModelError
            Foreign file, unsupported format/version, malformed manifest, missing or extra
            member, digest mismatch, corrupt content, fitted state out of range (one line).
        """
        manifest, data = _read_members(path)
        state, arrays, texts = _model_content(data, path)
        model = cls(path, manifest, state, arrays, texts, data.get(GATE_ARRAYS))
        model.check_state()
        return model

    def check_state(self) -> None:
        """Refuse fitted state the kernels cannot run on (:mod:`.model_state`: T, trees,
        gate, filter parameters), one line naming the member, field and value; numpy only,
        so ``inspect`` runs it too; then the runtime model's answer to one window
        (:func:`check_model_answers`), for the kinds it compiles without scikit-learn."""
        from tracksense.classifiers.model_state import check_model_state

        try:
            check_model_state(self.manifest, self.state, self.arrays, self.gate_data())
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ModelError(f"{self.path}: malformed model state: {err!r}") from err
        except ModelError as err:
            raise ModelError(f"{self.path}: {err}") from err
        if self.runtime() is not None:  # what replay runs, so inspect refuses what it would
            check_model_answers(self._runtime, self.path)

    @property
    def kind(self) -> str:
        return str(self.manifest["kind"])

    @property
    def classes(self) -> list[str]:
        return [str(c) for c in self.manifest["classes"]]

    @property
    def feature_names(self) -> list[str]:
        return [str(n) for n in self.manifest["feature_names"]]

    @property
    def windowing(self) -> dict[str, float] | None:
        """Window length, hop [s] and context length the model was trained with."""
        return self.manifest.get("windowing")

    @property
    def settings(self) -> TableSettings | None:
        """The training table's extraction settings; None when the windowing was inferred
        (a table without settings) or the model was saved without a table."""
        data = self.manifest.get("settings")
        return None if data is None else TableSettings.from_dict(data, str(self.path))

    def estimator(self) -> Any:
        """The fitted estimator (scikit-learn API), rebuilt once and its answers checked."""
        if self._estimator is None:
            self._estimator = _rebuild(
                self.manifest, self.state, self.arrays, self.texts, self.path
            )
            check_model_answers(self._estimator, self.path)
        return self._estimator

    def runtime(self) -> Any:
        """The compiled runtime model (no scikit-learn); None for a kind it does not cover."""
        if not self._compiled:
            from tracksense.classifiers.runtime import compile_model_data

            try:
                self._runtime = compile_model_data(self.manifest, self.state, self.arrays)
            except (KeyError, TypeError, ValueError, IndexError) as err:
                raise ModelError(
                    f"{self.path}: cannot compile the {self.kind} model: {err}"
                ) from err
            self._compiled = True
        return self._runtime

    def live_model(self) -> Any:
        """What the live loop runs: the runtime model, else the estimator (physics); its
        answers checked, so an edited manifest stops here, not mid-run."""
        runtime = self.runtime()
        if runtime is None:
            return self.estimator()
        check_model_answers(runtime, self.path)
        return runtime

    def gate_data(self) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
        """The stored out-of-distribution gate (manifest entry and arrays), or None."""
        return _gate_of(self.manifest, self._gate_blob, self.path)

    def runtime_gate(self) -> Any:
        """The gate as a :class:`~tracksense.classifiers.runtime.RuntimeGate`, or None."""
        data = self.gate_data()
        if data is None:
            return None
        from tracksense.classifiers.runtime import RuntimeGate

        return RuntimeGate(*data)

    def live_options(self) -> dict[str, Any]:
        """The LiveClassifier options the file carries: ``trained_windowing``, ``gate``."""
        return {"trained_windowing": self.windowing, "gate": self.runtime_gate()}


def read_model_data(
    path: str | Path,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
    """The checked plain content of a ``.tsm`` file: manifest, state, arrays, texts.

    Nothing is rebuilt (no scikit-learn import); see :class:`ModelFile`.

    Raises
    ------
    ModelError
        Foreign file, unsupported format/version, missing or extra member, digest mismatch.
    """
    mf = ModelFile.open(path)
    return mf.manifest, mf.state, mf.arrays, mf.texts


def load_model(path: str | Path) -> Any:
    """Load a classifier written by :func:`save_model` (:meth:`ModelFile.estimator`).

    Raises
    ------
    ModelError
        Foreign file, unsupported format/version, missing or extra member, digest mismatch.
    """
    return ModelFile.open(path).estimator()


def _rebuild(
    manifest: Mapping[str, Any],
    state: dict[str, Any],
    arrays: dict[str, np.ndarray],
    texts: dict[str, str],
    path: str | Path,
) -> Any:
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
