"""Which runs a list of recordings holds, and the name each run gets in a feature table.

A run is named by its file stem when that is unique among the inputs, else by the shortest
parent path that tells it apart (``day1/asphalt_00``, ``day2/asphalt_00``): dated folders of
same-named files are a normal field layout, and grouped cross-validation, the per-run filter
and the one-run warning all read runs by this name.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tracksense.errors import TracksenseError

__all__ = ["Run", "plan_runs", "run_names"]


@dataclass(frozen=True)
class Run:
    """One run: its files in order (several for the splits of one recording) and its name."""

    paths: tuple[str, ...]
    name: str


def _refuse_repeats(paths: Sequence[str | Path]) -> list[Path]:
    """The inputs resolved; the same file given twice is refused (it would weigh one run
    twice in training and put it on both sides of a cross-validation fold)."""
    seen: dict[Path, str] = {}
    out = []
    for p in paths:
        key = Path(p).resolve()
        if key in seen:
            same = f" (as {seen[key]} and {p})" if str(seen[key]) != str(p) else ""
            raise TracksenseError(f"{p}: given twice{same}; give each recording once")
        seen[key] = str(p)
        out.append(key)
    return out


def run_names(bases: Sequence[Path]) -> list[str]:
    """Distinct names for runs whose files are ``bases`` (resolved, suffix-free): the stem,
    lengthened by parent folders only where names clash."""
    depth = [1] * len(bases)
    while True:
        names = ["/".join(b.parts[-d:]) for b, d in zip(bases, depth, strict=True)]
        groups: dict[str, list[int]] = {}
        for i, n in enumerate(names):
            groups.setdefault(n, []).append(i)
        grew = False
        for members in groups.values():
            if len(members) < 2:
                continue
            for i in members:
                if depth[i] < len(bases[i].parts) - 1:  # never the root itself
                    depth[i] += 1
                    grew = True
        if not grew:
            return names


def plan_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The runs of ``paths`` in input order, each with a distinct name.

    Raises
    ------
    TracksenseError
        A file given twice.
    """
    resolved = _refuse_repeats(paths)
    names = run_names([r.with_suffix("") for r in resolved])
    return [Run((str(p),), n) for p, n in zip(paths, names, strict=True)]
