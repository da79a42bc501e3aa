"""Stall attribution of the loop watchdog (pure: records built by hand, no threads)."""

from __future__ import annotations

import gc

from bridge.watchdog import (
    GcPass,
    GcRecorder,
    Stall,
    TaskFiles,
    TaskSample,
    _counter,
    sample_task,
    stack_of,
    task_state,
    task_syscall,
)


def _busy(cpu_s: float = 0.02) -> None:
    """Compute for ``cpu_s`` of this thread's CPU time: the kernel adds a running thread's
    time to ``schedstat`` at scheduler ticks (4 ms here), so a fixed short loop may not
    cross one on a fast machine."""
    import time
    t = time.thread_time()
    while time.thread_time() - t < cpu_s:
        sum(range(1000))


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


def _accounted(after: TaskSample, **kw: object) -> Stall:
    st = _stall(in_tick=True, control_state="R", control_syscall="running", **kw)
    st.account(TaskSample(1.0, 5.0, 2.0, 10, 3, 0, 40.0), after)
    return st


def test_kernel_account_of_a_late_tick() -> None:
    # 10 ms window: on a CPU all the time -> the tick's own work
    st = _accounted(TaskSample(1.010, 5.010, 2.0, 10, 3, 0, 40.0))
    assert abs(st.exec_frac - 1.0) < 1e-9 and st.cpu_wait_frac == 0.0
    assert st.stolen_frac < 1e-9
    assert st.cause == "work"
    # 1 ms on a CPU, 1 ms runnable, never blocked: the hypervisor had the vCPU for 8 ms
    st = _accounted(TaskSample(1.010, 5.001, 2.001, 10, 3, 0, 40.01))
    assert abs(st.stolen_frac - 0.8) < 1e-9 and st.host_steal_s > 0 and st.cause == "steal"
    # the same, but it blocked meanwhile: off-CPU time is not proof of steal
    st = _accounted(TaskSample(1.010, 5.001, 2.001, 11, 3, 0, 40.0))
    assert st.stolen_frac != st.stolen_frac and st.blocked == 1 and st.cause == "work"
    # runnable without a CPU most of the time
    st = _accounted(TaskSample(1.010, 5.002, 2.008, 10, 4, 0, 40.0))
    assert st.preempted == 1 and st.cause == "cpu"
    # a page fault that read a disk
    assert _accounted(TaskSample(1.010, 5.002, 2.0, 11, 3, 1, 40.0)).cause == "fault"


def test_sample_task_reads_this_thread() -> None:
    import threading
    import time

    a = sample_task(threading.get_native_id())
    _busy()
    b = sample_task(threading.get_native_id())
    assert b.exec_s > a.exec_s and b.wait_s >= a.wait_s and b.nvcsw >= a.nvcsw >= 0
    assert a.majflt >= 0 and b.t_s > a.t_s and b.steal_s >= a.steal_s
    assert time.perf_counter() >= b.t_s
    assert sample_task(0).exec_s != sample_task(0).exec_s          # no such thread: nan


def test_kept_open_files_read_the_same_as_fresh_ones() -> None:
    import threading

    tid = threading.get_native_id()
    files = TaskFiles(tid)
    try:
        a = sample_task(tid, files)
        _busy()
        b = sample_task(tid, files)                 # re-read at offset 0: the new values
        fresh = sample_task(tid)
        assert b.exec_s > a.exec_s and fresh.exec_s >= b.exec_s
        assert b.nvcsw >= 0 and b.nivcsw >= 0 and fresh.nvcsw >= b.nvcsw
        assert (b.majflt, b.steal_s) <= (fresh.majflt, fresh.steal_s)
        assert task_state(tid, files) == task_state(tid) == "R"
        # (a thread reading its own: the read itself, a different call each way)
        assert task_syscall(tid, files).startswith("syscall ")
    finally:
        files.close()
    assert files.read("stat") == ""                 # closed: nothing to read


def test_status_counters_are_told_apart() -> None:
    text = "Name:\tx\nvoluntary_ctxt_switches:\t12\nnonvoluntary_ctxt_switches:\t3\n"
    assert _counter(text, "\nvoluntary_ctxt_switches:") == 12
    assert _counter(text, "nonvoluntary_ctxt_switches:") == 3
    assert _counter("nonvoluntary_ctxt_switches:\t7", "nonvoluntary_ctxt_switches:") == 7
    assert _counter(text, "missing:") == -1


def test_stacks_are_kept_raw_and_formatted_in_the_record() -> None:
    import sys

    def inner() -> list[tuple[str, int, str]]:
        return stack_of(sys._getframe(), depth=2)
    frames = inner()
    assert [f[2] for f in frames] == ["test_stacks_are_kept_raw_and_formatted_in_the_record",
                                      "inner"]
    st = _stall(stacks={"sitl-control": frames})
    lines = st.to_json()["stacks"]["sitl-control"]
    assert lines[-1].startswith('  File "') and lines[-1].endswith(", in inner\n")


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
