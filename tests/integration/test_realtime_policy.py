"""The two rules of ``bridge.realtime`` on real vehicle processes: only the loop threads run
real time (nothing inherited from a real-time parent), and a loop that cannot keep its period
gives the CPU back. They need SCHED_FIFO (root or CAP_SYS_NICE: CI runs as root)."""

from __future__ import annotations

import os
import time

import pytest

from bridge.realtime import (
    RT_PRIORITY_CLIENT,
    RT_PRIORITY_CONTROL,
    RT_PRIORITY_IO,
    is_realtime,
    may_lock_memory,
    set_fifo,
    set_normal,
)
from tests.integration.sitl_harness import SitlVehicle, in_realtime_thread


def _fifo_permitted() -> bool:
    if set_fifo(RT_PRIORITY_CLIENT):
        return False
    set_normal()
    return True


pytestmark = pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted")


def thread_priorities(pid: int) -> list[int]:
    """Real-time priority of each thread of process ``pid`` (0: the normal policy)."""
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.append(os.sched_getparam(int(tid)).sched_priority if is_realtime(int(tid))
                       else 0)
        except OSError:
            continue                              # a thread that ended meanwhile
    return out


def test_a_vehicle_started_by_a_real_time_client_runs_only_its_loops_real_time() -> None:
    """The bug this guards (two test vehicles at 94 % of a core for 16 minutes): a vehicle
    spawned from a SCHED_FIFO thread inherited FIFO 8 on every thread, and its design thread
    spun in OpenBLAS waiting for workers queued behind it. Now the process leaves the
    inherited policy at start and its loop threads take their own."""
    def start() -> SitlVehicle:
        assert is_realtime()                         # this client thread runs at FIFO 8
        return SitlVehicle(realtime=True).start()
    v = in_realtime_thread(start)
    try:
        prios = thread_priorities(v.pid)
        assert RT_PRIORITY_CLIENT not in prios, (prios, v.output())
        assert RT_PRIORITY_CONTROL in prios and RT_PRIORITY_IO in prios, prios
        assert 0 in prios, prios                     # the main thread: the normal policy
        assert "inherited real-time policy" in v.output(), v.output()
    finally:
        v.stop()


def test_a_loop_that_cannot_keep_its_period_leaves_sched_fifo() -> None:
    """Both loops at 1 kHz and 100 x real time: a 10 us period with a position step in every
    tick, shorter than any tick, so the loop never sleeps. After RT_OVERRUN_S it says so and
    runs at the normal policy, so the machine is not starved (a SCHED_FIFO loop that never
    sleeps keeps a core to itself). (At the default rates, --speed 100 alone is not enough:
    a vehicle at rest ticks a position period at once, 100 us, which its ~60 us idle tick keeps
    up with once the controller is designed; the test passed only when the guard tripped
    during the design, and failed under load when the design finished first.)"""
    with SitlVehicle(realtime=True, extra_args=["--speed", "100", "--attitude-hz", "1000",
                                                "--position-hz", "1000"]) as v:
        deadline = time.monotonic() + 60.0
        while "leaving SCHED_FIFO" not in v.output() and time.monotonic() < deadline:
            v.check_alive()
            time.sleep(0.2)
        assert "leaving SCHED_FIFO" in v.output(), v.output()
        assert "cannot keep its period" in v.output()
        assert RT_PRIORITY_CONTROL not in thread_priorities(v.pid), thread_priorities(v.pid)
        v.stop()
    assert v.stats is not None
    assert v.stats["realtime"]["control"] is False and v.stats["realtime"]["io"] is False
    assert "cannot keep its period" in v.stats["realtime"]["left"]


def test_a_real_time_vehicle_keeps_its_memory_locked() -> None:
    """``lock_memory``: with SCHED_FIFO loops and CAP_IPC_LOCK (or no RLIMIT_MEMLOCK) the
    vehicle's touched pages stay in memory (VmLck grows past zero), so no tick waits for a page
    read back from disk; without them it does not lock (later allocations could fail under a
    finite limit) and its stats say why."""
    permitted = may_lock_memory()       # the vehicle inherits this process's capabilities
    with SitlVehicle(realtime=True) as v:          # (started: its ready line is out)
        deadline = time.monotonic() + 30.0
        locked_kb = 0
        # (polled until mlockall, called as the control thread starts, has counted the
        # interpreter's pages, not until the first page is counted: 4 kB once, loaded)
        while permitted and locked_kb <= 10_000 and time.monotonic() < deadline:
            v.check_alive()
            with open(f"/proc/{v.pid}/status") as f:
                locked_kb = next(int(ln.split()[1]) for ln in f if ln.startswith("VmLck:"))
            time.sleep(0.2)
        v.stop()
    assert v.stats is not None
    memory = v.stats["realtime"]["memory"]
    if permitted:
        assert locked_kb > 10_000, locked_kb          # the interpreter's pages at least
        assert memory == "locked", v.stats["realtime"]
    else:
        assert memory.startswith("no CAP_IPC_LOCK"), v.stats["realtime"]
