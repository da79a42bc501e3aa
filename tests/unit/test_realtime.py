"""bridge.realtime's pure parts: the overrun rule."""

from __future__ import annotations

from bridge.realtime import OverrunGuard


def test_overrun_trips_once_after_the_limit_without_a_sleep() -> None:
    g = OverrunGuard(limit_s=2.0)
    assert not g.overran(False, 10.0)          # first wake-up without a sleep: starts the clock
    assert not g.overran(False, 11.9)
    assert g.overran(False, 12.0)              # 2 s without a sleep
    assert not g.overran(False, 13.0)          # once
    assert g.tripped


def test_one_sleep_restarts_the_clock() -> None:
    g = OverrunGuard(limit_s=2.0)
    g.overran(False, 0.0)
    assert not g.overran(True, 1.9)            # caught up: the loop slept
    assert not g.overran(False, 2.0)
    assert not g.overran(False, 3.9)
    assert g.overran(False, 4.0)


def test_a_loop_that_sleeps_never_trips() -> None:
    g = OverrunGuard(limit_s=0.01)
    assert not any(g.overran(True, k * 0.002) for k in range(100_000))
