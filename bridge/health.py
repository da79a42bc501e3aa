"""Loop health: tick rate, wake-up jitter, deadline misses, setpoint-to-actuation latency."""

from __future__ import annotations

import contextlib
import ctypes
import math
from array import array
from dataclasses import asdict, dataclass
from typing import Any

_sched_getcpu: Any = None             # glibc's getcpu (vDSO): the CPU this thread runs on
with contextlib.suppress(AttributeError, OSError):
    _sched_getcpu = ctypes.CDLL(None).sched_getcpu


def current_cpu() -> int:
    """The CPU the calling thread runs on now (-1 if unknown)."""
    return int(_sched_getcpu()) if _sched_getcpu is not None else -1


@dataclass(frozen=True, slots=True)
class HealthReport:
    """Summary of a real-time run (times in microseconds unless stated)."""

    target_hz: float
    rate_hz: float
    ticks: int
    wakeups: int               # loop wake-ups (several ticks per wake-up when idle)
    wall_s: float
    jitter_p50_us: float
    jitter_p99_us: float
    jitter_max_us: float
    work_p50_us: float
    work_p99_us: float
    work_max_us: float
    deadline_misses: int
    stalls: int                # freezes longer than the stall threshold (time paused)
    stall_s: float             # their total length [s]
    latency_n: int
    latency_p50_us: float      # arrival in the I/O thread -> start of the tick that uses it
    latency_p99_us: float
    latency_max_us: float
    rotor_latency_p50_us: float  # arrival -> rotor command computed from it (in that tick)
    rotor_latency_p99_us: float
    rotor_latency_max_us: float
    control_period_us: float
    position_period_us: float
    cpu_percent: float
    work_cpu_p99_us: float = math.nan   # the control thread's CPU time per wake-up
    work_cpu_max_us: float = math.nan
    jitter_max_unmissed_us: float = math.nan   # the latest wake-up that still ended in time
    # wake-ups in which the loop thread blocked (the GIL: another thread asked for it, it was
    # made to drop it and waited to get it back), was preempted, or took a page fault
    blocked_wakeups: int = -1
    preempted_wakeups: int = -1
    faulted_wakeups: int = -1
    # wake-ups the loop thread reached only after waiting again once its sleep ended (more
    # than one voluntary switch since the last wake-up: the GIL as it woke)
    rewaited_wakeups: int = -1

    def to_json(self) -> dict[str, float | int]:
        return asdict(self)

    def lines(self) -> list[str]:
        return [
            f"loop: {self.rate_hz:.1f} Hz (target {self.target_hz:.1f}) over {self.wall_s:.1f} s,"
            f" {self.ticks} ticks in {self.wakeups} wake-ups, {self.deadline_misses} deadline"
            f" misses ({self.stalls} freezes, {self.stall_s:.2f} s, vehicle time paused),"
            f" CPU {self.cpu_percent:.1f} %",
            f"jitter: p50 {self.jitter_p50_us:.0f} us, p99 {self.jitter_p99_us:.0f} us,"
            f" max {self.jitter_max_us:.0f} us; tick work p99 {self.work_p99_us:.0f} us",
            f"setpoint-to-actuation: n={self.latency_n} p50 {self.latency_p50_us:.0f} us,"
            f" p99 {self.latency_p99_us:.0f} us, max {self.latency_max_us:.0f} us"
            f" to the tick that uses it; to its rotor command p50"
            f" {self.rotor_latency_p50_us:.0f} us, p99 {self.rotor_latency_p99_us:.0f} us"
            f" (control period {self.control_period_us:.0f} us,"
            f" position period {self.position_period_us:.0f} us)",
        ]


def _pct(sorted_vals: list[float], q: float) -> float:
    if not sorted_vals:
        return math.nan
    i = min(len(sorted_vals) - 1, max(0, math.ceil(q * len(sorted_vals)) - 1))
    return sorted_vals[i]


