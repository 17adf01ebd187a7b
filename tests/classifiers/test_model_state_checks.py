"""A model file whose state was edited and its member digests recomputed (so the digest
check passes) is refused when opened, one line naming the member, field and value: the
calibration, the boosting trees, the gate, the Bayesian network and the filter parameters
(QA damaged-inputs 3, 17). ``inspect`` runs the same checks."""

from __future__ import annotations

import hashlib
import io
import json
import re
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tracksense.classifiers.bayesnet import BayesNetClassifier
from tracksense.classifiers.calibration import TemperatureScaledClassifier
from tracksense.classifiers.gate import DistanceGate
from tracksense.classifiers.model_state import physics_problem
from tracksense.classifiers.persistence import ModelFile, load_model, save_model
from tracksense.classifiers.reference import GradientBoostingReference
from tracksense.classifiers.runtime import load_live_model, load_runtime_gate
from tracksense.errors import ModelError
from tracksense.pipeline.cli import main


@pytest.fixture(scope="module")
def gbm_file(table, tmp_path_factory) -> Path:
    model = TemperatureScaledClassifier(GradientBoostingReference(max_iter=8, n_threads=1))
    model.fit(table)
    gate = DistanceGate(quantile=0.95).fit(table)
    path = tmp_path_factory.mktemp("state") / "gbm.tsm"
    return save_model(model, path, training_table=table, gate=gate)


@pytest.fixture(scope="module")
def bn_file(table, tmp_path_factory) -> Path:
    model = BayesNetClassifier("full").fit(table)
    return save_model(model, tmp_path_factory.mktemp("state") / "bn.tsm", training_table=table)


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _npz(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob)) as a:
        return {k: a[k].copy() for k in a.files}


def _tamper(src: Path, dst: Path, member: str, edit: Callable[[object], None]) -> Path:
    """``src`` with ``member`` edited by ``edit`` (in place), every digest recomputed."""
    mem = _members(src)
    if member.endswith(".npz"):
        arrays = _npz(mem[member])
        edit(arrays)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        mem[member] = buf.getvalue()
    else:
        data = json.loads(mem[member])
        edit(data)
        mem[member] = json.dumps(data).encode()
    man = json.loads(mem["manifest.json"])
    man["members"] = {
        n: hashlib.sha256(d).hexdigest() for n, d in mem.items() if n != "manifest.json"
    }
    mem["manifest.json"] = json.dumps(man).encode()
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
        for name, data in mem.items():
            out.writestr(name, data)
    return dst


def _set(key: str, value: object) -> Callable[[dict], None]:
    return lambda d: d.__setitem__(key, value)


def _first_split(a: dict) -> int:
    return int(np.flatnonzero(a["nodes"]["is_leaf"] == 0)[0])


def _self_child(a: dict) -> None:
    i = _first_split(a)
    a["nodes"]["left"][i] = a["nodes"]["right"][i] = i  # a cycle: the walk would never leave


def _shared_child(a: dict) -> None:
    i = _first_split(a)
    a["nodes"]["right"][i] = a["nodes"]["left"][i]  # two edges to one node: not a tree


def _deep(a: dict) -> None:
    a["nodes"]["depth"][a["nodes"]["is_leaf"] == 1] = 10**9  # would stretch the walk


def _cov_negdef(g: dict) -> None:
    g["covariances"][:] = -np.eye(g["covariances"].shape[1])


def _cov_asym(g: dict) -> None:
    g["covariances"][0, 0, 1] += 1.0


