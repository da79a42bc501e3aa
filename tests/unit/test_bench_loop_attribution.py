"""``bench loop``'s attribution of deadline misses (pure: run records built by hand)."""

from __future__ import annotations

from typing import Any

from bench.bench_loop import attribute

PERIOD_US = 2000.0


def _fly(windows: list[tuple[float, float, float, int]], **floor: Any) -> dict[str, Any]:
    base: dict[str, Any] = {"late_marks": [], "slow_marks": {0: [], 1: []}}
    base.update(floor)
    return {"control_period_us": PERIOD_US, "miss_windows": windows, "floor": base,
            "watchdog": {"stalls": []}}


def test_a_miss_is_the_process_s_unless_the_host_is_seen() -> None:
    miss = [(10.0, 10.003, 0.0025, 0)]            # 3 ms late, 2.5 ms on a CPU, ended on CPU 0
    assert attribute(_fly(miss))["process"] == 1
    assert attribute(_fly(miss, late_marks=[(10.001, 0.002)]))["seen_by_floor"] == 1
    # the floor on CPU 0 ran its unit of work slow meanwhile: a slow CPU, not the process
    att = attribute(_fly(miss, slow_marks={0: [(10.002, 5e-5)], 1: []}))
    assert (att["slow_cpu"], att["process"]) == (1, 0)
    # ... but only the CPU the tick ran on counts, and only around the event
    assert attribute(_fly(miss, slow_marks={0: [], 1: [(10.002, 5e-5)]}))["process"] == 1
    assert attribute(_fly(miss, slow_marks={0: [(10.5, 5e-5)], 1: []}))["process"] == 1


def test_catch_up_ticks_join_their_event_and_the_watchdog_names_the_host() -> None:
    windows = [(10.0, 10.004, 0.001, 1), (10.002, 10.0045, 0.0004, 1)]
    fly = _fly(windows)
    fly["watchdog"]["stalls"] = [{"deadline_s": 10.0, "cause": "steal"}]
    att = attribute(fly)
    assert att["events"] == 1 and att["host_by_watchdog"] == 2 and att["process"] == 0
    fly["watchdog"]["stalls"] = [{"deadline_s": 10.0, "cause": "work", "stacks": {}}]
    att = attribute(fly)
    assert att["process"] == 2 and att["process_events"] == 1
    assert att["process_misses"][0]["tick_cpu_us"] == [1000, 400]


def test_a_process_miss_carries_where_its_time_went() -> None:
    windows = [(10.0, 10.003, 0.0025, 0), (20.0, 20.0025, 0.002, 1)]
    fly = _fly(windows)
    fly["miss_phases_us"] = [{"inbox": 5, "supervision": 2100}, {"inbox": 7, "plant": 1800}]
    att = attribute(fly)
    assert att["process"] == 2
    assert [m["phases_us"] for m in att["process_misses"]] == [
        [{"inbox": 5, "supervision": 2100}], [{"inbox": 7, "plant": 1800}]]
    assert attribute(_fly(windows))["process_misses"][0]["phases_us"] == [None]


def test_a_miss_off_its_cpu_without_a_context_switch_is_not_the_process_s() -> None:
    """(t0, t1, cpu, on, work, blocked, preempted): 2.6 ms from the deadline to the end of a
    wake-up of 2.4 ms with 0.4 ms on a CPU; it missed by 0.6 ms."""
    def window(blocked: int, preempted: int, cpu: float = 0.0004) -> list[Any]:
        return [(10.0, 10.0026, cpu, 0, 0.0024, blocked, preempted)]
    att = attribute(_fly(window(0, 0)))                 # 2 ms off it, unswitched: vCPU taken
    assert (att["off_cpu_unswitched"], att["process"]) == (1, 0)
    assert attribute(_fly(window(1, 0)))["process"] == 1      # it blocked (GIL, I/O): ours
    assert attribute(_fly(window(0, 1)))["process"] == 1      # preempted: counted as ours
    # on its CPU most of the time: the 0.2 ms off it does not explain a 0.6 ms miss
    assert attribute(_fly(window(0, 0, cpu=0.0022)))["process"] == 1
    # a record without switch counts (older stats) is judged without this rule
    assert attribute(_fly([(10.0, 10.0026, 0.0004, 0)]))["process"] == 1


