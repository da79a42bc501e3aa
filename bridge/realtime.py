"""SCHED_FIFO: the priority of every real-time thread of a machine running flightcore, the one
call that sets it, and the two rules that keep a real-time thread from starving the machine
(Linux; root or CAP_SYS_NICE).

1. **Only the loop threads run real time.** A real-time policy must not leak into threads or
   processes that compute: a SCHED_FIFO thread in a threaded OpenBLAS call busy-waits for its
   worker threads, which are queued behind it at the same priority (measured: two processes at
   FIFO 8 solving a 12-state Riccati equation did 17 and 27 solves in 10 s against 2139 and
   2651 with one BLAS thread; two test vehicles whose design thread had inherited FIFO 8 spun at
   94 % of a core each for 16 minutes). So the vehicle's threads are set with
   ``SCHED_RESET_ON_FORK`` (threads and processes they start begin at the normal policy), a
   flightcore process that inherited a real-time policy leaves it at start
   (``leave_inherited``), and its BLAS is single-threaded (``single_threaded_blas``: the
   stack's matrices are at most 24 x 24, where a BLAS thread pool only costs).
2. **A loop that cannot keep its period gives the CPU back.** ``OverrunGuard``: a SCHED_FIFO
   loop that has not slept for ``RT_OVERRUN_S`` runs at the normal policy from then on.

And a real-time process keeps its memory: ``lock_memory`` (``mlockall`` on fault), so a page
the loop uses is never paged out and read back from disk inside a tick (the stall watchdog saw
such a major fault in a 20 s flight on a VM with 23 GB free: the kernel had dropped a cold
page of the process anyway).
"""

from __future__ import annotations

import contextlib
import math
import os

# The loops sleep nearly all the time; higher preempts lower.
RT_PRIORITY_FLOOR = 40        # a bench's OS-floor sleep loop: above every vehicle thread, so
                              # what delays it is the host's, never the vehicle's own work
RT_PRIORITY_WATCHDOG = 30     # the stall watchdog: wakes only when the loop is already late
RT_PRIORITY_CONTROL = 20      # the vehicle's control loop
RT_PRIORITY_IO = 10           # the vehicle's I/O thread and the design pool's helpers
RT_PRIORITY_CLIENT = 8        # fly / companion --realtime: below the vehicle on a shared machine
RT_PRIORITY_MQTT = 5          # the in-process MQTT publishers (they take the GIL too)
RT_OVERRUN_S = 2.0            # a real-time loop that has not slept this long leaves SCHED_FIFO

_REALTIME_POLICIES = frozenset(getattr(os, name) for name in ("SCHED_FIFO", "SCHED_RR")
                               if hasattr(os, name))
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


def single_threaded_blas() -> None:
    """Rule 1, before NumPy is first imported: one BLAS thread unless the user chose otherwise
    (``OPENBLAS_NUM_THREADS``). Measured at normal priority, two processes solving a 12-state
    Riccati equation: 755 and 935 solves in 10 s with OpenBLAS's default threads, 2798 and 2234
    with one."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def set_fifo(priority: int, tid: int = 0, *, inherit: bool = False) -> str:
    """SCHED_FIFO at ``priority`` for thread (or process) ``tid`` (0: the calling thread).

    Threads and processes it starts later begin at the normal policy, unless ``inherit`` (a
    client whose own helper threads must run real time too; a flightcore process it starts
    leaves the policy again, ``leave_inherited``). Returns "" when granted, else the reason.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "no SCHED_FIFO on this system"
    policy = os.SCHED_FIFO if inherit else os.SCHED_FIFO | _RESET_ON_FORK
    try:
        os.sched_setscheduler(tid, policy, os.sched_param(priority))
    except OSError as exc:
        return exc.strerror or str(exc)
    return ""


MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
CAP_IPC_LOCK = 14


def may_lock_memory() -> bool:
    """Whether locking cannot later make an allocation fail: CAP_IPC_LOCK, or no limit."""
    try:
        import resource
        if resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY:
            return True
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> CAP_IPC_LOCK & 1)
    except (ImportError, OSError, ValueError):
        pass
    return False


def lock_memory() -> str:
    """Keep every page of the process in memory once it has been touched (``mlockall`` with
    ``MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT``: nothing is faulted in ahead, nothing touched
    is paged out). Only with CAP_IPC_LOCK or an unlimited RLIMIT_MEMLOCK: under a finite
    limit a locked process's later allocations fail once it is reached. Returns "" when
    locked, else why not."""
    if not hasattr(os, "sched_setscheduler"):
        return "not Linux"
    if not may_lock_memory():
        return "no CAP_IPC_LOCK and a finite RLIMIT_MEMLOCK"
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) != 0:
        return f"mlockall: {os.strerror(ctypes.get_errno())}"
    return ""


def next_on_grid(t_s: float, period_s: float) -> float:
    """The first multiple of ``period_s`` after ``t_s`` [s] (``time.perf_counter``, the
    system's monotonic clock, the same in every process). A real-time loop's deadlines sit
    on this grid, so another process can keep clear of them (``bench loop``'s floor wakes
    half a period after each)."""
    return (math.floor(t_s / period_s) + 1) * period_s


def set_normal(tid: int = 0) -> None:
    """The normal policy (SCHED_OTHER) for thread ``tid`` (0: the calling thread)."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):        # the thread is gone: nothing to give back
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


def is_realtime(tid: int = 0) -> bool:
    """Whether thread ``tid`` (0: the calling thread) runs under a real-time policy."""
    if not hasattr(os, "sched_getscheduler"):
        return False
    try:
        return (os.sched_getscheduler(tid) & ~_RESET_ON_FORK) in _REALTIME_POLICIES
    except OSError:
        return False


def leave_inherited() -> str:
    """Process start: leave a real-time policy inherited from the parent (``chrt``, a real-time
    client that started this process), so only the threads that ask for it (``--realtime``)
    run real time. Returns a note when it did, else ""."""
    if not is_realtime():
        return ""
    priority = os.sched_getparam(0).sched_priority
    set_normal()
    return (f"started with an inherited real-time policy (priority {priority}): running at "
            "the normal policy; --realtime gives the loop threads theirs")


class OverrunGuard:
    """Rule 2: feed it each wake-up of a real-time loop; it says when the loop has not slept
    for ``limit_s`` (it is behind its schedule on every wake-up: ticks dearer than the period,
    or catching up without end) and should leave SCHED_FIFO. Says so once."""

    __slots__ = ("limit_s", "since", "tripped")

    def __init__(self, limit_s: float = RT_OVERRUN_S) -> None:
        self.limit_s = limit_s
        self.since: float | None = None     # first of the wake-ups without a sleep before it
        self.tripped = False

    def overran(self, slept: bool, now: float) -> bool:
        """``slept``: the loop waited for this deadline; ``now`` [s]. True once, on trip."""
        if slept:
            self.since = None
            return False
        if self.since is None:
            self.since = now
            return False
        if self.tripped or now - self.since < self.limit_s:
            return False
        self.tripped = True
        return True
