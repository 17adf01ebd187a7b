"""Model files: identical predictions after a round trip; tampered/foreign files refused."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from test_physics import TRUTH, physics_table

from tracksense.classifiers.bayesnet import BayesNetClassifier
from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.persistence import load_model, read_manifest, save_model
from tracksense.classifiers.physics import PhysicsHypothesisClassifier
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.errors import ModelError


@pytest.fixture(scope="module")
def ptable():
    return physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 2)], seed=7)


MODELS = {
    "gbm": lambda: GradientBoostingReference(max_iter=20, n_threads=1),
    "bayesnet": lambda: BayesNetClassifier("full", structure="tan"),
    "physics": lambda: PhysicsHypothesisClassifier(max_nfev=10),
    "calibrated": lambda: TemperatureScaledClassifier(BayesNetClassifier("full")),
}


@pytest.mark.parametrize("kind", list(MODELS))
def test_round_trip_gives_identical_predict_proba(tmp_path, ptable, kind):
    model = MODELS[kind]().fit(ptable)
    path = save_model(model, tmp_path / "m", metadata={"note": "test"}, training_table=ptable)
    assert path.suffix == ".tsm"
    back = load_model(path)
    assert np.array_equal(back.predict_proba(ptable), model.predict_proba(ptable))
    assert list(back.classes_) == list(model.classes_)
    man = read_manifest(path)
    assert man["kind"] == kind and man["metadata"] == {"note": "test"}
    assert len(man["training_digest"]) == 64 and "numpy" in man["libraries"]
    with zipfile.ZipFile(path) as zf:
        assert not any(n.endswith((".pkl", ".pickle")) for n in zf.namelist())


def _rewrite(src, dst, name, data):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            zout.writestr(item, data if item == name else zin.read(item))


def test_tampered_foreign_and_wrong_format_files_are_refused(tmp_path, ptable):
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(ptable)
    path = save_model(model, tmp_path / "m.tsm")
    tampered = tmp_path / "t.tsm"
    _rewrite(path, tampered, "state.json", b'{"x": 1}')
    with pytest.raises(ModelError, match="modified"):
        load_model(tampered)
    foreign = tmp_path / "f.tsm"
    foreign.write_bytes(b"\x80\x04K\x01.")  # a pickle
    with pytest.raises(ModelError, match="not a tracksense model"):
        load_model(foreign)
    man = json.loads(zipfile.ZipFile(path).read("manifest.json"))
    man["version"] = 99
    wrong = tmp_path / "w.tsm"
    _rewrite(path, wrong, "manifest.json", json.dumps(man).encode())
    with pytest.raises(ModelError, match="version 99"):
        load_model(wrong)
    with pytest.raises(ModelError, match="unfitted"):
        save_model(GradientBoostingReference(), tmp_path / "u.tsm")


def test_a_tampered_gate_is_refused_in_one_line(tmp_path, ptable):
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.runtime import load_runtime_gate

    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(ptable)
    path = save_model(model, tmp_path / "m.tsm", gate=DistanceGate().fit(ptable))
    assert load_runtime_gate(path) is not None
    tampered = tmp_path / "t.tsm"
    _rewrite(path, tampered, "gate.npz", zipfile.ZipFile(path).read("arrays.npz"))
    with pytest.raises(ModelError, match=r"gate\.npz was modified") as err:
        load_runtime_gate(tampered)
    assert "\n" not in str(err.value)
    with pytest.raises(ModelError, match="modified"):  # the model itself checks it too
        load_model(tampered)
    with pytest.raises(ModelError, match="unfitted"):
        save_model(model, tmp_path / "u.tsm", gate=DistanceGate())


def test_model_file_opens_once_and_carries_the_table_settings(tmp_path, ptable):
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import ModelFile
    from tracksense.features.table import TableSettings, attach_settings

    settings = TableSettings(1.7, 0.85, 0, "husky", "0123456789abcdef", "0.1.0")
    table = attach_settings(ptable.copy(), settings)
    model = GradientBoostingReference(max_iter=5, n_threads=1).fit(table)
    path = save_model(
        model, tmp_path / "m.tsm", training_table=table, gate=DistanceGate().fit(table)
    )
    mf = ModelFile.open(path)
    assert mf.settings == settings
    assert mf.windowing == {"window_s": 1.7, "hop_s": 0.85, "context_windows": 0}
    assert np.array_equal(mf.estimator().predict_proba(table), model.predict_proba(table))
    runtime = mf.runtime()
    assert np.allclose(
        runtime.predict_proba(table[runtime.feature_names()].to_numpy()),
        model.predict_proba(table),
        rtol=0,
        atol=1e-12,
    )
    assert mf.live_options()["gate"].feature_names == mf.gate_data()[0]["features"]
    # edited settings in the manifest: refused in one line when opened
    man = json.loads(zipfile.ZipFile(path).read("manifest.json"))
    man["settings"]["hop_s"] = -1
    bad = tmp_path / "bad.tsm"
    _rewrite(path, bad, "manifest.json", json.dumps(man).encode())
    with pytest.raises(ModelError, match="hop_s must be > 0"):
        ModelFile.open(bad)
