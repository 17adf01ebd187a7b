"""The driver base: open/close, a context manager, and iteration over typed samples.

Modelled on python-can's ``BusABC``: a subclass implements one private hook,
:meth:`Driver._recv_internal`, plus optional ``_open_internal``/``_close_internal``.
Everything else (state, statistics, iteration, timeouts) lives here once.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Generic, Self, TypeVar

from tracksense.errors import DriverError

__all__ = ["Driver", "DriverStats"]

T = TypeVar("T")


@dataclass
class DriverStats:
    """Counters a driver keeps while it runs; the recorder shows them in its status line."""

    samples: int = 0
    bytes: int = 0
    parse_errors: int = 0
    dropped: int = 0
    unknown: int = 0
    reconnects: int = 0
    last_sample_ns: int = 0
    extra: dict[str, int] = field(default_factory=dict)


class Driver(ABC, Generic[T]):
    """A source of typed samples from one piece of hardware (or its simulation)."""

    #: short name of the stream, used in status lines and errors
    stream = "driver"

    def __init__(self) -> None:
        self._is_open = False
        self._pending: deque[T] = deque()
        self.stats = DriverStats()

    # -- hooks -------------------------------------------------------------------------
    def _open_internal(self) -> None:
        """Acquire the hardware. Raise :class:`DriverError` when it cannot be reached."""

    def _close_internal(self) -> None:
        """Release the hardware; must be safe to call twice."""

    @abstractmethod
    def _recv_internal(self, timeout: float | None) -> list[T]:
        """Wait up to ``timeout`` seconds for data; return the samples it completed (maybe [])."""

    # -- public API --------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> Self:
        if not self._is_open:
            self._open_internal()
            self._is_open = True
        return self

    def close(self) -> None:
        if self._is_open:
            self._is_open = False
            self._close_internal()

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def recv(self, timeout: float | None = None) -> T | None:
        """Return the next sample, or None when ``timeout`` seconds pass without one."""
        if not self._is_open:
            raise DriverError(f"{self.stream}: recv() on a closed driver; call open() first")
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._pending:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            samples = self._recv_internal(remaining)
            if samples:
                self._pending.extend(samples)
                self.stats.samples += len(samples)
                break
            if deadline is not None and time.monotonic() >= deadline:
                return None
        return self._pending.popleft()

    def recv_all(self, timeout: float | None = None) -> list[T]:
        """Everything waiting: the samples already read, else one read of the hardware that
        waits up to ``timeout`` seconds for data and takes all it finds (maybe []: a raw-only
        driver hands its bytes to a sink). Lets a reader sleep between batches instead of
        waking for every sample."""
        if not self._is_open:
            raise DriverError(f"{self.stream}: recv_all() on a closed driver; call open() first")
        if not self._pending:
            samples = self._recv_internal(timeout)
            self.stats.samples += len(samples)
            return list(samples)
        out = list(self._pending)
        self._pending.clear()
        return out

    def __iter__(self) -> Iterator[T]:
        while self._is_open:
            sample = self.recv(timeout=0.5)
            if sample is not None:
                yield sample
