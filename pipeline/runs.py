"""Which runs a list of recordings holds, and the name each run gets in a feature table.

A run is named by its file stem when that is unique among the inputs, else by the shortest
parent path that tells it apart (``day1/asphalt_00``, ``day2/asphalt_00``): dated folders of
same-named files are a normal field layout, and grouped cross-validation, the per-run filter
and the one-run warning all read runs by this name.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

from tracksense.errors import TracksenseError

__all__ = ["Run", "plan_runs", "recording_meta", "run_chunks", "run_names", "split_of"]


@dataclass(frozen=True)
class Run:
    """One run: its files in order (several for the splits of one recording) and its name."""

    paths: tuple[str, ...]
    name: str


def _refuse_repeats(paths: Sequence[str | Path]) -> list[Path]:
    """The inputs as absolute paths, links not followed (names come from them: in a
    git-annex or DVC layout the link is named ``sand_00``, its target by its hash); the same
    file given twice, checked on the resolved path, is refused (it would weigh one run twice
    in training and put it on both sides of a cross-validation fold)."""
    import os

    seen: dict[Path, str] = {}
    out = []
    for p in paths:
        key = Path(p).resolve()
        if key in seen:
            same = f" (as {seen[key]} and {p})" if str(seen[key]) != str(p) else ""
            raise TracksenseError(f"{p}: given twice{same}; give each recording once")
        seen[key] = str(p)
        out.append(Path(os.path.abspath(p)))  # ".." folded, links kept
    _refuse_copies(paths)
    return out


def _refuse_copies(paths: Sequence[str | Path]) -> None:
    """A byte-for-byte copy of another input is refused too (a recording copied into a
    second folder). Only MCAP files of equal size are hashed, streamed in 1 MiB reads;
    a folder, a missing or unreadable file is left to its extraction, which names it."""
    import hashlib
    import os
    import stat

    from tracksense.drivers.recording.sniff import MCAP_MAGIC, file_head

    by_size: dict[int, list[int]] = {}
    for i, p in enumerate(paths):
        try:
            st = os.stat(p)
        except OSError:
            continue
        # only what extract reads: a 0-byte start of a crashed recorder or a file that is no
        # MCAP is skipped by its extraction, and two of them are no copy of a run
        if stat.S_ISREG(st.st_mode) and file_head(Path(p), len(MCAP_MAGIC)) == MCAP_MAGIC:
            by_size.setdefault(st.st_size, []).append(i)
    for members in by_size.values():
        if len(members) < 2:
            continue
        first: dict[str, int] = {}
        for i in members:
            h = hashlib.sha256()
            try:
                with open(paths[i], "rb") as f:
                    while block := f.read(1 << 20):
                        h.update(block)
            except OSError:
                continue
            j = first.setdefault(h.hexdigest(), i)
            if j != i:
                raise TracksenseError(
                    f"{paths[i]}: the same bytes as {paths[j]} (a copy); give each recording once"
                )


def run_names(bases: Sequence[Path]) -> list[str]:
    """Distinct names for runs whose files are ``bases`` (absolute, suffix-free): the stem,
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


def recording_meta(path: str | Path) -> dict[str, str] | None:
    """The tracksense metadata of a finished MCAP file, read through its summary (compactly,
    as extract reads it: no per-chunk objects); None for a file without a readable summary
    (unfinished, damaged, no MCAP: its extraction says why)."""
    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.chunks import ChunkWalk

    try:
        walk = ChunkWalk(path)
        if not walk.closed:
            return None
        return walk.read_summary().metadata.get(topics.METADATA_RECORDING, {})
    except Exception:  # not MCAP, damaged: the extraction reports it by name
        return None


def split_of(meta: dict[str, str] | None) -> tuple[str, int | None] | None:
    """(run id, split index or None) from a recording's metadata (:func:`recording_meta`);
    None without a run id."""
    from tracksense.drivers.recording.writer import META_RUN_ID, META_SPLIT_INDEX

    meta = meta or {}
    run_id = meta.get(META_RUN_ID)
    if not run_id:
        return None
    index = meta.get(META_SPLIT_INDEX)
    return run_id, int(index) if index is not None and index.isdigit() else None


