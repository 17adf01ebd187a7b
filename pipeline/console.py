"""What a long command shows on the terminal: a progress bar per fold, library warnings once.

Both write to stderr, so ``--json`` output on stdout stays one parseable line.
"""

from __future__ import annotations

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
            print(f"tracksense {self.command}: {category}: {message}{times}", file=sys.stderr)
