"""Stall attribution of the loop watchdog (pure: records built by hand, no threads)."""

from __future__ import annotations

import gc

from bridge.watchdog import GcPass, GcRecorder, Stall


def _stall(**kw: object) -> Stall:
    base: dict[str, object] = {"deadline_s": 10.0, "lateness_s": 0.008, "overrun_s": 0.0085}
    base.update(kw)
    return Stall(**base)  # type: ignore[arg-type]


def test_causes() -> None:
    assert _stall(control_state="S", control_syscall="sleep").cause == "timer"
    assert _stall(control_state="S", control_syscall="futex").cause == "gil"
    assert _stall(control_state="R", control_syscall="running").cause == "cpu"
    assert _stall(control_state="S", control_syscall="futex", cpu_wait_frac=0.9).cause == "cpu"
    assert _stall(in_tick=True, control_state="S", control_syscall="running",
                  cpu_wait_frac=0.0).cause == "work"
    # R is running or runnable: inside the tick it is the tick's own length unless it waited
    assert _stall(in_tick=True, control_state="R", control_syscall="running",
                  cpu_wait_frac=0.1).cause == "work"
    assert _stall(in_tick=True, control_state="R", control_syscall="running",
                  cpu_wait_frac=0.9).cause == "cpu"
    assert _stall(control_state="R", control_syscall="running",      # the tick before overran
                  cpu_wait_frac=0.0).cause == "work"
    gc_pass = GcPass(10.001, 0.006, 2, "sitl-io", 0)
    assert _stall(control_syscall="futex", gc=[gc_pass]).cause == "gc"
    assert _stall().to_json()["cause"] == "unknown"


def test_gc_recorder_counts_passes_by_generation() -> None:
    rec = GcRecorder()
    rec.install()
    try:
        gc.collect(0)
        gc.collect(2)
    finally:
        rec.remove()
    assert rec.total[0] >= 1 and rec.total[2] >= 1
    assert rec.max_s[2] > 0.0 and rec.passes[-1].generation == 2
    t = rec.passes[-1].t_s
    assert rec.between(t - 1.0, t + 1.0)
    rec.reset()
    assert rec.total == [0, 0, 0] and not rec.passes
