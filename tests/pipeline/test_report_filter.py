"""The report names what was evaluated: the filter that made the decisions and its settings,
the windows the figures count, the figures without single-run classes, the digests."""

from __future__ import annotations

import html
import re
import sys
from pathlib import Path

import matplotlib.pyplot as mpl_plt
import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))

from test_report import metrics  # noqa: F401  (the fixture)

from tracksense.classifiers.evaluation import EvaluationResult, run_timelines
from tracksense.pipeline.cross_validation import evaluation_lines
from tracksense.pipeline.report import decision_label, write_report
from tracksense.pipeline.timeline_figure import timeline_pngs


def _text(page: str) -> str:
    """The page's text, tags dropped, entities decoded, spaces collapsed."""
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", page)).split())


def _with_decisions(metrics: dict, kind: str) -> dict:  # noqa: F811
    return {
        **metrics,
        "per_window": {k: v for k, v in metrics.items() if k not in ("classifier", "cv")},
        "headline": "decision",
        "temporal": {"filter": kind, "p_stay": 0.97206, "kappa": 3.0},
        "calibration": [{"decision_fallback": 0.5454}, {"decision_fallback": 1.0}],
    }


def test_the_page_names_the_filter_that_ran_and_its_settings(tmp_path, metrics):  # noqa: F811
    page = write_report(_with_decisions(metrics, "physics recursion"), tmp_path / "p")
    text = _text(page.read_text())
    assert "HMM" not in text
    assert "physics-recursion decision" in text
    # a metrics.json written before the recursion's own settings were kept
    assert "temporal filter physics recursion: p_stay 0.9721 per hop; kappa 3.000" in text
    assert "per fold 0.545, 1.000 (1 = the filter does nothing)" in text
    assert (tmp_path / "p" / "confusion_counts.png").is_file()  # the decision's figures
    hmm = _text(write_report(_with_decisions(metrics, "hmm"), tmp_path / "h").read_text())
    assert "HMM decision" in hmm and "physics" not in hmm
    plain = _text(write_report(metrics, tmp_path / "n").read_text())
    assert "temporal filter none (per-window figures only)" in plain


class _Recorder:
    """matplotlib.pyplot, keeping each figure's axes to read their labels back."""

    def __init__(self) -> None:
        self.axes: list = []

    def subplots(self, *args, **kwargs):
        fig, axes = mpl_plt.subplots(*args, **kwargs)
        self.axes.append(axes)
        return fig, axes

    def __getattr__(self, name):
        return getattr(mpl_plt, name)


def test_the_timeline_band_is_named_after_the_filter(tmp_path) -> None:
    classes = np.array(["a", "b"])
    y = np.array(["a", "a", "b", "b"])
    proba = np.array([[0.9, 0.1], [0.6, 0.4], [0.3, 0.7], [0.2, 0.8]])
    res = EvaluationResult(
        classes, y, y.astype(object), proba, np.zeros(4, int), np.zeros(4, bool), "run", "x", 2
    )
    table = pd.DataFrame({"recording": ["r"] * 4, "t_start": [0.0, 1.0, 2.0, 3.0]})
    table["t_end"] = table["t_start"] + 1.0
    timeline = run_timelines(res, table, res)
    plt = _Recorder()
    label = decision_label({"temporal": {"filter": "physics recursion"}})
    assert timeline_pngs(timeline, tmp_path, plt, decision_label=label)
    (top, _bottom) = plt.axes[0]
    names = [t.get_text() for t in top.get_yticklabels()]
    assert "physics-recursion decision" in names and "HMM decision" not in names


def test_windows_scored_are_those_the_confusion_matrices_count(tmp_path, metrics):  # noqa: F811
    counted = int(np.sum(metrics["confusion"]["counts"]))
    assert metrics["n_scored"] == counted == metrics["n_windows"] - metrics["unknown"]["count"]
    text = _text(write_report(metrics, tmp_path / "r").read_text())
    gated = metrics["unknown"]["count"]
    assert (
        f"windows scored {counted} (of {metrics['n_windows']} valid windows; {gated} gated "
        "out as unknown, counted apart)"
    ) in text