GBM_CASES = {
    "temperature_zero": (
        "state.json",
        _set("temperature", 0.0),
        r"state.json: temperature .* 0\.0$",
    ),
    "temperature_neg": ("state.json", _set("temperature", -1e308), r"temperature .*-1e\+308"),
    "temperature_nan": ("state.json", _set("temperature", float("nan")), r"temperature .*nan"),
    "epsilon_5": ("state.json", _set("epsilon", 5.0), r"state.json: epsilon .*\[0, 0\.5\], not 5"),
    "fallback_2": ("state.json", _set("decision_fallback", 2.0), r"decision_fallback .* 2\.0"),
    "inner_kind": ("state.json", _set("inner_kind", "os.system"), r"inner_kind 'os.system'"),
    "inner_classes": ("state.json", _set("inner_classes", ["x", "y"]), r"inner_classes \['x'"),
    "baseline_inf": (
        "arrays.npz",
        lambda a: a["baseline"].__setitem__(slice(None), np.inf),
        r"arrays.npz: baseline\[0, 0\] is inf",
    ),
    "leaf_nan": (
        "arrays.npz",
        lambda a: a["nodes"]["value"].__setitem__(slice(None), np.nan),
        r"arrays.npz: nodes\[0\]\.value is nan",
    ),
    "self_child": ("arrays.npz", _self_child, r"nodes\[\d+\]\.left = \d+ .*later node"),
    "shared_child": ("arrays.npz", _shared_child, r"child of (2|0) splits"),
    "deep": ("arrays.npz", _deep, r"depth = 1000000000"),
    "sizes_neg": (
        "arrays.npz",
        lambda a: a["tree_sizes"].__setitem__(0, -3),
        r"tree_sizes\[0\] = -3 is negative",
    ),
    "sizes_big": (
        "arrays.npz",
        lambda a: a["tree_sizes"].__setitem__(0, 10**6),
        r"tree_sizes sum to \d+, nodes holds",
    ),
    "feature_oob": (
        "arrays.npz",
        lambda a: a["nodes"]["feature_idx"].__setitem__(a["nodes"]["is_leaf"] == 0, 10**6),
        r"feature_idx = 1000000 .*not in \[0, ",
    ),
    "gate_scale_zero": (
        "gate.npz",
        lambda g: g["scale"].__setitem__(slice(None), 0.0),
        r"gate.npz: scale\[0\] = 0\.0, must be > 0",
    ),
    "gate_cov_nan": (
        "gate.npz",
        lambda g: g["covariances"].__setitem__(slice(None), np.nan),
        r"gate.npz: covariances\[0, 0, 0\] is nan",
    ),
    "gate_cov_negdef": ("gate.npz", _cov_negdef, r"covariances\[0\] is not positive definite"),
    "gate_cov_asym": ("gate.npz", _cov_asym, r"covariances\[0\] is not symmetric"),
    "dwell_neg": (
        "manifest.json",
        lambda m: m["params"].__setitem__("dwell_s", -1.0),
        r"manifest.json: params.dwell_s .*-1\.0",
    ),
    "dwell_nan": (
        "manifest.json",
        lambda m: m["params"].__setitem__("dwell_s", float("nan")),
        r"params.dwell_s .*nan",
    ),
    "kind_physics": (
        "manifest.json",
        _set("kind", "physics"),
        r"state.json: hypotheses is missing",
    ),
    "gate_threshold": (
        "manifest.json",
        lambda m: m["gate"].__setitem__("threshold", -1.0),
        r"gate.threshold .*-1\.0",
    ),
}


def _assert_refused(path: Path, pattern: str, capsys) -> None:
    with pytest.raises(ModelError) as err:
        ModelFile.open(path)
    line = str(err.value)
    assert "\n" not in line and line.startswith(f"{path}: ")
    assert re.search(pattern, line), line
    # replay/live (runtime and gate) and the estimator refuse it the same way
    for load in (load_live_model, load_runtime_gate, load_model):
        with pytest.raises(ModelError, match="^" + re.escape(str(path))):
            load(path)
    assert main(["inspect", str(path)]) == 1
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and line in lines[0] and "Traceback" not in out.err
    assert out.out == ""


def test_the_untouched_file_opens_and_inspects(gbm_file, bn_file, capsys) -> None:
    for path in (gbm_file, bn_file):
        ModelFile.open(path).live_model()
        assert main(["inspect", str(path)]) == 0
        assert "model " in capsys.readouterr().out
    same = _tamper(gbm_file, gbm_file.with_name("same.tsm"), "state.json", lambda s: None)
    assert main(["inspect", str(same)]) == 0  # recomputed digests alone are no problem


@pytest.mark.parametrize("case", list(GBM_CASES))
def test_tampered_calibrated_gbm_state_is_one_line(gbm_file, tmp_path, capsys, case) -> None:
    member, edit, pattern = GBM_CASES[case]
    bad = _tamper(gbm_file, tmp_path / f"{case}.tsm", member, edit)
    _assert_refused(bad, pattern, capsys)


def _cpd_nan(a: dict) -> None:
    key = next(k for k in a if k.startswith("cpd::"))
    a[key][...] = np.nan


def _edges_unordered(a: dict) -> None:
    key = next(k for k in a if k.startswith("edges::") and len(a[k]) > 3)
    a[key][:] = a[key][::-1].copy()


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (_cpd_nan, r"arrays.npz: cpd::.* not probabilities"),
        (_edges_unordered, r"edges::\d+ must be ordered"),
    ],
)
def test_tampered_bayesnet_tables_are_one_line(bn_file, tmp_path, capsys, edit, pattern) -> None:
    bad = _tamper(bn_file, tmp_path / "bn_bad.tsm", "arrays.npz", edit)
    _assert_refused(bad, pattern, capsys)


def test_physics_parameters_and_arrays_are_checked() -> None:
    ok = {"log_prior": np.array([-1.0, -np.inf]), "emp_coef": np.array([np.nan, 1.0])}
    assert physics_problem({"kappa": 2.0, "switching_eps": 0.02}, ok) is None
    assert "params.kappa" in physics_problem({"kappa": -1.0}, ok)
    assert "params.switching_eps" in physics_problem({"switching_eps": 1.0}, ok)
    assert "emp_var holds inf" in physics_problem({}, {**ok, "emp_var": np.array([np.inf])})
    assert "log_prior holds nan" in physics_problem({}, {"log_prior": np.array([np.nan])})


