"""Report timelines: one PNG per run name in any script; labels no font can draw named once."""

from __future__ import annotations

import logging
import re
import warnings

import numpy as np
import pandas as pd
import pytest

from tracksense.classifiers.evaluation import EvaluationResult, metrics_dict, run_timelines
from tracksense.pipeline.figure_fonts import undrawable
from tracksense.pipeline.report import render_report, write_report
from tracksense.pipeline.timeline_figure import timeline_file

# Names the old ASCII-only file names mapped to two files ('__00', 'a_b').
RUNS = ["柏油_00", "碎石_00", "泥地_00", "a b", "a_b", "A_B"]


def _metrics(classes: list[str], runs: list[str] = RUNS) -> dict:
    rng = np.random.default_rng(0)
    n = 4 * len(runs)
    cls = np.array(sorted(classes))  # the order metrics_dict expects
    y = np.repeat(cls[np.arange(len(runs)) % len(cls)], 4)
    proba = rng.dirichlet(np.ones(len(cls)), n)
    res = EvaluationResult(
        cls, y, cls[proba.argmax(axis=1)], proba, np.repeat(np.arange(len(runs)), 4),
        np.zeros(n, bool), "run", "GradientBoostingReference", 3,
    )  # fmt: skip
    table = pd.DataFrame(
        {"recording": np.repeat(runs, 4), "t_start": np.tile([0.0, 5.0, 10.0, 15.0], len(runs))}
    )
    table["t_end"] = table["t_start"] + 10.0
    metrics = metrics_dict(res)
    metrics["timeline"] = run_timelines(res, table)
    return metrics


def _figures(page: str) -> list[tuple[str, str]]:
    """(img src, caption) of each timeline figure on the page."""
    import html

    found = re.findall(r'<img src="(timeline/[^"]+)" alt="[^"]*"><figcaption>([^<]*)<', page)
    return [(html.unescape(s), html.unescape(c)) for s, c in found]


def test_each_run_links_its_own_stable_figure(tmp_path):
    """QA 5: 12 CJK runs gave 3 PNGs, each shown under 4 headings."""
    out = write_report(_metrics(["asphalt", "gravel", "mud"]), tmp_path / "rep").parent
    figures = _figures((out / "index.html").read_text(encoding="utf-8"))
    assert sorted(c for _, c in figures) == sorted(RUNS)
    srcs = [s for s, _ in figures]
    assert len({s.lower() for s in srcs}) == len(RUNS)  # also on case-blind file systems
    assert all(s == timeline_file(c) for s, c in figures)
    assert sorted(p.name for p in (out / "timeline").iterdir()) == sorted(
        s.split("/")[1] for s in srcs
    )
    # an earlier render's figure under the old naming, linked by its page, and a user's own
    page = out / "index.html"
    old = '<img src="timeline/__00.png" alt="x"><figcaption>柏油_00</figcaption>'
    page.write_text(page.read_text(encoding="utf-8") + old, encoding="utf-8")
    (out / "timeline" / "__00.png").write_bytes(b"a figure of an older render")
    (out / "timeline" / "my_photo.png").write_bytes(b"the user's")
    render_report(out)  # a re-render writes the same names, and leaves no stale figure
    assert _figures(page.read_text(encoding="utf-8")) == figures
    assert sorted(p.name for p in (out / "timeline").iterdir()) == sorted(
        [*(s.split("/")[1] for s in srcs), "my_photo.png"]
    )


def test_labels_no_font_can_draw_are_named_in_one_line(tmp_path, caplog):
    """QA 5: CJK labels came out as empty boxes with ~200 matplotlib warnings, or none."""
    classes = ["柏油", "碎石", "泥地"]
    if not undrawable(classes):
        pytest.skip("this machine has a font with CJK glyphs")
    with warnings.catch_warnings(record=True) as seen, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")
        write_report(_metrics(classes), tmp_path / "rep")
    lines = [r.getMessage() for r in caplog.records if "glyphs" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0]
    assert all(repr(c) in lines[0] for c in classes) and "'a b'" not in lines[0]
    assert not [w for w in seen if "missing from" in str(w.message)]


def test_a_label_an_installed_font_has_is_drawn_with_it(tmp_path, caplog):
    """A glyph the default font lacks comes from another installed font, with no warning."""
    label = "ℊ-track"  # SCRIPT SMALL G: not in DejaVu Sans, in the math fonts matplotlib ships
    if undrawable([label]):
        pytest.skip("no installed font has U+210A")
    with warnings.catch_warnings(record=True) as seen, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")
        write_report(_metrics([label, "mud", "sand"], ["run_0", "run_1"]), tmp_path / "rep")
    assert not [r for r in caplog.records if "glyphs" in r.getMessage()]
    assert not [w for w in seen if "missing from" in str(w.message)]


def test_probabilities_of_exactly_0_and_1_are_drawn_inside_the_frame(tmp_path):
    """QA op 9: a sharp model's curves at 0 and 1 sat on the axes frame, unseen."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tracksense.pipeline.timeline_figure import timeline_pngs

    timeline = {
        "classes": ["gravel", "sand"],
        "runs": {
            "gravel_00": {
                "t": [0.0, 1.0, 2.0],
                "truth": ["gravel"] * 3,
                "window": ["gravel"] * 3,
                "proba": [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]],
            }
        },
    }
    drawn = []

    class Recording:  # pyplot, keeping each figure's probability axes
        def __getattr__(self, name):
            return getattr(plt, name)

        def subplots(self, *args, **kwargs):
            fig, axes = plt.subplots(*args, **kwargs)
            drawn.append(axes[1])
            return fig, axes

    written = timeline_pngs(timeline, tmp_path, Recording())
    assert [rel for _, rel in written] == [timeline_file("gravel_00")]
    assert (tmp_path / written[0][1]).stat().st_size > 0
    (lo, hi), lines = drawn[0].get_ylim(), drawn[0].get_lines()
    assert lo < 0.0 and hi > 1.0  # headroom below 0 and above 1
    assert sorted(float(line.get_ydata()[0]) for line in lines) == [0.0, 1.0]
