"""One stream's samples held by the windowed extractor: (columns, samples) blocks in time
order, joined only when a window needs them, and a block reserved after them so that the
next push needs no join at all (a reader's feed fills it in place).

Joined samples sit at the start of a buffer with room after them: the blocks pushed next
are copied into that room (a push copies its own samples, not the window's), and the held
samples stay one view of it, with no join when a window closes."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["HeldBlocks"]

# Room left after the samples a buffer is made for: this share of them, at least ROOM_MIN
ROOM_SHARE = 1.0
ROOM_MIN = 1024


class HeldBlocks:
    """The samples of windows not yet computed, of a stream of ``n_columns`` columns."""

    def __init__(self, n_columns: int) -> None:
        self.n_columns = n_columns
        self.blocks: deque[np.ndarray] = deque()
        # what reserve handed out: (blocks held then, held + new, new); held keeps its
        # arrays alive, so their ids are not reused while it is kept
        self._reserved: tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray] | None = None
        # the buffer whose columns [lo, end) are the one block held (self._view), with
        # room after end; None when the block held is not such a view
        self._buf: np.ndarray | None = None
        self._lo = self._end = 0
        self._view: np.ndarray | None = None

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
            self._set([whole])
            return
        m = block.shape[1]
        buf = self._buf
        if buf is not None and self._held_view() and self._end + m <= buf.shape[1]:
            # into the room after the held samples: nothing handed out covers it
            buf[:, self._end : self._end + m] = block
            self._end += m
            self._view = buf[:, self._lo : self._end]
            self.blocks = deque([self._view])
            return
        self.blocks.append(block)

    def merged(self) -> np.ndarray:
        """The samples held as one (columns, samples) array (kept as the one block)."""
        if not self.blocks:
            return np.empty((self.n_columns, 0))
        if len(self.blocks) > 1:
            m = sum(b.shape[1] for b in self.blocks)
            buf = np.empty((self.n_columns, m + max(int(ROOM_SHARE * m), ROOM_MIN)))
            np.concatenate(self.blocks, axis=1, out=buf[:, :m])
            self._buf, self._lo, self._end = buf, 0, m
            self._view = buf[:, :m]
            self.blocks = deque([self._view])
        return self.blocks[0]

    def make_room(self, n: int) -> None:
        """Join the samples held into a new buffer unless ``n`` more columns fit after
        them (off the closing push: the close then copies only its own block)."""
        buf = self._buf
        if buf is not None and self._held_view() and self._end + n <= buf.shape[1]:
            return
        if not self.blocks:
            return
        self.blocks.append(np.empty((self.n_columns, 0)))  # forces the join below
        self.merged()

    def keep(self, samples: np.ndarray) -> None:
        """Hold only ``samples`` (a view of what was held: the windows still to come)."""
        self._set([samples])

    def keep_from(self, i: int) -> None:
        """Hold only the samples from the ``i``-th of the one block held on."""
        if self._buf is not None and self._held_view():
            self._lo += i
            self._view = self._buf[:, self._lo : self._end]
            self.blocks = deque([self._view])
            return
        self._set([self.merged()[:, i:]])

    def _held_view(self) -> bool:
        return len(self.blocks) == 1 and self.blocks[0] is self._view

    def _set(self, blocks: list[np.ndarray]) -> None:
        self.blocks = deque(blocks)
        self._buf = self._view = None
