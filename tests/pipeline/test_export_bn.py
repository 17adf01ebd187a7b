"""export-bn: a BIF/XMLBIF file that pgmpy alone turns into the model's predictions."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest

pytestmark = pytest.mark.slow

MEANS = {"asphalt": (1.16, 21.2, 10.7), "mud": (1.33, 24.0, -6.8), "sand": (1.27, 26.2, 10.4)}
FEATURES = ["current_mean", "current_psd_db", "acc_h1_db"]


def _table(seed: int = 0, per_run: int = 12, runs: int = 4) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for r in range(runs * len(MEANS)):
        label = list(MEANS)[r % len(MEANS)]
        for w in range(per_run):
            x = np.asarray(MEANS[label]) + rng.normal(size=3) * (0.05, 1.0, 3.0)
            rows.append((f"run{r:02d}", label, 5.0 * w, *x))
    df = pd.DataFrame(rows, columns=["recording", "label", "t_start", *FEATURES])
    df["t_end"] = df["t_start"] + 10.0
    df["valid"] = True
    df.loc[rng.random(len(df)) < 0.15, "acc_h1_db"] = np.nan  # missing evidence
    return df


def _file_proba(path, X: pd.DataFrame) -> tuple[list[str], np.ndarray]:
    """Class probabilities from the exported file alone (pgmpy reader + inference)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        from pgmpy.inference import VariableElimination
        from pgmpy.readwrite import BIFReader, XMLBIFReader

    if str(path).endswith(".bif"):
        net = BIFReader(str(path), include_properties=True).get_model()
    else:
        net = XMLBIFReader(str(path)).get_model()
    props = {n: dict(net.nodes[n]) for n in net.nodes}
    terrain = props["Terrain"]
    T, eps = float(terrain["temperature"]), float(terrain["epsilon"])
    ve = VariableElimination(net)
    classes = None
    out = []
    for _, row in X.iterrows():
        evidence = {}
        for node, p in props.items():
            if "feature" not in p:
                continue
            x = row[p["feature"]]
            if np.isfinite(x):
                edges = np.asarray(json.loads(p["bin_edges"]), dtype=float)
                evidence[node] = f"b{int(np.searchsorted(edges, x, side='right'))}"
        q = ve.query(["Terrain"], evidence=evidence, show_progress=False)
        classes = classes or list(q.state_names["Terrain"])
        z = np.log(np.asarray(q.values, dtype=float)) / T
        p = np.exp(z - z.max())
        out.append((1 - eps) * p / p.sum() + eps / len(p))
    return classes, np.array(out)


@pytest.mark.parametrize(
    ("calibrated", "suffix"), [(False, ".bif"), (True, ".xmlbif"), (False, ".xmlbif")]
)
def test_exported_network_reproduces_the_model(tmp_path, calibrated, suffix):
    from tracksense.classifiers.bayesnet import BayesNetClassifier
    from tracksense.classifiers.calibration import TemperatureScaledClassifier
    from tracksense.classifiers.persistence import load_model, save_model
    from tracksense.pipeline.cli import main

    table = _table()
    model = BayesNetClassifier(features=FEATURES, structure="tan", n_bins=4)
    if calibrated:
        model = TemperatureScaledClassifier(model, inner_folds=3)
    model.fit(table, table["label"].to_numpy())
    path = save_model(model, tmp_path / "bn.tsm", training_table=table)
    out = tmp_path / f"net{suffix}"
    assert main(["export-bn", str(path), "-o", str(out)]) == 0
    test = _table(seed=1, runs=1)
    classes, from_file = _file_proba(out, test)
    expected = load_model(path).predict_proba(test)
    order = [classes.index(str(c)) for c in model.classes_]
    np.testing.assert_allclose(from_file[:, order], expected, rtol=0, atol=1e-9)
    assert (model.classes_[from_file[:, order].argmax(axis=1)] == model.predict(test)).all()


def test_export_bn_refuses_other_models_and_suffixes(tmp_path, capsys):
    from tracksense.classifiers.persistence import save_model
    from tracksense.classifiers.reference import GradientBoostingReference
    from tracksense.pipeline.cli import main

    table = _table()
    gbm = GradientBoostingReference(features=FEATURES, max_iter=5).fit(table)
    path = save_model(gbm, tmp_path / "gbm.tsm", training_table=table)
    assert main(["export-bn", str(path), "-o", str(tmp_path / "n.bif")]) == 1
    assert "not a Bayesian network" in capsys.readouterr().err
    assert main(["export-bn", str(path), "-o", str(tmp_path / "n.txt")]) == 2  # a usage error
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and ".bif or .xmlbif" in err


UNUSUAL = {"asphalt": "schnee-ü", "mud": "Schnee ❄", "sand": "wet snow 手"}


def _unusual_model(tmp_path, labels: dict[str, str]):
    from tracksense.classifiers.bayesnet import BayesNetClassifier
    from tracksense.classifiers.persistence import save_model

    table = _table()
    table["label"] = table["label"].map(labels)
    model = BayesNetClassifier(features=FEATURES, structure="tan", n_bins=4)
    model.fit(table, table["label"].to_numpy())
    return model, save_model(model, tmp_path / "bn.tsm", training_table=table)


@pytest.mark.parametrize("suffix", [".bif", ".xmlbif"])
def test_labels_survive_the_round_trip_through_pgmpy(tmp_path, suffix):
    """QA 4: XMLBIF renamed 'schnee-ü' to 'schnee_'; states read back must be the classes."""
    from tracksense.classifiers.persistence import load_model
    from tracksense.pipeline.cli import main

    model, path = _unusual_model(tmp_path, UNUSUAL)
    out = tmp_path / f"net{suffix}"
    assert main(["export-bn", str(path), "-o", str(out)]) == 0
    classes, from_file = _file_proba(out, _table(seed=1, runs=1).assign(label="x"))
    assert classes == [str(c) for c in model.classes_]
    expected = load_model(path).predict_proba(_table(seed=1, runs=1))
    np.testing.assert_allclose(from_file, expected, rtol=0, atol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        from pgmpy.readwrite import BIFReader, XMLBIFReader
    reader = BIFReader(str(out)) if suffix == ".bif" else XMLBIFReader(str(out))
    states = reader.get_model().states
    for node in model.node_names_:  # the feature nodes' bins, too
        assert states[node] == [f"b{i}" for i in range(len(states[node]))]


def test_a_label_bif_cannot_carry_is_refused_and_xmlbif_keeps_it(tmp_path, capsys):
    """QA 4: 'Sand, dry' gave a BIF declaring 4 states and listing 5, exit 0."""
    from tracksense.pipeline.cli import main

    model, path = _unusual_model(tmp_path, {**UNUSUAL, "sand": "Sand, dry"})
    bif = tmp_path / "net.bif"
    assert main(["export-bn", str(path), "-o", str(bif)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'Sand, dry'" in err and "BIF" in err
    assert not bif.exists() and list(tmp_path.iterdir()) == [path]
    xml = tmp_path / "net.xmlbif"
    assert main(["export-bn", str(path), "-o", str(xml)]) == 0
    classes, _ = _file_proba(xml, _table(seed=1, runs=1))
    assert classes == [str(c) for c in model.classes_] and "Sand, dry" in classes
