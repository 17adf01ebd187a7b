"""Per-run timeline figures of an evaluation: truth, decisions and probabilities over time.

What a user looks at to see where and why the classifier is wrong: one PNG per run, the
true terrain, the per-window prediction and the filter's decision as coloured bands, and
below them each class's per-window probability. Drawn from the ``timeline`` entry of
metrics.json (:func:`~tracksense.classifiers.evaluation.run_timelines`).
"""

from __future__ import annotations

import hashlib
import html
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["TIMELINE_DIR", "linked_timelines", "timeline_file", "timeline_pngs"]

TIMELINE_DIR = "timeline"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")
_WIDTH_IN = 9.0  # figure width [in]


def timeline_file(name: str) -> str:
    """``timeline/<ASCII part>-<8 hex of SHA-256 of the name>.png``: one file per run name.

    The ASCII part alone maps names that differ only in other characters ('柏油_00',
    '碎石_00') or in case to one file; the hash keeps them apart, and is the same on every
    render of the same name.
    """
    digest = hashlib.sha256(str(name).encode("utf-8")).hexdigest()[:8]
    stem = _UNSAFE.sub("_", str(name)).strip("_.")[:48] or "run"
    return f"{TIMELINE_DIR}/{stem}-{digest}.png"


def timeline_pngs(
    timeline: dict[str, Any],
    out: Path,
    plt: Any,
    *,
    decision_label: str = "decision",
    target: Callable[[Path], Path] | None = None,
) -> list[tuple[str, str]]:
    """Write :func:`timeline_file` of each run under ``out``; [(run, relative path)].
    ``decision_label`` names the decisions' band after the filter that made them;
    ``target`` gives the name to write a figure under (a temporary to be renamed to it:
    :class:`~tracksense.outputs.StagedFiles`), by default the figure's own."""
    import numpy as np

    classes = [str(c) for c in timeline.get("classes", [])]
    runs = timeline.get("runs") or {}
    if not classes or not runs:
        return []
    folder = out / TIMELINE_DIR
    folder.mkdir(parents=True, exist_ok=True)
    colour = {c: plt.get_cmap("tab10")(i % 10) for i, c in enumerate(classes)}
    written: list[tuple[str, str]] = []
    used: set[str] = set()
    for name, run in runs.items():
        t = np.asarray(run["t"], dtype=float)
        if t.size == 0:
            continue
        width = float(np.median(np.diff(t))) if t.size > 1 else 1.0
        bands = [("truth", run["truth"]), ("per window", run["window"])]
        if run.get("decision") is not None:
            bands.append((decision_label, run["decision"]))
        fig, (top, bottom) = plt.subplots(
            2, 1, sharex=True, figsize=(_WIDTH_IN, 4.2), gridspec_kw={"height_ratios": [1, 2]}
        )
        spans = [(a - width / 2.0, width) for a in t.tolist()]
        for row, (_label, values) in enumerate(reversed(bands)):
            colours = [colour.get(str(v), (0.6, 0.6, 0.6, 1.0)) for v in values]
            # one collection per band: a bar per window is an artist each (1 s a figure)
            top.broken_barh(spans, (row - 0.4, 0.8), facecolors=colours, linewidth=0)
        top.set_yticks(range(len(bands)), [b[0] for b in reversed(bands)])
        top.set_title(f"{name}: grey = unknown (gated out)", fontsize=10)
        for c, p in zip(classes, run["proba"], strict=True):
            bottom.plot(t, p, color=colour[c], lw=1.2, label=c)
        # headroom: a probability of exactly 0 or 1 (the usual case of a sharp model) is a
        # line drawn inside the frame, not hidden under it
        bottom.set_ylim(-0.03, 1.03)
        bottom.set_ylabel("per-window probability")
        bottom.set_xlabel("time in run [s]")
        bottom.legend(loc="upper right", fontsize=7, ncol=min(len(classes), 5))
        # margins from the band names' length (10 pt: ~0.075 in a character) instead of
        # tight_layout, whose measuring draw is 40 % of a figure's time
        longest = max(len(b[0]) for b in bands)
        left = (0.4 + 0.075 * max(longest, 8)) / _WIDTH_IN
        fig.subplots_adjust(left=left, right=0.985, top=0.93, bottom=0.11, hspace=0.12)
        rel = timeline_file(str(name))
        if rel.lower() in used:  # a clash of 8 hex digits: keep the figures apart anyway
            rel = rel.replace(".png", f"-{len(written)}.png")
        used.add(rel.lower())
        fig.savefig(out / rel if target is None else target(out / rel), dpi=80)
        plt.close(fig)
        written.append((str(name), rel))
    return written


def linked_timelines(index_html: str) -> set[str]:
    """The timeline figures (``timeline/...png``) a report page links: what an earlier
    render wrote, whatever its naming; nothing else in the folder is the report's."""
    found = re.findall(rf'<img src="({TIMELINE_DIR}/[^"/]+\.png)"', index_html)
    return {html.unescape(f) for f in found}
