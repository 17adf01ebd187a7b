"""Fonts for the report's figures: labels in any script, or one line naming those it cannot draw.

matplotlib draws a character its font lacks as an empty box and warns once per glyph and
figure (hundreds of lines for a CJK campaign). :func:`figure_fonts` looks up, among the
fonts matplotlib knows (``matplotlib.font_manager.fontManager``, i.e. the system's fonts),
one that has the glyphs the default font lacks, and puts it behind the default in
``font.family`` (matplotlib >= 3.6 falls back per glyph along that list). When no installed
font has them, it says so in one warning line naming the labels, and silences matplotlib's
per-glyph warnings. No font is bundled: the fonts covering CJK on PyPI are single-language
or one-author packages of 5-20 MB; installing a system font (e.g. Debian's
``fonts-noto-cjk``) is enough for the figures to use it.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from functools import cache

__all__ = ["figure_fonts", "undrawable"]

log = logging.getLogger(__name__)
_NAMED = 8  # labels named in the warning line; the rest counted


@cache
def _charmap(path: str) -> frozenset[int]:
    from matplotlib.ft2font import FT2Font

    try:
        return frozenset(FT2Font(path).get_charmap())
    except (OSError, RuntimeError, ValueError):  # an unreadable font file: no glyphs
        return frozenset()


def _needed(texts: Iterable[str]) -> set[int]:
    return {ord(ch) for text in texts for ch in str(text) if ch.isprintable() and not ch.isspace()}


def _fallbacks(missing: set[int]) -> tuple[list[str], set[int]]:
    """Families (greedy, most glyphs first) covering ``missing``, and what none covers."""
    from matplotlib import font_manager

    families: list[str] = []
    left = set(missing)
    # matplotlib's "Last Resort" font maps every code point to a box naming its block
    entries = sorted(
        {(f.name, f.fname) for f in font_manager.fontManager.ttflist}
        - {(f.name, f.fname) for f in font_manager.fontManager.ttflist if "Last Resort" in f.name}
    )
    while left:
        best = max(entries, key=lambda e: len(left & _charmap(e[1])), default=None)
        if best is None or not left & _charmap(best[1]):
            break
        families.append(best[0])
        left -= _charmap(best[1])
    return families, left


def _plan(texts: list[str]) -> tuple[list[str], list[str]]:
    """(font.family to draw with, the texts that keep a character no font has)."""
    import matplotlib
    from matplotlib import font_manager

    family = list(matplotlib.rcParams["font.family"])
    default = font_manager.findfont(font_manager.FontProperties(family=family))
    missing = _needed(texts) - _charmap(default)
    if not missing:
        return family, []
    extra, left = _fallbacks(missing)
    bad = [t for t in dict.fromkeys(texts) if _needed([t]) & left]
    return family + [f for f in extra if f not in family], bad


def undrawable(texts: Iterable[str]) -> list[str]:
    """The texts with a character that no font matplotlib knows can draw."""
    return _plan([str(t) for t in texts])[1]


@contextmanager
def figure_fonts(texts: Iterable[str], what: str) -> Iterator[None]:
    """Draw inside with a font list covering ``texts``; warn once (naming them) if none can.

    ``what`` names the figures in the warning line (e.g. ``"report figures"``).
    """
    import matplotlib

    family, bad = _plan([str(t) for t in texts])
    if bad:
        named = ", ".join(map(repr, bad[:_NAMED])) + (
            f" and {len(bad) - _NAMED} more" if len(bad) > _NAMED else ""
        )
        log.warning(
            f"{what}: no installed font has glyphs for {named} "
            "(drawn as empty boxes; install a font covering them, e.g. Noto Sans CJK)"
        )
    with matplotlib.rc_context({"font.family": family}), warnings.catch_warnings():
        if bad:
            warnings.filterwarnings(
                "ignore", message=r"Glyph \d+ .*missing from", category=UserWarning
            )
        yield
