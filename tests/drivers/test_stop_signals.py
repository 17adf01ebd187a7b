"""SIGINT / SIGTERM as a flag: a signal that lands inside ``Event.wait`` never deadlocks."""

from __future__ import annotations

import signal
import threading

import pytest

from tracksense.drivers.stop_signals import StopSignals


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_handler_takes_no_lock_and_restores(sig: signal.Signals):
    before = signal.getsignal(sig)
    event = threading.Event()
    with StopSignals() as stops:
        # Event.wait holds this lock between its checks; a handler that called
        # event.set() here would wait for it forever (the main thread on itself)
        with event._cond:
            signal.raise_signal(sig)
        assert stops.received == sig
    assert signal.getsignal(sig) is before and not event.is_set()


def test_disabled_installs_nothing():
    before = signal.getsignal(signal.SIGINT)
    with StopSignals(enabled=False) as stops:
        assert signal.getsignal(signal.SIGINT) is before
    assert stops.received is None
