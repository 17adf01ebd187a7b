"""The manifest of a ``.tsm`` model file: its schema, checked as a whole before use.

Every known key has a JSON type; the member table maps names to sha256 digests; feature
names and classes are flat lists of scalars; the windowing entry holds finite positive
seconds and a non-negative context length. The gate entry is only checked to be an
object or null (its content is the gate's own format, classifiers/gate.py).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

__all__ = ["MAX_MEMBERS", "REQUIRED_MEMBERS", "WINDOWING_KEYS", "manifest_problem"]

MAX_MEMBERS = 64
REQUIRED_MEMBERS = ("state.json", "arrays.npz")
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
    "settings": ((dict, type(None)), False),
    "gate": ((dict, type(None)), False),
    "libraries": ((dict,), False),
    "metadata": ((dict,), False),
    "members": ((dict,), True),
}
WINDOWING_KEYS = ("window_s", "hop_s", "context_windows")


def manifest_problem(manifest: Mapping[str, Any]) -> str | None:
    """What is wrong with a manifest's schema (checked as a whole), or None.

    Types of every known key, the member table (name -> sha256, the state and arrays
    present), feature names and classes (flat lists of scalars) and the windowing entry
    (finite positive seconds, a non-negative context length), the training table's
    settings (:class:`~tracksense.features.table.TableSettings`). The gate entry is only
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
    missing = [m for m in REQUIRED_MEMBERS if m not in members]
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
    return _windowing_problem(manifest.get("windowing")) or _settings_problem(
        manifest.get("settings")
    )


def _json_type(t: type) -> str:
    names = {dict: "object", list: "list", str: "string", bool: "boolean", int: "integer"}
    return "null" if t is type(None) else names.get(t, "number" if t is float else t.__name__)


def _windowing_problem(windowing: Mapping[str, Any] | None) -> str | None:
    if windowing is None:
        return None
    unknown = sorted(set(windowing) - set(WINDOWING_KEYS))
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


def _settings_problem(settings: Mapping[str, Any] | None) -> str | None:
    if settings is None:
        return None
    from tracksense.errors import FeatureError
    from tracksense.features.table import TableSettings

    try:
        TableSettings.from_dict(settings, "settings")
    except FeatureError as err:
        return str(err)
    return None
