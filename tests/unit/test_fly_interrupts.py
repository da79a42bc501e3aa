"""Ctrl-C is latched: a KeyboardInterrupt that CPython loses in a finalizer still lands.

CPython runs a Python signal handler in the main thread at the next bytecode boundary, also
inside a ``__del__`` run by the collector; a KeyboardInterrupt raised there is only printed
("Exception ignored in ...") and the interrupted code carries on. That is how
``test_ctrl_c_during_tracking_holds_and_lands`` saw its 30 s flight "completed" on a loaded
machine: the commander never saw the Ctrl-C. ``InterruptLatch`` counts the signal in its
handler, and the flight loops' ``check()`` raises it again.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest

from tools.fly.runtime import InterruptLatch


@pytest.fixture(autouse=True)
def cli_sigint() -> Iterator[None]:
    """SIGINT as the CLI installs it (``sigterm_as_interrupt``): a test process started in the
    background by a non-interactive shell inherits SIGINT ignored, and these tests would then
    test nothing (or the handler restored would be SIG_IGN)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


class _Finalizer:
    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)      # the handler runs (and raises) in here


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_ctrl_c_lost_in_a_finalizer_is_raised_at_the_next_check() -> None:
    latch = InterruptLatch()
    with latch.installed():
        _Finalizer()                             # KeyboardInterrupt raised in __del__: lost
        with pytest.raises(KeyboardInterrupt):
            latch.check()
        latch.check()                            # raised once per signal


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_without_the_latch_the_interrupt_is_lost() -> None:
    caught = False
    try:
        _Finalizer()
    except KeyboardInterrupt:                    # pragma: no cover - CPython swallows it
        caught = True
    assert not caught


def test_a_delivered_interrupt_is_acknowledged_once() -> None:
    latch = InterruptLatch()
    with latch.installed():
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        latch.acknowledge()                      # the commander caught it and is landing
        latch.check()                            # nothing pending
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)   # a second Ctrl-C: stop waiting
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
