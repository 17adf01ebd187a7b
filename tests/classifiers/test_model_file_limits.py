"""Hostile model files: size caps before inflating, the manifest schema checked as a whole."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_physics import TRUTH, physics_table

from tracksense.classifiers import model_archive
from tracksense.classifiers.persistence import (
    MAX_MEMBER_BYTES,
    load_model,
    load_npz,
    read_manifest,
    save_model,
)
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.errors import ModelError


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    table = physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 2)], seed=3)
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    return save_model(model, tmp_path_factory.mktemp("m") / "m.tsm", training_table=table)


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _with_manifest(src: Path, dst: Path, edit) -> Path:
    members = _members(src)
    manifest = json.loads(members["manifest.json"])
    members["manifest.json"] = json.dumps(edit(manifest)).encode()
    return _write(dst, members)


def _one_line_error(path: Path) -> str:
    with pytest.raises(ModelError) as err:
        load_model(path)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    return text


def _set(key, value):
    def edit(manifest):
        manifest[key] = value
        return manifest

    return edit


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("members", ["state.json", "arrays.npz"], "members must be object"),
        ("members", None, "members must be object"),
        ("members", {"state.json": 5, "arrays.npz": "x"}, "no sha256"),
        ("windowing", {"window_s": "ten"}, "windowing.window_s must be a number"),
        ("windowing", {"window_s": -1.0}, "finite number of seconds > 0"),
        ("windowing", {"window_s": float("inf")}, "finite number of seconds > 0"),
        ("windowing", {"context_windows": 1.5}, "integer >= 0"),
        ("windowing", {"frames": 3}, "unknown key"),
        ("windowing", [10.0, 5.0], "windowing must be object or null"),
        ("gate", [1, 2], "gate must be object or null"),
        ("gate", "yes", "gate must be object or null"),
        ("classes", [["a"], ["b"]], "classes must be a list of names"),
        ("classes", [], "classes is empty"),
        ("n_features_in", True, "n_features_in must be integer, not boolean"),
        ("params", [], "params must be object"),
        ("feature_names", "abc", "feature_names must be list"),
    ],
)
def test_a_malformed_manifest_entry_is_one_model_error(model_file, tmp_path, key, value, words):
    bad = _with_manifest(model_file, tmp_path / "bad.tsm", _set(key, value))
    assert words in _one_line_error(bad)
    with pytest.raises(ModelError):  # the manifest reader checks the same schema
        read_manifest(bad)


def test_missing_keys_and_deep_nesting_are_one_model_error(model_file, tmp_path):
    def drop_params(manifest):
        del manifest["params"]
        return manifest

    assert "missing key 'params'" in _one_line_error(
        _with_manifest(model_file, tmp_path / "a.tsm", drop_params)
    )
    members = _members(model_file)
    members["manifest.json"] = b"[" * 100_000 + b"]" * 100_000
    assert "manifest.json" in _one_line_error(_write(tmp_path / "b.tsm", members))
    # a state nested too deeply for json, listed with its true digest
    members = _members(model_file)
    state = b"[" * 100_000 + b"]" * 100_000
    members["state.json"] = state
    manifest = json.loads(members["manifest.json"])
    manifest["members"]["state.json"] = hashlib.sha256(state).hexdigest()
    members["manifest.json"] = json.dumps(manifest).encode()
    assert "nested too deeply" in _one_line_error(_write(tmp_path / "c.tsm", members))


def test_a_gate_object_passes_the_manifest_check(model_file, tmp_path):
    # the gate's own content is the gate's format: the manifest check only wants an object
    ok = _with_manifest(model_file, tmp_path / "g.tsm", _set("gate", {"anything": 1}))
    assert read_manifest(ok)["gate"] == {"anything": 1}


def test_a_member_inflating_beyond_the_cap_is_refused_before_inflating(model_file, tmp_path):
    """A ~260 KB file listing a 257 MiB member (with its true digest) costs no inflation."""
    from model_bomb import write_member_bomb

    bomb = write_member_bomb(model_file, tmp_path / "bomb.tsm", MAX_MEMBER_BYTES + (1 << 20))
    assert bomb.stat().st_size < 2 << 20
    assert "declares" in _one_line_error(bomb)


def test_the_cap_is_read_at_load_time(model_file, monkeypatch):
    monkeypatch.setattr(model_archive, "MAX_MEMBER_BYTES", 1024)
    # the arrays member of a GBM is larger than 1 KiB: refused from its declared size
    assert "at most 1024" in _one_line_error(model_file)


def test_an_npz_entry_claiming_more_than_it_holds_is_refused():
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**9,)}
    entry = io.BytesIO()
    np.lib.format.write_array_header_1_0(entry, header)
    entry.write(bytes(32))  # 4 values, not 10**9
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("a.npy", entry.getvalue())
    with pytest.raises(ValueError, match="claims 8000000000 bytes"):
        load_npz(buf.getvalue())
    good = io.BytesIO()
    np.savez(good, a=np.zeros(4))
    assert load_npz(good.getvalue())["a"].shape == (4,)