def test_the_figures_without_single_run_classes_are_on_the_page_and_console(
    tmp_path,
    metrics,  # noqa: F811
) -> None:
    m = _with_decisions(metrics, "hmm")
    figures = {"accuracy": 0.411, "macro_f1": 0.4, "ece": 0.328, "log_loss": 1.234, "brier": 0.7}
    per_window = {**figures, "accuracy": 0.412, "log_loss": 1.111}
    m["without_single_run_classes"] = {
        "classes_left_out": ["asphalt"],
        "n_windows": 40,
        "per_window": per_window,
        **figures,
    }
    text = _text(write_report(m, tmp_path / "r").read_text())
    assert "include the windows of the class(es) recorded in one run (asphalt)" in text
    # a metrics.json from before the subset's scored windows were kept: its valid ones
    assert "Without the single-run class(es) asphalt (40 valid windows):" in text
    assert "log loss 1.111 1.234" in text and "accuracy 0.412 0.411" in text
    (line,) = evaluation_lines(m, decision_label(m))
    assert line.startswith("without 'asphalt' (1 run: no training fold holds it")
    assert "per-window accuracy 0.412" in line and "log loss 1.111" in line
    assert "HMM decision accuracy 0.411" in line and "log loss 1.234" in line
    assert evaluation_lines(metrics, "decision") == []
    m["without_single_run_classes"]["n_scored"] = 35  # 5 gated out as unknown
    text = _text(write_report(m, tmp_path / "g").read_text())
    assert "Without the single-run class(es) asphalt (35 scored of 40 valid windows):" in text
    assert "; 35 scored of 40 valid windows): per-window" in evaluation_lines(m, "x")[0]


def test_the_digests_are_labelled_rows_and_file(tmp_path, metrics):  # noqa: F811
    prov = {"table": "t.parquet", "rows_digest": "ab" * 32, "table_sha256": "cd" * 32}
    text = _text(write_report({**metrics, "provenance": prov}, tmp_path / "r").read_text())
    # QA op 10: over every valid window evaluated (as trained_on.digest), not those scored
    n = metrics["n_windows"]
    label = f"rows digest (of all {n} valid windows, gated ones included; not the file)"
    assert f"{label} abababababababab" in text
    assert "file sha256 cdcdcdcdcdcdcdcd" in text
    assert "table digest (sha256)" not in text


def test_the_physics_recursion_shows_the_models_settings_per_fold(tmp_path, metrics):  # noqa: F811
    m = _with_decisions(metrics, "physics recursion")
    m["temporal"] = {"filter": "physics recursion", "switching_eps": [0.02, 0.05], "kappa": 2.0}
    text = _text(write_report(m, tmp_path / "p").read_text())
    assert (
        "temporal filter physics recursion: switching_eps per fold 0.0200, 0.0500 per hop "
        "(the model's); kappa 2.000 (the model's)"
    ) in text
    assert "p_stay" not in text


def test_a_legacy_table_digest_is_labelled_the_whole_tables(tmp_path, metrics):  # noqa: F811
    """A metrics.json written before rows_digest: its table_digest digested the whole
    table, and `tracksense report DIR` says so, never calling it the rows digest."""
    import json

    from tracksense.pipeline.cli import main
    from tracksense.pipeline.report import METRICS_FILE

    prov = {"table": "t.parquet", "table_digest": "ef" * 32}
    rep = tmp_path / "r"
    write_report({**metrics, "provenance": prov}, rep)
    saved = json.loads((rep / METRICS_FILE).read_text())
    assert saved["provenance"] == prov  # as an older tracksense wrote it
    assert main(["report", str(rep)]) == 0
    text = _text((rep / "index.html").read_text())
    assert "table digest (whole table) efefefefefefefef" in text
    assert "rows digest" not in text