class HealthMonitor:
    """Collects per-tick samples (preallocated-free ``array`` appends, O(1) per tick)."""

    def __init__(self, target_hz: float, position_hz: float) -> None:
        self.target_hz = target_hz
        self.position_hz = position_hz
        self.reset()

    def reset(self) -> None:
        """Forget the samples so far (start-up is not steady state)."""
        self.lateness = array("d")
        self.work = array("d")
        self.work_cpu = array("d")     # the control thread's CPU time in the wake-up [s]
        self.latency = array("d")
        self.rotor_latency = array("d")
        self.misses = 0
        self.miss_at = array("d")      # deadline [s, perf_counter] of each miss (attribution)
        self.miss_late = array("d")    # its lateness [s]
        self.miss_cpu = array("d")     # CPU time of its wake-up [s] (on a CPU, or not)
        self.miss_on = array("i")      # the CPU it ended on (-1: unknown)
        self.miss_phases: list[tuple[float, ...]] = []   # where its time went [s], or ()
        self.miss_work = array("d")    # wake-up to end [s] (minus miss_cpu: off its CPU)
        self.miss_blocked = array("i")     # voluntary switches in it (GIL, I/O; -1: unknown)
        self.miss_preempted = array("i")   # involuntary ones (a higher priority; -1 unknown)
        self.miss_faults = array("i")      # page faults in it (minor + major; -1: unknown)
        self.miss_waits_before = array("i")    # voluntary switches since the last wake-up
        # the CPU-speed probe (bridge.cpu_probe) at the start and end of every wake-up [s]
        self.probe_start = array("d")
        self.probe_end = array("d")
        self.miss_probe_start = array("d")
        self.miss_probe_end = array("d")
        self.late_max_unmissed = 0.0
        self.blocked_wakeups = self.preempted_wakeups = self.faulted_wakeups = 0
        self.rewaited_wakeups = 0
        self.counted_switches = False
        self.ticks = 0
        self.stalls = 0
        self.stall_s = 0.0

    def tick(self, lateness_s: float, work_s: float, missed: bool, ticks: int = 1,
             deadline_s: float = 0.0, cpu_s: float = math.nan,
             phases_s: tuple[float, ...] | None = None,
             switches: tuple[int, int, int, int] = (-1, -1, -1, -1),
             probe_s: tuple[float, float] | None = None) -> None:
        """One wake-up of the loop that ran ``ticks`` control ticks (more when idle):
        ``work_s`` wall time [s] from wake-up to the end, ``cpu_s`` the control thread's CPU
        time in it (``time.thread_time``: a long wake-up with little CPU time was off its
        CPU, blocked or taken, not working), ``phases_s`` where a missed one's time went
        (the runner's ``MISS_PHASES``), ``switches`` its voluntary and involuntary context
        switches and its page faults (``getrusage(RUSAGE_THREAD)``: a wake-up off its CPU
        that neither blocked nor was preempted had its vCPU taken by the host; a fault is
        the kernel's work inside the wake-up, on its CPU), and the voluntary switches since
        the last wake-up ended (the sleep is one: more is a wait after it, for the GIL as the
        thread woke, which the wake-up's own count cannot see), counted for all, kept for
        misses;
        ``probe_s`` the CPU-speed probe's time at its start and end (``bridge.cpu_probe``;
        None without one), kept for every wake-up."""
        self.lateness.append(lateness_s)
        self.work.append(work_s)
        self.work_cpu.append(cpu_s)
        if switches[0] >= 0:
            self.counted_switches = True
            self.blocked_wakeups += switches[0] > 0
            self.preempted_wakeups += switches[1] > 0
            self.faulted_wakeups += switches[2] > 0
        if switches[3] > 1:
            self.rewaited_wakeups += 1
        if not missed:
            if lateness_s > self.late_max_unmissed:
                self.late_max_unmissed = lateness_s
        else:
            self.misses += 1
            self.miss_at.append(deadline_s)
            self.miss_late.append(lateness_s + work_s)
            self.miss_cpu.append(cpu_s)
            self.miss_on.append(current_cpu())
            self.miss_phases.append(phases_s or ())
            self.miss_work.append(work_s)
            self.miss_blocked.append(switches[0])
            self.miss_preempted.append(switches[1])
            self.miss_faults.append(switches[2])
            self.miss_waits_before.append(switches[3])
            self.miss_probe_start.append(probe_s[0] if probe_s else math.nan)
            self.miss_probe_end.append(probe_s[1] if probe_s else math.nan)
        if probe_s is not None:
            self.probe_start.append(probe_s[0])
            self.probe_end.append(probe_s[1])
        self.ticks += ticks

    def stall(self, seconds: float) -> None:
        """The loop woke ``seconds`` late: a freeze (vehicle time paused over it)."""
        self.stalls += 1
        self.stall_s += seconds
        self.misses += 1

    def probe_summary(self, slow_factor: float = 3.0) -> dict[str, float | int]:
        """The probe's medians [us] at the start and end of a wake-up, and how many wake-ups
        had one ``slow_factor`` times its median (empty without a probe)."""
        if not self.probe_start:
            return {}
        med_a = _pct(sorted(self.probe_start), 0.5)
        med_b = _pct(sorted(self.probe_end), 0.5)
        slow = sum(a > slow_factor * med_a or b > slow_factor * med_b
                   for a, b in zip(self.probe_start, self.probe_end, strict=True))
        return {"wakeups": len(self.probe_start), "start_p50_us": med_a * 1e6,
                "end_p50_us": med_b * 1e6, "slow_factor": slow_factor, "slow_wakeups": slow}

    def setpoint_latency(self, to_tick_s: float, to_rotors_s: float) -> None:
        self.latency.append(to_tick_s)
        self.rotor_latency.append(to_rotors_s)

    def report(self, wall_s: float, cpu_s: float, speed: float = 1.0) -> HealthReport:
        lat = sorted(x * 1e6 for x in self.lateness)
        work = sorted(x * 1e6 for x in self.work)
        work_cpu = sorted(x * 1e6 for x in self.work_cpu if x == x)
        sp = sorted(x * 1e6 for x in self.latency)
        rot = sorted(x * 1e6 for x in self.rotor_latency)
        n = self.ticks
        return HealthReport(
            target_hz=self.target_hz * speed, rate_hz=n / wall_s if wall_s > 0 else math.nan,
            ticks=n, wakeups=len(lat), wall_s=wall_s,
            jitter_p50_us=_pct(lat, 0.5), jitter_p99_us=_pct(lat, 0.99),
            jitter_max_us=lat[-1] if lat else math.nan,
            work_p50_us=_pct(work, 0.5), work_p99_us=_pct(work, 0.99),
            work_max_us=work[-1] if work else math.nan,
            deadline_misses=self.misses, stalls=self.stalls, stall_s=self.stall_s,
            latency_n=len(sp),
            latency_p50_us=_pct(sp, 0.5), latency_p99_us=_pct(sp, 0.99),
            latency_max_us=sp[-1] if sp else math.nan,
            rotor_latency_p50_us=_pct(rot, 0.5), rotor_latency_p99_us=_pct(rot, 0.99),
            rotor_latency_max_us=rot[-1] if rot else math.nan,
            control_period_us=1e6 / (self.target_hz * speed),
            position_period_us=1e6 / (self.position_hz * speed),
            cpu_percent=100.0 * cpu_s / wall_s if wall_s > 0 else math.nan,
            work_cpu_p99_us=_pct(work_cpu, 0.99),
            work_cpu_max_us=work_cpu[-1] if work_cpu else math.nan,
            jitter_max_unmissed_us=self.late_max_unmissed * 1e6 if lat else math.nan,
            **({"blocked_wakeups": self.blocked_wakeups,
                "preempted_wakeups": self.preempted_wakeups,
                "faulted_wakeups": self.faulted_wakeups,
                "rewaited_wakeups": self.rewaited_wakeups} if self.counted_switches else {}),
        )