def _group_splits(
    paths: Sequence[str | Path], ids: Sequence[tuple[str, int | None] | None]
) -> list[list[int]]:
    """Input indexes grouped into runs: the splits of one run (same run id, each with a
    split index; ``ids`` from :func:`split_of`) form one run, in split-index order, placed
    where its first file was given; every other file (an unfinished one too) is a run of
    its own. The index, not the input order, orders them: `find` gives any order, and a
    glob puts ``run_10000`` before ``run_9998``.

    Raises
    ------
    TracksenseError
        A split missing between the lowest and highest given, or the same recording (run
        id and split) given twice.
    """
    groups: list[list[int]] = []
    where: dict[str, int] = {}  # run id -> its group
    seen: dict[tuple[str, int | None], int] = {}
    index: dict[int, int] = {}  # input -> its split index
    for i, key in enumerate(ids):
        if key is None:
            groups.append([i])
            continue
        if key in seen:
            raise TracksenseError(
                f"{paths[i]}: the same recording as {paths[seen[key]]} (run {key[0][:8]}"
                + ("" if key[1] is None else f", split {key[1]}")
                + "); give each recording once"
            )
        seen[key] = i
        if key[1] is None:
            groups.append([i])
            continue
        index[i] = key[1]
        g = where.setdefault(key[0], len(groups))
        if g == len(groups):
            groups.append([])
        groups[g].append(i)
    for g in groups:
        g.sort(key=lambda i: index.get(i, 0))
        for a, b in pairwise(g):
            prev, at = index[a], index[b]
            if at != prev + 1:
                missing = f"split {prev + 1}" if at == prev + 2 else f"splits {prev + 1}-{at - 1}"
                raise TracksenseError(
                    f"{paths[b]}: {missing} of this run missing between {paths[a]} and it; "
                    "give every split of a run"
                )
    return groups


def _split_base(stem: Path, index: int) -> Path | None:
    """The recorder's base of a split named ``stem`` (suffix-free) with split ``index``
    (``run_0003`` -> ``run``, ``run_10000`` -> ``run``), as ``drivers.recorder.split_path``
    names splits (``_{index:04d}``, imported there with the whole acquisition stack); None
    for another name."""
    suffix = f"_{index:04d}"
    if not stem.name.endswith(suffix) or stem.name == suffix:
        return None
    return stem.with_name(stem.name[: -len(suffix)])


def plan_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The runs of ``paths`` in input order, each with a distinct name.

    The splits of one recorder run (``run_0000.mcap``, ``run_0001.mcap``, ... sharing a run
    id), given in any order, are one run read in split order, named without the split suffix.

    Raises
    ------
    TracksenseError
        A file given twice; splits of a run with one missing in the middle.
    """
    absolute = _refuse_repeats(paths)
    ids = [split_of(recording_meta(p)) for p in paths]
    groups = _group_splits(paths, ids)
    bases, joined = [], []
    split = {i: k[1] for i, k in enumerate(ids) if k is not None and k[1] is not None}
    for g in groups:
        first = absolute[g[0]].with_suffix("")
        base = _split_base(first, split[g[0]]) if len(g) > 1 else None
        if base is not None:  # the base, or the split range where the base is taken
            bases.append(base)
            joined.append(first.with_name(f"{first.name}-{split[g[-1]]:04d}"))
        else:
            bases.append(first)
            joined.append(None)
    # one folder's run.mcap beside run_0000..0002 joined: the joined run keeps its range;
    # run.mcap beside run.MCAP: each its file name
    bases = _untie(bases, [j or b for j, b in zip(joined, bases, strict=True)])
    bases = _untie(
        bases, [b if j else absolute[g[0]] for j, b, g in zip(joined, bases, groups, strict=True)]
    )
    names = run_names(bases)
    return [Run(tuple(str(paths[i]) for i in g), n) for g, n in zip(groups, names, strict=True)]


def _untie(bases: list[Path], fuller: list[Path]) -> list[Path]:
    """``bases`` with each one that another equals replaced by its ``fuller`` form."""
    from collections import Counter

    count = Counter(bases)
    return [f if count[b] > 1 else b for b, f in zip(bases, fuller, strict=True)]


def run_chunks(
    paths: Sequence[str | Path],
    open_one: Callable[[str | Path], Any],
    *,
    origins: bool = True,
) -> Iterator[tuple[int | None, Any]]:
    """(origin, chunk) of each file of one run in turn (``paths`` in split order, as
    :func:`plan_runs` gives them), one origin for all: the first decoded sample of the
    first split that has one (``with_origin``; ``origins=False``: None, chunks as read).
    ``open_one(path)`` opens a file's
    :class:`~tracksense.drivers.recording.stream.RecordingStream`, each checked once read
    (``require_tracksense``: an unfinished or foreign file is refused by name)."""
    from tracksense.drivers.recording.stream import require_tracksense, with_origin

    origin: int | None = None
    for p in paths:
        stream = open_one(p)
        if not origins:
            for chunk in stream:
                yield None, chunk
        elif origin is None:
            for origin, chunk in with_origin(stream):
                yield origin, chunk
        else:
            for chunk in stream:
                yield origin, chunk
        require_tracksense(stream, allow_unfinished=False)
