"""SIGINT / SIGTERM as a flag: a signal that lands inside ``Event.wait`` never deadlocks."""

from __future__ import annotations

import signal
import threading

import pytest

from tracksense.drivers.stop_signals import StopSignals


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_handler_takes_no_lock_and_restores(sig: signal.Signals):
    # a suite run under nohup ignores SIGHUP, which StopSignals leaves so: not this case
    ignored = signal.getsignal(sig) is signal.SIG_IGN
    if ignored:
        signal.signal(sig, signal.SIG_DFL)
    try:
        _takes_no_lock_and_restores(sig)
    finally:
        if ignored:
            signal.signal(sig, signal.SIG_IGN)


def _takes_no_lock_and_restores(sig: signal.Signals) -> None:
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


def test_a_signal_ignored_on_purpose_stays_ignored():
    """Under nohup SIGHUP is ignored: the session must not start stopping on it."""
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with StopSignals() as stops:
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            signal.raise_signal(signal.SIGHUP)
            assert stops.received is None
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before)
