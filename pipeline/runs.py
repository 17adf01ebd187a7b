"""Which runs a list of recordings holds, and the name each run gets in a feature table.

A run is named by its file stem when that is unique among the inputs, else by the shortest
parent path that tells it apart (``day1/asphalt_00``, ``day2/asphalt_00``): dated folders of
same-named files are a normal field layout, and grouped cross-validation, the per-run filter
and the one-run warning all read runs by this name.
"""

from __future__ import annotations

import re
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


_SPLIT_SUFFIX = re.compile(r"_\d{4}$")  # drivers.recorder.split_path: run.mcap -> run_0003.mcap


def _group_splits(
    paths: Sequence[str | Path],
    ids: Sequence[tuple[str, int | None] | None],
    readable: Sequence[bool],
) -> list[list[int]]:
    """Input indexes grouped into runs: consecutive splits of one run (same run id,
    split indexes rising by one; ``ids`` from :func:`split_of`) form one run; every other
    file is a run of its own. A file without a readable summary (``readable`` False) does
    not part two splits: an unfinished split beside its recovered copy sorts between them.

    Raises
    ------
    TracksenseError
        A split missing in the middle, splits out of order or not side by side, or the
        same recording (run id and split) given twice.
    """
    groups: list[list[int]] = []
    where: dict[str, int] = {}  # run id -> its group
    seen: dict[tuple[str, int | None], int] = {}
    tail = -1  # the group of the last readable file
    for i, key in enumerate(ids):
        if key is None:
            groups.append([i])
            if readable[i]:
                tail = len(groups) - 1
            continue
        if key in seen:
            raise TracksenseError(
                f"{paths[i]}: the same recording as {paths[seen[key]]} (run {key[0][:8]}"
                + ("" if key[1] is None else f", split {key[1]}")
                + "); give each recording once"
            )
        seen[key] = i
        run, index = key
        g = where.get(run)
        if g is None or index is None:
            where[run] = tail = len(groups)
            groups.append([i])
            continue
        last = groups[g][-1]
        prev = ids[last][1]  # type: ignore[index]
        if g != tail or prev is None or index < prev:
            raise TracksenseError(
                f"{paths[i]}: split {index} of the run of {paths[last]} (split {prev}) "
                "given out of order; give the splits of a run in order (split_0000, 0001, ...)"
            )
        if index != prev + 1:
            missing = f"split {prev + 1}" if index == prev + 2 else f"splits {prev + 1}-{index - 1}"
            raise TracksenseError(
                f"{paths[i]}: {missing} of this run missing between {paths[last]} and it; "
                "give every split of a run"
            )
        groups[g].append(i)
    return groups


def plan_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The runs of ``paths`` in input order, each with a distinct name.

    The splits of one recorder run (``run_0000.mcap``, ``run_0001.mcap``, ... sharing a run
    id) given side by side and in order are one run, named without the split suffix.

    Raises
    ------
    TracksenseError
        A file given twice; splits of a run with one missing in the middle or out of order.
    """
    absolute = _refuse_repeats(paths)
    metas = [recording_meta(p) for p in paths]
    ids = [split_of(m) for m in metas]
    groups = _group_splits(paths, ids, [m is not None for m in metas])
    bases, joined = [], []
    for g in groups:
        first = absolute[g[0]].with_suffix("")
        cut = _SPLIT_SUFFIX.search(first.name) if len(g) > 1 else None
        if cut:  # the base, or the split range where the base is taken
            end = ids[g[-1]]
            assert end is not None and end[1] is not None  # several files: splits
            bases.append(first.with_name(first.name[: cut.start()]))
            joined.append(first.with_name(f"{first.name}-{end[1]:04d}"))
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
