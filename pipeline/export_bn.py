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
(``window_s``, ``hop_s``, ``context_windows``) and tracksense version. Its states are the
model's terrain labels verbatim (UTF-8 file), as pgmpy's readers return them; a label a
format cannot carry is refused in one line rather than renamed.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tracksense.errors import ModelError, UsageError
from tracksense.outputs import atomic_path
from tracksense.pipeline.argtypes import output_file

__all__ = ["FORMATS", "add_export_bn_parser", "export_network", "run_export_bn"]

FORMATS = {".bif": "bif", ".xmlbif": "xmlbif", ".xml": "xmlbif"}


def _format_of(path: str | Path) -> str:
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise UsageError(f"{path}: the output must end in .bif or .xmlbif (the format)")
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
        Not a Bayesian-network model, an unknown output suffix (checked first), or a terrain
        label the format cannot carry so that pgmpy's reader returns it unchanged (BIF: a
        comma, ``;{})"``, a comment marker or surrounding spaces; XMLBIF: control characters).
        The text is read back with pgmpy's reader before the file is written.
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
    _refuse_unwritable_labels([str(c) for c in model.classes_], fmt)
    text = _render(net, fmt)
    _check_round_trip(net, text, fmt)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:  # a failed write leaves neither a cut file nor its temp
        tmp.write_text(text, encoding="utf-8")  # pgmpy's writers use the locale's encoding
    return path


# pgmpy's BIFReader (1.1) drops quotes and comments, splits the state list on commas,
# strips each state and ends a CPD row's states at ')': a BIF state cannot hold these.
_BIF_UNSAFE = (",", ";", "{", "}", ")", '"', "//", "/*", "\n", "\r")
# XML 1.0 has no encoding for control characters other than tab and newlines.
_XML_UNSAFE = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def _unwritable(label: str, fmt: str) -> bool:
    if not label or label != label.strip():
        return True
    if fmt == "bif":
        return any(c in label for c in _BIF_UNSAFE)
    return _XML_UNSAFE.search(label) is not None


def _refuse_unwritable_labels(labels: list[str], fmt: str) -> None:
    bad = [label for label in labels if _unwritable(label, fmt)]
    if bad:
        hint = (
            " (XMLBIF can: use .xmlbif)"
            if fmt == "bif" and not any(_unwritable(b, "xmlbif") for b in bad)
            else ""
        )
        raise ModelError(
            f"terrain label(s) {', '.join(repr(b) for b in bad)} cannot be a {fmt.upper()} "
            f"state that pgmpy reads back unchanged{hint}"
        )


def _render(net: Any, fmt: str) -> str:
    """The file's text from pgmpy's writer, state names verbatim."""
    import pgmpy.readwrite as rw

    if fmt == "bif":
        return str(rw.BIFWriter(net))
    with _quiet_pgmpy():  # its renaming warning: the names are put back below
        writer = rw.XMLBIFWriter(net)
    _every_property(writer, net)
    _verbatim_states(writer, net)
    return str(writer)


@contextmanager
def _quiet_pgmpy() -> Iterator[None]:
    from pgmpy.global_vars import logger

    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _verbatim_states(writer: Any, net: Any) -> None:
    """XMLBIFWriter (pgmpy 1.1) turns every character outside [A-Za-z0-9_] of a state into
    '_' ('schnee-ü' -> 'schnee_'), which can merge two labels; XMLBIF's OUTCOME is plain
    text (the format's DTD) and XMLBIFReader reads it verbatim, so the names are restored."""
    for var, outcomes in writer.states.items():
        names = net.get_cpds(var).state_names[var]
        for element, name in zip(outcomes, names, strict=True):
            element.text = str(name)


def _check_round_trip(net: Any, text: str, fmt: str) -> None:
    """Read the text back with pgmpy's own reader: the same nodes, states, tables and
    feature properties, or a one-line refusal (never a file that reads back different)."""
    import pgmpy.readwrite as rw

    try:
        if fmt == "bif":
            back = rw.BIFReader(string=text, include_properties=True).get_model()
        else:
            back = rw.XMLBIFReader(string=text).get_model()
        differ = [
            node
            for node in net.nodes
            if node not in back.nodes
            or back.get_cpds(node) != net.get_cpds(node)
            or back.nodes[node].get("feature") != net.nodes[node].get("feature")
        ]
    except Exception as exc:  # any reader failure: the file would be unreadable
        raise ModelError(f"pgmpy cannot read the {fmt.upper()} it wrote: {exc}") from exc
    if differ:
        raise ModelError(
            f"pgmpy reads node(s) {', '.join(map(str, differ))} of the {fmt.upper()} back "
            "different from the model (a label or feature name the format cannot carry)"
        )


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
