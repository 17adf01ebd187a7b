"""SIGINT / SIGTERM / SIGHUP turned into a flag that a main loop polls.

SIGHUP is what a field session gets when its ssh link drops: it finalises the file as a
Ctrl-C does, unless the process was started to ignore it (``nohup``), which is kept.

A Python signal handler runs on the main thread between two bytecodes, possibly while that
thread is inside ``threading.Event.wait`` and holds the event's (non-reentrant) lock. A
handler that calls ``Event.set()`` then waits for that lock forever: the main thread
deadlocks on itself, and every thread waiting on the same event blocks with it. So the
handler here only stores the signal number; the loop turns it into a stop.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Sequence
from types import FrameType
from typing import Any

__all__ = ["STOP_SIGNALS", "StopSignals"]

STOP_SIGNALS: tuple[signal.Signals, ...] = (
    signal.SIGINT,
    signal.SIGTERM,
    *((signal.SIGHUP,) if hasattr(signal, "SIGHUP") else ()),  # POSIX only
)


class StopSignals:
    """Context manager: while inside, ``received`` is the last stop signal caught (or None).

    Handlers are installed only on the main thread (elsewhere Python refuses them) and only
    when ``enabled``; the previous handlers come back on exit.
    """

    def __init__(self, signals: Sequence[int] = STOP_SIGNALS, *, enabled: bool = True) -> None:
        self.signals = tuple(signals)
        self.enabled = enabled
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.received = signum  # no lock taken here (see the module docstring)

    def install(self) -> StopSignals:
        if self.enabled and threading.current_thread() is threading.main_thread():
            for sig in self.signals:
                if signal.getsignal(sig) is signal.SIG_IGN and sig != signal.SIGINT:
                    continue  # ignored on purpose (nohup: SIGHUP), left so
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def restore(self) -> None:
        """Put the previous handlers back (a signal caught stays in ``received``)."""
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        self._old.clear()

    def __enter__(self) -> StopSignals:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.restore()
