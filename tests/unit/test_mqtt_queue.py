"""The reader -> publisher queue and the per-topic rate limiter (deterministic, no sockets)."""

from __future__ import annotations

import itertools

import pytest

from bridge.mqtt_queue import DropOldestQueue, RateLimiter


def test_drop_oldest_counts_and_keeps_newest() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(3)
    dropped = [q.put(i) for i in range(5)]
    assert dropped == [False, False, False, True, True]
    assert q.dropped == 2 and q.put_count == 5
    assert q.drain() == [2, 3, 4] and len(q) == 0


def test_drain_limit_and_snapshot() -> None:
    q: DropOldestQueue[int] = DropOldestQueue(10)
    for i in range(6):
        q.put(i)
    assert q.snapshot() == [0, 1, 2, 3, 4, 5]
    assert q.drain(4) == [0, 1, 2, 3]
    assert q.drain(4) == [4, 5] and q.drain() == []


def test_on_ready_only_on_empty_to_nonempty() -> None:
    calls = []
    q: DropOldestQueue[int] = DropOldestQueue(100, on_ready=lambda: calls.append(1))
    for i in range(10):
        q.put(i)
    assert len(calls) == 1
    q.drain()
    q.put(99)
    assert len(calls) == 2


def test_bad_size() -> None:
    with pytest.raises(ValueError):
        DropOldestQueue(0)


def test_rate_limit_passes_every_nth_without_drift() -> None:
    rl = RateLimiter(10.0)
    passed = [k for k in range(1000) if rl.allow("ATT", k * 0.01)]      # 100 Hz for 10 s
    assert len(passed) == 100
    assert all(b - a == 10 for a, b in itertools.pairwise(passed))
    assert rl.limited == 900


def test_rate_limit_with_jitter_keeps_average() -> None:
    rl = RateLimiter(10.0)
    times = [k * 0.01 + (0.004 if k % 2 else -0.004) for k in range(1, 1001)]
    n = sum(rl.allow("ATT", t) for t in times)
    assert 97 <= n <= 101


def test_rate_limit_is_per_key_and_slow_streams_pass() -> None:
    rl = RateLimiter(10.0)
    assert all(rl.allow(("1", "HB"), k * 0.5) for k in range(20))        # 2 Hz < 10 Hz
    assert rl.allow(("1", "ATT"), 0.0) and rl.allow(("2", "ATT"), 0.0)
    assert not rl.allow(("1", "ATT"), 0.01)


def test_rate_limit_after_pause_does_not_burst() -> None:
    rl = RateLimiter(10.0)
    assert rl.allow("k", 0.0)
    assert rl.allow("k", 100.0)
    assert not rl.allow("k", 100.01) and not rl.allow("k", 100.04)
    assert rl.allow("k", 100.05)


def test_rate_overrides_per_kind() -> None:
    rl = RateLimiter(10.0, {"ATTITUDE": 50.0, "SYS_STATUS": 0.0})
    att = sum(rl.allow((1, "ATTITUDE"), k * 0.01, "ATTITUDE") for k in range(100))
    pos = sum(rl.allow((1, "LOCAL_POSITION_NED"), k * 0.01, "LOCAL_POSITION_NED")
              for k in range(100))
    sys_ = sum(rl.allow((1, "SYS_STATUS"), k * 0.01, "SYS_STATUS") for k in range(100))
    assert (att, pos, sys_) == (50, 10, 100)


def test_rate_zero_disables() -> None:
    rl = RateLimiter(0.0)
    assert all(rl.allow("k", 0.0) for _ in range(100)) and rl.limited == 0
