"""A CPU-speed probe for the control thread: a fixed register-only compiled unit of work,
timed at the start and the end of every wake-up while the stall watchdog is on.

Why: on a VM the vCPU itself runs slower at times. Measured here (a 2-core KVM guest): a
fixed compiled loop, alone on its CPU with nothing else in the guest, took up to 30-57x its
median, slow for up to 5-24 ms at a time, mostly on one vCPU at a time (two probes pinned
to the two vCPUs were slow together at 1-2.4x the rate chance gives: ``python -m bench
cpu``); a single-threaded lockstep vehicle
with the collector off had 28 ticks 4-11x their median in 90 s, 21 of them with this probe
(2000 turns) 3x slow right before or after the tick (0.4 % of all probes were). In the
real-time vehicle 1.8 % of all wake-ups have a probe 3x slow (the one right after the sleep
varies more), and 14 of the 20 misses that no other rule of ``bench loop`` explained in a
10-minute run (70 %, 40x that rate). The bench's floor process, asleep 99 % of the time,
sees such a window only when one of its wake-ups falls in it; the control thread, on its
CPU a quarter of the time, is in far more of them. The probe is the floor's unit of work
inside the wake-up itself.

What can make it slow: only the CPU. It touches no memory (a dependent multiply-add chain in
registers: no cache misses, no page faults), makes no system call, holds the GIL (compiled,
not ``nogil``), and is too short for the collector. Preemption is counted separately (the
wake-up's involuntary context switches); an SMT sibling busy on the same core slows it at
most ~2x, below the bench's 3x mark. Interrupts landing in it are counted in its time (this
kernel has no IRQ time accounting), a few microseconds each.

Without numba there is no probe (a Python loop allocates a float object per turn).
"""

from __future__ import annotations

import time

from flightcore.fast import available, njit

PROBE_TURNS = 500          # ~2 us warm on a 2 GHz core (~4 us right after a sleep)


@njit
def _chain(turns: int) -> float:
    """``turns`` dependent multiply-adds in registers (the result keeps the loop)."""
    a = 1.0
    for _ in range(turns):
        a = a * 1.0000001 + 1e-9
    return a


class CpuProbe:
    """Times one fixed unit of compiled work [s] on ``time.perf_counter``."""

    __slots__ = ("_perf", "turns")

    def __init__(self, turns: int = PROBE_TURNS) -> None:
        self.turns = turns
        self._perf = time.perf_counter
        _chain(turns)                   # compile (first run ever) or load the cache now

    def __call__(self) -> float:
        perf = self._perf
        t0 = perf()
        _chain(self.turns)
        return perf() - t0


def make_probe(turns: int = PROBE_TURNS) -> CpuProbe | None:
    """A probe, or None without numba."""
    return CpuProbe(turns) if available() else None