def test_a_miss_whose_own_cpu_probe_ran_slow_is_the_host_s() -> None:
    """(..., probe at the wake-up's start, at its end [s]): the probe's medians are 4 and
    2 us; a wake-up with either 3x its median ran on a slow CPU."""
    def window(start_s: float, end_s: float, preempted: int = 0) -> list[Any]:
        return [(10.0, 10.003, 0.0025, 0, 0.0025, 0, preempted, start_s, end_s)]

    def att(start_s: float, end_s: float) -> dict[str, Any]:
        fly = _fly(window(start_s, end_s))
        fly["cpu_probe"] = {"start_p50_us": 4.0, "end_p50_us": 2.0}
        return attribute(fly)
    slow = att(4e-6, 7e-6)                              # the end probe 3.5x its median
    assert (slow["slow_cpu_probe"], slow["process"]) == (1, 0)
    assert slow["probe_slow_misses"][0]["probe_us"] == [[4.0, 7.0]]
    assert att(13e-6, 2e-6)["slow_cpu_probe"] == 1      # the start probe 3.25x
    normal = att(11e-6, 5e-6)                           # under 3x both: the process's
    assert (normal["slow_cpu_probe"], normal["process"]) == (0, 1)
    assert normal["process_misses"][0]["probe_us"] == [[11.0, 5.0]]
    # a run without a probe (no medians, NaN probe times) is judged without this rule
    nan = float("nan")
    assert attribute(_fly(window(nan, nan)))["process"] == 1
    assert attribute(_fly(window(4e-6, 7e-6)))["process"] == 1


def test_a_slow_probe_in_a_catch_up_wake_up_marks_the_whole_event() -> None:
    windows = [(10.0, 10.004, 0.0035, 0, 0.0035, 0, 0, 4e-6, 2e-6),
               (10.002, 10.0045, 0.0004, 0, 0.0004, 0, 0, 20e-6, 2e-6)]
    fly = _fly(windows)
    fly["cpu_probe"] = {"start_p50_us": 4.0, "end_p50_us": 2.0}
    att = attribute(fly)
    assert att["events"] == 1 and att["slow_cpu_probe"] == 2 and att["process"] == 0


def test_the_latest_wake_up_of_the_process_s_own_events_is_kept() -> None:
    """(t0, t1, cpu, on, work, ...): a wake-up's lateness is its deadline-to-end less its
    work; only events left to the process count."""
    windows = [(10.0, 10.003, 0.0025, 0, 0.0025, 0, 0),        # woke 0.5 ms late
               (10.002, 10.0045, 0.0004, 0, 0.0005, 0, 0),     # catch-up: woke 2 ms late
               (20.0, 20.009, 0.0, 1, 0.001, 0, 0)]            # 8 ms late: the floor saw it
    att = attribute(_fly(windows, late_marks=[(20.0, 0.007)]))
    assert att["seen_by_floor"] == 1 and att["process_events"] == 1
    assert abs(att["process_max_lateness_us"] - 2000.0) < 1e-6


def test_a_process_miss_lists_its_page_faults() -> None:
    windows = [(10.0, 10.003, 0.0025, 0, 0.0025, 0, 0, 4e-6, 2e-6, 3)]
    fly = _fly(windows)
    fly["cpu_probe"] = {"start_p50_us": 4.0, "end_p50_us": 2.0}
    assert attribute(fly)["process_misses"][0]["page_faults"] == [3]
    assert attribute(_fly([(10.0, 10.003, 0.0025, 0)]))["process_misses"][0]["page_faults"] \
        == [-1]                                       # older records: unknown
