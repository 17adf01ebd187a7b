"""``tracksense export-bn``: a Bayesian-network model file as BIF or XMLBIF, usable by pgmpy alone.

The network's feature nodes have discrete states ``b0 .. b{n-1}``; the file says how a raw
feature value becomes a state, as properties of each node (pgmpy's readers return them in
``model.nodes[node]``):

- ``feature``: the feature-table column the node reads;
- ``bin_edges``: the inner bin edges as a JSON list; the state of value x is ``b{i}`` with
  i = the number of edges <= x (``numpy.searchsorted(edges, x, side="right")``); a missing
  (NaN) feature is left out of the evidence.

The class node ``Terrain`` carries what turns the network's posterior into the model's
probabilities: ``temperature`` T and ``epsilon``, p = (1 - epsilon) softmax(log P / T) +
epsilon / K (T = 1, epsilon = 0 for an uncalibrated model); and the training windowing
(``window_s``, ``hop_s``, ``context_windows``) and tracksense version.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tracksense.errors import ModelError
from tracksense.pipeline.argtypes import output_file

__all__ = ["FORMATS", "add_export_bn_parser", "export_network", "run_export_bn"]

FORMATS = {".bif": "bif", ".xmlbif": "xmlbif", ".xml": "xmlbif"}


def _format_of(path: str | Path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ModelError(f"{path}: the output must end in .bif or .xmlbif (the format)")
    return FORMATS[suffix]


def _network_of(model_file: Any) -> tuple[Any, float, float]:
    """The fitted BayesNetClassifier of a model file, and its temperature and epsilon."""
    from tracksense.classifiers.bayesnet import BayesNetClassifier

    model = model_file.estimator()
    temperature, epsilon = 1.0, 0.0
    if model_file.kind == "calibrated":
        temperature, epsilon = float(model.temperature_), float(model.epsilon_)
        model = model.estimator_
    if not isinstance(model, BayesNetClassifier):
        raise ModelError(
            f"{model_file.path}: a {model_file.kind} model, not a Bayesian network "
            "(export-bn needs --classifier bayesnet)"
        )
    return model, temperature, epsilon


def export_network(model_path: str | Path, out: str | Path) -> Path:
    """Write the network of a ``.tsm`` file to ``out`` (.bif or .xmlbif) with its bin edges.

    Raises
    ------
    ModelError
        Not a Bayesian-network model, or an unknown output suffix (checked first).
    """
    from tracksense._version import __version__
    from tracksense.classifiers.bayesnet import CLASS_NODE
    from tracksense.classifiers.persistence import ModelFile

    fmt = _format_of(out)
    model_file = ModelFile.open(model_path)
    model, temperature, epsilon = _network_of(model_file)
    net = model.network().copy()
    names = [n for n, keep in zip(model.feature_names(), model.support_, strict=True) if keep]
    for node, feature, edges in zip(model.node_names_, names, model.bin_edges_, strict=True):
        net.nodes[node]["feature"] = str(feature)
        net.nodes[node]["bin_edges"] = json.dumps([float(e) for e in edges[1:-1]])
    terrain = net.nodes[CLASS_NODE]
    terrain["temperature"] = repr(temperature)
    terrain["epsilon"] = repr(epsilon)
    for key, value in (model_file.windowing or {}).items():
        terrain[key] = str(value)
    terrain["tracksense_version"] = __version__
    net.name = "tracksense_terrain"
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    import pgmpy.readwrite as rw

    if fmt == "bif":
        rw.BIFWriter(net).write(str(path))
    else:
        writer = rw.XMLBIFWriter(net)
        _every_property(writer, net)
        writer.write(str(path))
    return path


def _every_property(writer: Any, net: Any) -> None:
    """One PROPERTY element per node property: XMLBIFWriter (pgmpy 1.1) overwrites one
    element's text with each property in turn, keeping only the last."""
    from xml.etree import ElementTree as etree

    for var, element in writer.variables.items():
        for old in element.findall("PROPERTY"):
            element.remove(old)
        for key, value in net.nodes[var].items():
            etree.SubElement(element, "PROPERTY").text = f"{key} = {value}"


def add_export_bn_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "export-bn",
        help="write a Bayesian-network model as BIF/XMLBIF (with its bin edges)",
        description="Export the network of a bayesnet model file for pgmpy or other BN "
        "tools; each feature node carries its column name and bin edges, the Terrain node "
        "the calibration (temperature, epsilon) and the training windowing.",
    )
    p.add_argument("model", help="model file (.tsm) of --classifier bayesnet")
    p.add_argument("-o", "--output", type=output_file, required=True, help="net.bif or net.xmlbif")
    p.set_defaults(func=run_export_bn)


def run_export_bn(args: argparse.Namespace) -> int:
    _format_of(args.output)  # the suffix before the work
    path = export_network(args.model, args.output)
    print(f"{args.model} -> {path}")
    return 0