def test_the_checks_import_neither_scikit_learn_nor_pgmpy(gbm_file) -> None:
    """inspect stays fast: opening (and so checking) a file needs numpy only."""
    code = (
        "import sys; from tracksense.classifiers.persistence import ModelFile; "
        f"ModelFile.open({str(gbm_file)!r}); "
        "print(sorted(m for m in ('sklearn', 'pgmpy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _unknown_parent(st: dict) -> None:
    st["parents"][st["node_names"][0]] = ["Terrain", "no_such_node"]


def test_a_bayesnet_file_replay_would_refuse_is_refused_by_inspect(bn_file, tmp_path, capsys):
    """The runtime model's answer is checked on opening: a class list edited in the
    manifest (not covered by the digests) is refused by inspect as replay refuses it."""
    short = _tamper(
        bn_file,
        tmp_path / "short.tsm",
        "manifest.json",
        lambda m: m.update(classes=m["classes"][:2]),
    )
    _assert_refused(short, r"probabilities for the 2 classes of its manifest", capsys)
    parent = _tamper(bn_file, tmp_path / "parent.tsm", "state.json", _unknown_parent)
    _assert_refused(parent, r"state.json: parents of .* unknown node\(s\) no_such_node", capsys)


@pytest.fixture(scope="module")
def calibrated_physics_file(tmp_path_factory) -> Path:
    from test_physics import TRUTH, VEHICLE, physics_table

    from tracksense.classifiers.physics import PhysicsHypothesisClassifier

    train = physics_table([(f"r{i}", lab) for i, lab in enumerate(list(TRUTH) * 3)], seed=3)
    train["t_end"] = train["t_start"] + 10.0
    model = TemperatureScaledClassifier(
        PhysicsHypothesisClassifier(VEHICLE, max_nfev=10), inner_folds=3, dwell_s=60.0
    ).fit(train)
    return save_model(model, tmp_path_factory.mktemp("state") / "phys.tsm", training_table=train)


def _inner(key: str, value: object) -> Callable[[dict], None]:
    return lambda st: st["inner_params"].__setitem__(key, value)


@pytest.mark.parametrize(
    ("key", "value", "pattern"),
    [
        ("switching_eps", 1.5, r"state.json: inner_params.switching_eps .*\[0, 1\), not 1\.5"),
        ("kappa", -1.0, r"state.json: inner_params.kappa .*not -1\.0"),
        ("kappa", 0.0, r"state.json: inner_params.kappa .*not 0\.0"),
    ],
)
def test_a_calibrated_physics_banks_own_params_are_checked(
    calibrated_physics_file, tmp_path, capsys, key, value, pattern
) -> None:
    """The wrapper's params (manifest.json) are not the bank's: its kappa and switching_eps
    are read from state.json's inner_params (review clf 1: replay printed NaN)."""
    assert main(["inspect", str(calibrated_physics_file)]) == 0
    capsys.readouterr()
    bad = _tamper(calibrated_physics_file, tmp_path / "bad.tsm", "state.json", _inner(key, value))
    _assert_refused(bad, pattern, capsys)


def test_every_wrapped_kinds_params_are_checked(gbm_file, bn_file, table, tmp_path, capsys) -> None:
    """A calibrated model's inner_params: an object, for a network an inference mode it has."""
    bad = _tamper(
        gbm_file, tmp_path / "gbm.tsm", "state.json", lambda st: st.update(inner_params=[])
    )
    _assert_refused(bad, r"state.json: inner_params must be an object", capsys)
    calibrated = TemperatureScaledClassifier(BayesNetClassifier("full"), inner_folds=3)
    path = save_model(calibrated.fit(table), tmp_path / "cbn.tsm", training_table=table)
    assert main(["inspect", str(path)]) == 0
    capsys.readouterr()
    bad = _tamper(path, tmp_path / "cbn_bad.tsm", "state.json", _inner("inference", "magic"))
    _assert_refused(bad, r"state.json: inner_params.inference must be one of .*'magic'", capsys)
    plain = _tamper(
        bn_file,
        tmp_path / "bn_bad.tsm",
        "manifest.json",
        lambda m: m["params"].update(inference="magic"),
    )
    _assert_refused(plain, r"manifest.json: params.inference must be one of .*'magic'", capsys)


def test_a_posterior_that_is_not_finite_is_refused_not_reported() -> None:
    """Belt and braces behind the file checks: a filter that computes NaN stops the run in
    one line, never a decision (valid or not) whose probabilities are NaN (not JSON)."""
    from types import SimpleNamespace

    from tracksense.pipeline.live_core import LiveClassifier

    nan = SimpleNamespace(update=lambda proba, valid, row=None: np.array([np.nan, 0.5, 0.5]))
    with pytest.raises(ModelError, match=r"window ending at 12\.500 s .*not finite") as err:
        LiveClassifier._update(SimpleNamespace(filter=nan), 12.5, None, False)
    assert "\n" not in str(err.value)
    ok = SimpleNamespace(update=lambda proba, valid, row=None: [0.2, 0.3, 0.5])
    post = LiveClassifier._update(SimpleNamespace(filter=ok), 1.0, [0.2, 0.3, 0.5], True)
    assert post.tolist() == [0.2, 0.3, 0.5]
