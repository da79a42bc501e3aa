"""The loop health record and the control thread's CPU-speed probe (pure)."""

from __future__ import annotations

import math

from bridge.cpu_probe import CpuProbe, make_probe
from bridge.health import HealthMonitor
from flightcore.fast import available


def test_the_probe_times_one_fixed_unit_of_work() -> None:
    probe = make_probe(200)
    if not available():                     # no compiled unit, no probe
        assert probe is None
        return
    assert isinstance(probe, CpuProbe) and probe.turns == 200
    times = [probe() for _ in range(50)]
    assert all(0.0 < t < 0.1 for t in times)


def test_health_keeps_every_wake_up_s_probe_and_each_miss_s() -> None:
    h = HealthMonitor(500.0, 100.0)
    for _ in range(9):
        h.tick(1e-5, 2e-4, False, probe_s=(4e-6, 2e-6))
    h.tick(1e-5, 2.5e-3, True, deadline_s=1.0, probe_s=(4e-6, 7e-6))    # end probe 3.5x
    summary = h.probe_summary()
    assert summary["wakeups"] == 10 and summary["slow_wakeups"] == 1
    assert math.isclose(summary["start_p50_us"], 4.0) and math.isclose(summary["end_p50_us"],
                                                                         2.0)
    assert (list(h.miss_probe_start), list(h.miss_probe_end)) == ([4e-6], [7e-6])


def test_without_a_probe_misses_carry_nan_and_there_is_no_summary() -> None:
    h = HealthMonitor(500.0, 100.0)
    h.tick(1e-5, 2.5e-3, True, deadline_s=1.0)
    assert h.probe_summary() == {} and math.isnan(h.miss_probe_start[0])
    assert math.isnan(h.miss_probe_end[0]) and not h.probe_start


def test_the_latest_wake_up_that_ended_in_time_is_kept_apart() -> None:
    h = HealthMonitor(500.0, 100.0)
    h.tick(3e-4, 2e-4, False)
    h.tick(5e-3, 2e-4, True, deadline_s=1.0)       # a miss: not among those in time
    h.tick(1e-4, 2e-4, False)
    report = h.report(1.0, 0.1)
    assert math.isclose(report.jitter_max_unmissed_us, 300.0)
    assert math.isclose(report.jitter_max_us, 5000.0)


def test_wake_ups_that_blocked_were_preempted_or_faulted_are_counted() -> None:
    h = HealthMonitor(500.0, 100.0)
    for sw in ((0, 0, 0, 1), (2, 0, 0, 2), (0, 1, 3, 0), (1, 1, 0, 3)):
        h.tick(1e-5, 2e-4, False, switches=sw)
    r = h.report(1.0, 0.1)
    assert (r.blocked_wakeups, r.preempted_wakeups, r.faulted_wakeups) == (2, 2, 1)
    assert r.rewaited_wakeups == 2              # more than the sleep's one switch before it
    h.tick(1e-5, 5e-3, True, deadline_s=2.0, switches=(0, 0, 0, 4))
    assert list(h.miss_waits_before) == [4]
    unknown = HealthMonitor(500.0, 100.0)
    unknown.tick(1e-5, 2e-4, False)                 # no getrusage here: not counted
    assert unknown.report(1.0, 0.1).blocked_wakeups == -1


def test_the_gil_switch_interval_is_one_control_period() -> None:
    from bridge.runner import SWITCH_INTERVAL_MAX_S, switch_interval_s
    assert math.isclose(switch_interval_s(0.002), 0.002)          # 500 Hz
    assert math.isclose(switch_interval_s(1.0 / 20000), 5e-5)     # 500 Hz at 40x real time
    assert switch_interval_s(0.01) == SWITCH_INTERVAL_MAX_S       # 100 Hz: CPython's default
    assert switch_interval_s(math.inf) == SWITCH_INTERVAL_MAX_S   # no loop yet


def test_the_loop_s_deadlines_and_the_floor_s_keep_half_a_period_apart() -> None:
    from bench.bench_loop import off_grid
    from bridge.realtime import next_on_grid
    assert math.isclose(next_on_grid(10.0031, 0.002), 10.004)
    assert math.isclose(next_on_grid(10.004, 0.002), 10.006)          # strictly after
    assert math.isclose(off_grid(10.0031, 0.002), 10.005)
    assert math.isclose(off_grid(10.0051, 0.002), 10.007)
    for t in (0.0, 1.23456, 31234.5678):
        on, off = next_on_grid(t, 0.002), off_grid(t, 0.002)
        assert on > t and off > t and math.isclose((off - on) % 0.002, 0.001, abs_tol=1e-9)


def test_the_cpu_bench_finds_slow_stretches_and_their_coincidence() -> None:
    from bench.bench_cpu import summarize
    rows0 = [(i * 1e-3, 50e-6) for i in range(1000)]
    rows0[100] = (0.1, 1e-3)                         # a stretch of three slow units ...
    rows0[101] = (0.101, 400e-6)
    rows0[102] = (0.102, 300e-6)
    rows0[700] = (0.7, 200e-6)                       # ... and one alone
    rows1 = [(i * 1e-3 + 2e-4, 50e-6) for i in range(1000)]
    rows1[100] = (0.1002, 600e-6)                    # CPU 1 slow at the same moment
    out = summarize([{"cpu": 0, "rows": rows0}, {"cpu": 1, "rows": rows1}], 1.0)
    c0 = out["cpus"]["0"]
    assert (c0["slow_units"], c0["stretches"], c0["max_over_median"]) == (4, 2, 20.0)
    assert c0["stretch_ms_max"] == 2.0
    assert out["coincident"]["with_other_near"] == 1 and out["coincident"]["slow_units"] == 4
