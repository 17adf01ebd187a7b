"""One stream's samples held by the windowed extractor: (columns, samples) blocks in time
order, joined only when a window needs them, and a block reserved after them so that the
next push needs no join at all (a reader's feed fills it in place)."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["HeldBlocks"]


class HeldBlocks:
    """The samples of windows not yet computed, of a stream of ``n_columns`` columns."""

    def __init__(self, n_columns: int) -> None:
        self.n_columns = n_columns
        self.blocks: deque[np.ndarray] = deque()
        # what reserve handed out: (blocks held then, held + new, new); held keeps its
        # arrays alive, so their ids are not reused while it is kept
        self._reserved: tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray] | None = None

    def reserve(self, n: int) -> np.ndarray:
        """An empty (columns, ``n``) block placed after the samples held."""
        m = sum(b.shape[1] for b in self.blocks)
        whole = np.empty((self.n_columns, m + n))
        if self.blocks:
            np.concatenate(self.blocks, axis=1, out=whole[:, :m])
        self._reserved = (tuple(self.blocks), whole, tail := whole[:, m:])
        return tail

    def claim(self, block: np.ndarray) -> np.ndarray | None:
        """The held samples followed by ``block`` as one array, if ``block`` is the one
        :meth:`reserve` handed out last and the samples held have not changed since; else
        None. Ends the reservation either way."""
        reserved, self._reserved = self._reserved, None
        if reserved is None or block is not reserved[2]:
            return None
        if [*map(id, self.blocks)] != [*map(id, reserved[0])]:
            return None
        return reserved[1]

    def add(self, block: np.ndarray, whole: np.ndarray | None = None) -> None:
        """Hold ``block`` after the others (``whole``: what :meth:`claim` gave for it)."""
        if whole is not None:
            self.blocks = deque([whole])
        else:
            self.blocks.append(block)

    def merged(self) -> np.ndarray:
        """The samples held as one (columns, samples) array (kept as the one block)."""
        if not self.blocks:
            return np.empty((self.n_columns, 0))
        if len(self.blocks) > 1:
            self.blocks = deque([np.concatenate(self.blocks, axis=1)])
        return self.blocks[0]

    def keep(self, samples: np.ndarray) -> None:
        """Hold only ``samples`` (a view of what was held: the windows still to come)."""
        self.blocks = deque([samples])
