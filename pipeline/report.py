"""Evaluation report: metrics.json, confusion-matrix and reliability PNGs, one HTML page.

:func:`write_report` takes the metrics dictionary of
:func:`tracksense.classifiers.evaluation.metrics_dict`, writes ``metrics.json`` and renders
the rest from that file; :func:`render_report` re-renders the PNGs and ``index.html`` from
an existing ``metrics.json``. The page is self-contained apart from the PNGs next to it,
referenced by relative paths. matplotlib is imported lazily with the Agg backend.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from contextlib import suppress
from pathlib import Path
from typing import Any

from tracksense.errors import TracksenseError
from tracksense.outputs import OutputError, StagedFiles
from tracksense.pipeline.timeline_figure import TIMELINE_DIR

__all__ = ["ReportError", "counted_windows", "decision_label", "render_report", "write_report"]

METRICS_FILE = "metrics.json"
INDEX_FILE = "index.html"
CONFUSION_COUNTS_PNG = "confusion_counts.png"
CONFUSION_NORMALIZED_PNG = "confusion_normalized.png"
RELIABILITY_PNG = "reliability.png"
REQUIRED_KEYS = (
    "classifier",
    "cv",
    "classes",
    "accuracy",
    "macro_f1",
    "ece",
    "per_class",
    "confusion",
)


class ReportError(TracksenseError, ValueError):
    """A metrics file is missing or malformed, or the report cannot be written."""


def write_report(metrics: dict[str, Any], out_dir: str | Path) -> Path:
    """Write metrics.json, the PNGs and index.html into ``out_dir``; return index.html's path.

    All of them under temporary names, renamed into place once every one is written
    (index.html last): a full disk leaves the folder as it was, not half a report."""
    out = Path(out_dir)
    _check(metrics, out / METRICS_FILE)
    created = not out.exists()
    try:  # the JSON first: a failure leaves no empty report folder behind
        text = json.dumps(metrics, indent=1, allow_nan=False)
        out.mkdir(parents=True, exist_ok=True)
    except ValueError as err:
        raise ReportError(f"{out / METRICS_FILE}: metrics are not valid JSON: {err}") from err
    except OSError as err:
        raise ReportError(f"{out}: cannot create the report folder: {err.strerror}") from err
    try:
        with StagedFiles(out) as staged:
            staged.path(out / METRICS_FILE).write_text(text, encoding="utf-8")
            return _render(metrics, out, staged)
    except OutputError:
        if created:  # nor an empty one after a failed write
            for folder in (out / TIMELINE_DIR, out):
                with suppress(OSError):
                    folder.rmdir()
        raise


def render_report(out_dir: str | Path) -> Path:
    """Re-render the PNGs and index.html of ``out_dir`` from its metrics.json."""
    from tracksense.pipeline.argtypes import folder_writable

    out = Path(out_dir)
    path = out / METRICS_FILE
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ReportError(f"{path}: no metrics file") from err
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ReportError(f"{path}: unreadable metrics file: {err}") from err
    _check(metrics, path)
    if not folder_writable(out):  # before the figures are drawn, as evaluate --report
        raise ReportError(f"{out}: the report folder is not writable")
    with StagedFiles(out) as staged:
        return _render(metrics, out, staged)


def _render(metrics: dict[str, Any], out: Path, staged: StagedFiles) -> Path:
    """The figures and index.html of ``metrics``, staged in ``staged`` (index.html last:
    the page appears once all it links is there); an earlier render's timelines that the
    page no longer links are removed once it is written."""
    from tracksense.pipeline.figure_fonts import figure_fonts
    from tracksense.pipeline.timeline_figure import linked_timelines

    index = out / INDEX_FILE
    before = linked_timelines(index.read_text(encoding="utf-8")) if index.is_file() else set()
    with figure_fonts(_figure_texts(metrics), f"{out}: report figures"):
        images = _plot(metrics, out, staged.path)
        timelines = _timelines(metrics, out, staged.path)
    staged.path(index).write_text(_page(metrics, images, timelines), encoding="utf-8")
    staged.commit()
    for stale in before - {rel for _, rel in timelines}:  # an earlier render's, now unlinked
        (out / stale).unlink(missing_ok=True)
    return index


def _figure_texts(metrics: dict[str, Any]) -> list[str]:
    """The labels the figures draw: class names and run names."""
    timeline = metrics.get("timeline")
    runs = timeline.get("runs") if isinstance(timeline, dict) else None
    return [str(c) for c in metrics["classes"]] + [str(r) for r in (runs or {})]


def _timelines(
    metrics: dict[str, Any], out: Path, target: Callable[[Path], Path]
) -> list[tuple[str, str]]:
    timeline = metrics.get("timeline")
    if not isinstance(timeline, dict):
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tracksense.pipeline.timeline_figure import timeline_pngs

    return timeline_pngs(timeline, out, plt, decision_label=decision_label(metrics), target=target)


def _check(metrics: Any, where: Path) -> None:
    if not isinstance(metrics, dict):
        raise ReportError(f"{where}: metrics must be a JSON object")
    missing = [k for k in REQUIRED_KEYS if k not in metrics]
    if missing:
        raise ReportError(f"{where}: metrics lack key(s): {', '.join(missing)}")
    conf = metrics["confusion"]
    if not isinstance(conf, dict) or "counts" not in conf:
        raise ReportError(f"{where}: confusion must hold 'counts'")


# metrics.json's temporal "filter" -> what the page calls its decisions
_FILTER_LABELS = {"hmm": "HMM decision", "physics recursion": "physics-recursion decision"}
_FILTER_NAMES = {"hmm": "HMM forward filter", "physics recursion": "physics recursion"}


def counted_windows(seen: dict[str, Any]) -> str:
    """ "N scored of M valid windows" of a subset of the figures (``n_scored``, ``n_windows``;
    M valid only from a metrics.json written before its scored windows were kept)."""
    if seen.get("n_scored") is None:
        return f"{seen.get('n_windows')} valid windows"
    return f"{seen['n_scored']} scored of {seen.get('n_windows')} valid windows"


def decision_label(metrics: dict[str, Any]) -> str:
    """What the decisions of ``metrics`` are called: after the filter that made them
    (metrics' ``temporal.filter``)."""
    temporal = metrics.get("temporal")
    kind = temporal.get("filter") if isinstance(temporal, dict) else None
    return _FILTER_LABELS.get(str(kind), f"{kind} decision" if kind else "decision")


def _views(metrics: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(file prefix, label, metrics) of each view: per window, and the decision if any."""
    if metrics.get("headline") == "decision" and isinstance(metrics.get("per_window"), dict):
        return [
            ("window_", "per window", metrics["per_window"]),
            ("", decision_label(metrics), metrics),
        ]
    return [("", "per window", metrics)]


def _per_fold(value: Any, digits: int) -> str:
    """One setting, or one per fold (a list) when the fold models differ."""
    if isinstance(value, list):
        return "per fold " + ", ".join(_fmt(v, digits) for v in value)
    return _fmt(value, digits)


def _filter_row(metrics: dict[str, Any]) -> list[tuple[str, Any]]:
    """The temporal filter and its settings as metrics.json has them, when one ran."""
    temporal = metrics.get("temporal")
    if not isinstance(temporal, dict):
        return [("temporal filter", "none (per-window figures only)")]
    if temporal.get("filter") == "physics recursion" and "switching_eps" in temporal:
        parts = [
            f"switching_eps {_per_fold(temporal.get('switching_eps'), 4)} per hop (the model's)",
            f"kappa {_per_fold(temporal.get('kappa'), 3)} (the model's)",
        ]
    else:  # the HMM (and a metrics.json of a physics run before its own settings were kept)
        parts = [
            f"p_stay {_fmt(temporal.get('p_stay'), 4)} per hop",
            f"kappa {_fmt(temporal.get('kappa'))}",
        ]
    fallback = [
        c.get("decision_fallback") for c in metrics.get("calibration") or [] if isinstance(c, dict)
    ]
    if fallback and all(isinstance(f, (int, float)) for f in fallback):
        shown = ", ".join(f"{f:.3f}" for f in fallback)
        parts.append(
            f"decision fallback (window's own share) per fold {shown}"
            + (" (1 = the filter does nothing)" if max(fallback) > 1 - 1e-3 else "")
        )
    return [("temporal filter", f"{temporal.get('filter', '?')}: {'; '.join(parts)}")]


def _plot(metrics: dict[str, Any], out: Path, target: Callable[[Path], Path]) -> dict[str, str]:
    """The confusion and reliability PNGs, each written where ``target`` says."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images: dict[str, str] = {}
    labels = [str(c) for c in metrics["classes"]]
    for prefix, view, m in _views(metrics):
        conf = m.get("confusion") or {}
        for key, fname, title, fmt in (
            ("counts", CONFUSION_COUNTS_PNG, "Confusion matrix (counts)", "{:.0f}"),
            ("normalized", CONFUSION_NORMALIZED_PNG, "Confusion (row-normalised)", "{:.2f}"),
        ):
            if conf.get(key):
                path = target(out / (prefix + fname))
                _confusion_png(plt, conf[key], labels, path, f"{title}: {view}", fmt)
                images[f"{view}: {key}"] = prefix + fname
        rel = m.get("reliability") or {}
        if rel.get("edges"):
            path = target(out / (prefix + RELIABILITY_PNG))
            _reliability_png(plt, rel, m.get("ece"), path, view)
            images[f"{view}: reliability"] = prefix + RELIABILITY_PNG
    return images


def _confusion_png(
    plt: Any, rows: list[list[Any]], labels: list[str], path: Path, title: str, fmt: str
) -> None:
    import numpy as np

    m = np.array([[np.nan if v is None else v for v in row] for row in rows], dtype=float)
    top = np.nanmax(m) if np.isfinite(m).any() else 0.0
    fig, ax = plt.subplots(figsize=(1.2 * len(labels) + 2.5, 1.1 * len(labels) + 2.0))
    ax.imshow(m / top if top > 0 else m, cmap="Blues", vmin=0, vmax=1)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            if np.isfinite(m[i, j]):
                dark = top > 0 and m[i, j] / top > 0.5
                color = "white" if dark else "black"
                ax.text(
                    j, i, fmt.format(m[i, j]), ha="center", va="center", color=color, fontsize=9
                )
    ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _reliability_png(plt: Any, rel: dict[str, Any], ece: Any, path: Path, view: str) -> None:
    import numpy as np

    edges = np.asarray(rel["edges"], dtype=float)
    acc = np.array([np.nan if v is None else v for v in rel["accuracy"]], dtype=float)
    conf_b = np.array([np.nan if v is None else v for v in rel["confidence"]], dtype=float)
    centers = 0.5 * (edges[:-1] + edges[1:])
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.bar(
        centers,
        np.nan_to_num(acc),
        width=np.diff(edges),
        edgecolor="k",
        alpha=0.7,
        label="accuracy",
    )
    ax.plot(centers, conf_b, "o", color="C1", label="mean confidence")
    ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfect calibration")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("confidence (max probability)")
    ax.set_ylabel("accuracy")
    shown = f" (ECE {ece:.3f})" if isinstance(ece, float) else ""
    ax.set_title(f"Reliability: {view}{shown}", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fmt(value: Any, digits: int = 3) -> str:
    if isinstance(value, bool) or value is None:
        return "n/a" if value is None else str(value)
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.{digits}f}"
    return html.escape(str(value))


def _summary_rows(m: dict[str, Any]) -> list[tuple[str, Any]]:
    unknown = m.get("unknown") or {}
    return [
        ("accuracy", m.get("accuracy")),
        ("macro-F1", m.get("macro_f1")),
        ("ECE (15 bins)", m.get("ece")),
        ("log loss", m.get("log_loss")),
        ("Brier score", m.get("brier")),
        (
            "unknown (gated out)",
            f"{unknown.get('count', 0)} ({100 * float(unknown.get('fraction', 0.0)):.1f} %)",
        ),
    ]


def _provenance_rows(metrics: dict[str, Any]) -> list[tuple[str, Any]]:
    prov = metrics.get("provenance") or {}
    settings = prov.get("settings")
    windows = (
        f"{settings['window_s']:g} s, hop {settings['hop_s']:g} s, context "
        f"{settings['context_windows']} (vehicle {settings.get('vehicle', '?')}, config "
        f"{settings.get('config_digest', '?')})"
        if isinstance(settings, dict)
        else "not stored in the table (inferred from its rows)"
    )
    digest = str(prov.get("rows_digest") or "")
    # before rows_digest, table_digest digested the whole table (every row, not those scored)
    legacy = "" if digest else str(prov.get("table_digest") or "")
    file_sha = str(prov.get("table_sha256") or "")
    return [
        ("tracksense", prov.get("tracksense", "n/a")),
        ("date (UTC)", prov.get("date", "n/a")),
        ("data source", prov.get("table", "n/a")),
        # the same digest as a model's trained_on.digest of the same table
        *(
            [("table digest (whole table)", legacy[:16])]
            if legacy
            else [(_rows_digest_label(metrics), digest[:16] or "n/a")]
        ),
        *([("file sha256", file_sha[:16])] if file_sha else []),
        ("windows", windows),
    ]


def _rows_digest_label(metrics: dict[str, Any]) -> str:
    """What the rows digest covers: every valid labelled window evaluated (the rows a
    model would learn), the gated-out ones too, not only those scored."""
    n = metrics.get("n_windows")
    counted = f"all {n} valid windows" if isinstance(n, int) else "all the valid windows"
    return f"rows digest (of {counted}, gated ones included; not the file)"


def _scored(metrics: dict[str, Any]) -> str:
    """Windows the figures count (the confusion matrices'), the gated ones beside."""
    n = metrics.get("n_windows")
    gated = int((metrics.get("unknown") or {}).get("count", 0))
    scored = metrics.get("n_scored", None if n is None else n - gated)
    return f"{scored} (of {n} valid windows; {gated} gated out as unknown, counted apart)"


def _without_part(metrics: dict[str, Any], views: list[tuple[str, str, Any]]) -> tuple[str, str]:
    """(note on the headline, table) for ``without_single_run_classes``: the figures
    without the classes no training fold could learn, beside the headline's."""
    seen = metrics.get("without_single_run_classes")
    if not isinstance(seen, dict) or not seen.get("classes_left_out"):
        return "", ""
    e = html.escape
    names = ", ".join(str(c) for c in seen["classes_left_out"])
    note = (
        f" These figures include the windows of the class(es) recorded in one run "
        f"({names}): with runs grouped, no training fold holds them, so they get near zero "
        f"probability for their own class (the log loss suffers most); the figures without "
        f"them are under the table."
    )
    # without a filter the top-level figures are the per-window ones
    subsets = [(seen.get("per_window") or {}) if prefix else seen for prefix, _, _ in views]
    head = "".join(f"<th>{e(label)}</th>" for _, label, _ in views)
    rows = "\n".join(
        f"<tr><th>{e(name)}</th>"
        + "".join(f"<td>{_fmt(m.get(key))}</td>" for m in subsets)
        + "</tr>"
        for key, name in (
            ("accuracy", "accuracy"),
            ("macro_f1", "macro-F1"),
            ("ece", "ECE (15 bins)"),
            ("log_loss", "log loss"),
            ("brier", "Brier score"),
        )
    )
    table = (
        f"<p>{e(f'Without the single-run class(es) {names}')} "
        f"({e(counted_windows(seen))}):</p>\n"
        f"<table><tr><th></th>{head}</tr>\n{rows}</table>"
    )
    return note, table


def _page(metrics: dict[str, Any], images: dict[str, str], timelines: list[tuple[str, str]]) -> str:
    e = html.escape
    unknown = metrics.get("unknown") or {}
    views = _views(metrics)
    head = "".join(f"<th>{e(label)}</th>" for _, label, _ in views)
    figures = [_summary_rows(m) for _, _, m in views]
    rows = "\n".join(
        f"<tr><th>{e(name)}</th>" + "".join(f"<td>{_fmt(f[i][1])}</td>" for f in figures) + "</tr>"
        for i, (name, _) in enumerate(figures[0])
    )
    about = [
        ("classifier", metrics["classifier"]),
        ("cross-validation", f"{metrics['cv']} ({metrics.get('folds', '?')} folds)"),
        ("windows scored", _scored(metrics)),
        *_filter_row(metrics),
        *_provenance_rows(metrics),
    ]
    about_rows = "\n".join(f"<tr><th>{e(k)}</th><td>{_fmt(v)}</td></tr>" for k, v in about)
    single = set(metrics.get("unmeasurable_recall", []))
    per_class = "\n".join(
        f"<tr><td>{e(str(c))}{' (1 run: recall not measurable)' if str(c) in single else ''}"
        f"</td><td>{_fmt(m.get('precision'))}</td>"
        f"<td>{_fmt(m.get('recall'))}</td><td>{_fmt(m.get('f1'))}</td>"
        f"<td>{_fmt(m.get('support'))}</td>"
        f"<td>{_fmt((unknown.get('per_class') or {}).get(str(c), 0))}</td></tr>"
        for c, m in metrics["per_class"].items()
    )
    figs = "\n".join(
        f'<figure><img src="{e(f)}" alt="{e(k)}"><figcaption>{e(k)}</figcaption></figure>'
        for k, f in images.items()
    )
    runs = "\n".join(
        f'<figure><img src="{e(f)}" alt="{e(r)}"><figcaption>{e(r)}</figcaption></figure>'
        for r, f in timelines
    )
    note = (
        "Run-grouped: no recording has windows in both training and test folds."
        if metrics["cv"] == "run"
        else "Window-level folds: windows of one recording fall on both sides (optimistic)."
    )
    label = decision_label(metrics)
    temporal = metrics.get("temporal")
    kind = temporal.get("filter") if isinstance(temporal, dict) else None
    name = _FILTER_NAMES.get(str(kind), kind)
    headline = (
        f"Per-window figures score each window on its own; {label} figures score what "
        f"the live loop decides after its temporal filter (the {name})."
        if len(views) > 1
        else "The figures score each window on its own (no temporal filter)."
    ) + (
        " The per-class table is the "
        + (f"{label}." if len(views) > 1 else "per-window classifier.")
    )
    without_note, without_table = _without_part(metrics, views)
    headline += without_note
    physics_part = _physics_part(metrics.get("physics_estimates"))
    timeline_part = (
        f"<h2>Runs over time</h2>\n<p>Truth, per-window prediction and decision; below, each "
        f"class's per-window probability.</p>\n{runs}"
        if timelines
        else ""
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>tracksense evaluation: {e(str(metrics["classifier"]))}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 70em; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
th, td {{ border: 1px solid #bbb; padding: 0.3em 0.8em; text-align: right; }}
th {{ background: #f0f0f0; text-align: left; }}
figure {{ display: inline-block; margin: 0.5em; }}
</style></head><body>
<h1>tracksense evaluation: {e(str(metrics["classifier"]))}</h1>
<p>{e(note)}</p>
<table>{about_rows}</table>
<p>{e(headline)}</p>
<table><tr><th></th>{head}</tr>
{rows}</table>
{without_table}
<h2>Per class</h2>
<table><tr><th>class</th><th>precision</th><th>recall</th><th>F1</th><th>support</th>
<th>unknown</th></tr>
{per_class}
</table>
{physics_part}
<h2>Figures</h2>
{figs}
{timeline_part}
</body></html>
"""


# physics classifier's estimates (classifiers/physics_estimates.py summarise_estimates):
# label -> quantity -> [mean, mean per-window sigma], with counts beside
_PHYSICS_QUANTITIES = (
    ("mu_r", "mu_R"),
    ("mu_ground", "mu_R ground"),
    ("c_kpa", "c [kPa]"),
    ("phi_deg", "phi [deg]"),
    ("k_phi", "k_phi [kN/m^(n+2)]"),
    ("dp_w", "DP/W"),
)
_SOIL = ("c_kpa", "phi_deg", "k_phi")
_PHYSICS_NOTE = (
    "Out-of-fold estimates per true class: mean over its windows &plusmn; the mean of the "
    "per-window sigmas (the model's uncertainty of one window, not the spread); sd is the "
    "spread of the windows' values, n the windows averaged. mu_R and mu_R ground average the "
    "windows that measured mu_R (straight driving); where a class has none, the value is the "
    "hypotheses' prediction, marked <em>model</em>, not a measurement. mu_R ground is the "
    "measured mu_R minus the running gear's modelled internal resistance: a residual, "
    "negative where the measurement falls below that model. c, phi and k_phi are shown only "
    "for a class most of whose windows are judged soil; otherwise the count so judged."
)


def _physics_cell(key: str, q: dict[str, Any]) -> str:
    pair = q.get(key)
    n_all = q.get("n_windows")
    if key in _SOIL and "soil_windows" in q and not isinstance(pair, list):
        # most windows judged rigid: their soil parameters would be a few windows' mean
        return f"<td>- ({_fmt(q['soil_windows'])} of {_fmt(n_all)} windows judged soil)</td>"
    if not (isinstance(pair, list) and len(pair) == 2):
        return "<td>-</td>"
    cell = f"{_fmt(pair[0])} &plusmn; {_fmt(pair[1])}"
    sd, n = (q.get("sd") or {}).get(key), (q.get("n") or {}).get(key)
    extra = [f"sd {_fmt(sd)}"] if sd is not None else []
    extra += [f"n {_fmt(n)}"] if n is not None else []
    if key in ("mu_r", "mu_ground") and "mu_r_measured" in q:
        if not q["mu_r_measured"]:
            extra.append("<em>model</em>: no window measured")
        elif q["mu_r_measured"] < (n_all or 0):
            extra.append(f"{n_all - q['mu_r_measured']} unmeasured left out")
    if key == "mu_ground" and q.get("mu_ground_negative"):
        extra.append(f"{q['mu_ground_negative']} negative (residual)")
    return f"<td>{cell}" + (f"<br><small>{', '.join(extra)}</small>" if extra else "") + "</td>"


def _physics_part(block: Any) -> str:
    """The physical estimates per class (value +/- sigma, counts), when the metrics carry
    them."""
    if not isinstance(block, dict) or not block:
        return ""
    e = html.escape
    head = "".join(f"<th>{e(label)}</th>" for _, label in _PHYSICS_QUANTITIES)
    rows = []
    for label, q in block.items():
        q = q if isinstance(q, dict) else {}
        n = f" ({_fmt(q['n_windows'])} windows)" if "n_windows" in q else ""
        cells = "".join(_physics_cell(key, q) for key, _ in _PHYSICS_QUANTITIES)
        rows.append(f"<tr><td>{e(str(label))}{n}</td>{cells}</tr>")
    return (
        "<h2>Physical estimates (physics classifier, out of fold)</h2>\n"
        f"<p>{_PHYSICS_NOTE}</p>\n"
        f"<table><tr><th>class</th>{head}</tr>\n" + "\n".join(rows) + "</table>"
    )
