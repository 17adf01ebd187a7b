"""What a long command shows on the terminal: a progress bar per fold, library warnings once.

Both write to stderr, so ``--json`` output on stdout stays one parseable line.
"""

from __future__ import annotations

import re
import sys
from typing import Any

__all__ = ["WarningsOnce", "fold_bar"]


def fold_bar(desc: str, total: int | None, quiet: bool) -> Any:
    """A progress bar on stderr (none with --quiet), shown after 1 s: a command that stops
    on bad input first prints its one error line and nothing else."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="fold",
        disable=quiet,
        file=sys.stderr,
        leave=False,
        delay=1.0,
    )


class WarningsOnce:
    """Library warnings collected while the work runs, then each kind said once on stderr
    with its count (scikit-learn and numpy repeat one warning per fold and per column)."""

    def __init__(self, command: str) -> None:
        import warnings

        self.command = command
        self._catch = warnings.catch_warnings(record=True)

    def __enter__(self) -> WarningsOnce:
        import warnings

        self._caught = self._catch.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc: object) -> None:
        self._catch.__exit__(*exc)
        counts: dict[tuple[str, str], int] = {}
        for w in self._caught or []:
            key = (w.category.__name__, str(w.message).splitlines()[0])
            counts[key] = counts.get(key, 0) + 1
        for (category, message), n in counts.items():
            times = f" ({n} times)" if n > 1 else ""
            said = _in_our_words(message)
            line = f"note: {said}" if said else f"{category}: {message}"
            print(f"tracksense {self.command}: {line}{times}", file=sys.stderr)


# scikit-learn's words for what the table lacks, said as what it means here
_LEAST_POPULATED = re.compile(
    r"The least populated class in y has only (\d+) members?, which is less than "
    r"n_splits=(\d+)"
)


def _in_our_words(message: str) -> str | None:
    """A library warning about the table, said in the tool's terms (None: say it as is)."""
    if m := _LEAST_POPULATED.match(message):
        n, k = int(m[1]), int(m[2])
        return (
            f"a class has only {n} window{'s' if n != 1 else ''}, fewer than the {k} folds "
            "a split makes: some of its folds hold none of it"
        )
    return None
