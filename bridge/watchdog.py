"""Stall watchdog of the real-time loop: who held the process when a control tick was late.

A thread blocked on a one-shot kernel timer (``DeadlineTimer``, Linux timerfd) that the
control thread re-arms at each deadline for deadline + ``bound_s``: a tick finished in time
re-arms it before it fires, so the watchdog sleeps (without the GIL) through ticks that are on
time and wakes only for a late one. Then it records a ``Stall``: every thread's Python stack
(``sys._current_frames``), the Linux state of the control thread (``R`` = running or
runnable; ``S`` = asleep: on a futex after its deadline, waiting for the GIL held by the
thread whose stack is shown) and the kernel's account of it from detection to the end of the
tick (``TaskSample``: time on a CPU, time runnable without one, voluntary and involuntary
context switches, page faults, and the hypervisor's steal of the CPUs), plus every cyclic-GC
pass (``gc.callbacks``) that overlapped it. It costs the loop one system call per tick
(``arm``) and one wake-up per late tick. (The first version slept to each deadline + bound
in Python and polled: three GIL wake-ups per tick, which tripled a vehicle's CPU and
perturbed what it watched.)

Steal: with paravirtual steal accounting (KVM, ``CONFIG_PARAVIRT_TIME_ACCOUNTING``) the
kernel leaves the time the host ran something else on a vCPU out of the thread's on-CPU time
and out of its run-queue wait, so a thread that neither blocked nor waited and still ran less
than the wall time had its vCPU taken: from inside the guest that looks like a long tick.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any

from bridge.realtime import set_fifo

MAX_STALLS = 50                # stalls recorded with their stacks
MAX_KEPT = 20_000              # stalls recorded at all (later ones only counted)
GC_EVENTS = 512                # recent GC passes kept


@dataclass(frozen=True, slots=True)
class GcPass:
    """One cyclic-GC pass: start on ``time.perf_counter`` [s], duration [s], generation."""

    t_s: float
    dur_s: float
    generation: int
    thread: str
    collected: int


@dataclass(slots=True)
class Stall:
    """A control tick later than the bound (times on ``time.perf_counter`` [s])."""

    deadline_s: float
    lateness_s: float = float("nan")       # filled in when the control thread wakes
    detected_s: float = float("nan")
    control_state: str = "?"               # /proc task state at detection: R, S, D, ...
    control_syscall: str = "?"             # what it is blocked in: sleep, futex (GIL), ...
    cpu_wait_frac: float = float("nan")    # share of detection..end runnable without a CPU
    exec_frac: float = float("nan")        # share of detection..end on a CPU
    stolen_frac: float = float("nan")      # share neither on a CPU nor waiting nor blocked
    blocked: int = -1                      # voluntary context switches detection..end
    preempted: int = -1                    # involuntary ones
    major_faults: int = -1                 # page faults that waited for a disk
    host_steal_s: float = float("nan")     # /proc/stat steal of all CPUs meanwhile (10 ms)
    watchdog_late_s: float = 0.0           # how late the watchdog itself woke [s]
    in_tick: bool = False                  # it had woken and was held up inside the tick
    overrun_s: float = float("nan")        # deadline to the end of that tick [s]
    at_detect: TaskSample | None = None
    gc: list[GcPass] = field(default_factory=list)
    # each thread's innermost frames (file, line, function), formatted by to_json
    stacks: dict[str, list[tuple[str, int, str]]] = field(default_factory=dict)

    @property
    def cause(self) -> str:
        """Best attribution: ``gc`` (a collector pass overlapped), ``cpu`` (runnable, no CPU,
        most of the time until the tick ended: other threads, processes or the host),
        ``steal`` (most of that time neither on a CPU nor waiting for one nor blocked: the
        hypervisor had its vCPU), ``fault`` (a page fault waited for a disk), ``gil`` (blocked
        on a futex after its deadline: waiting for the GIL another thread holds), ``timer``
        (still in its sleep after the deadline: the kernel/host woke it late), ``work`` (on a
        CPU: this tick, or the one before it still running, took longer than the period), or
        ``unknown``. State R is running *or* runnable, so only the run-queue share tells a
        long tick from CPU starvation (not measured: ``cpu``)."""
        if any(g.dur_s > 0.25 * self.overrun_s for g in self.gc):
            return "gc"
        if self.cpu_wait_frac > 0.5:
            return "cpu"
        if self.stolen_frac > 0.5:
            return "steal"
        if self.major_faults > 0:
            return "fault"
        if self.control_syscall in ("futex", "gil"):
            return "gil"
        if self.control_syscall == "sleep":
            return "timer"
        if self.control_state == "R" or self.control_syscall == "running":
            return "work" if self.cpu_wait_frac <= 0.5 else "cpu"
        return "unknown"

    def account(self, before: TaskSample, after: TaskSample) -> None:
        """Fill in the kernel's account of detection..end from two samples of the thread."""
        window = max(after.t_s - before.t_s, 1e-6)
        on_cpu, waited = after.exec_s - before.exec_s, after.wait_s - before.wait_s
        self.cpu_wait_frac = waited / window
        self.exec_frac = on_cpu / window
        self.blocked = after.nvcsw - before.nvcsw
        self.preempted = after.nivcsw - before.nivcsw
        self.major_faults = after.majflt - before.majflt
        self.host_steal_s = after.steal_s - before.steal_s
        if self.blocked == 0:          # never asleep: the rest of the wall time was stolen
            self.stolen_frac = max(0.0, 1.0 - self.exec_frac - self.cpu_wait_frac)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["cause"] = self.cause
        out["gc"] = [asdict(g) for g in self.gc]
        out["stacks"] = {name: [f'  File "{f}", line {ln}, in {fn}\n' for f, ln, fn in frames]
                         for name, frames in self.stacks.items()}
        return out


STACK_DEPTH = 6                # innermost frames kept per thread


def stack_of(frame: Any, depth: int = STACK_DEPTH) -> list[tuple[str, int, str]]:
    """A thread's innermost ``depth`` frames, outermost first (no source lines read: the
    stall is still going on and this holds the GIL)."""
    out: list[tuple[str, int, str]] = []
    while frame is not None and len(out) < depth:
        code = frame.f_code
        out.append((code.co_filename, frame.f_lineno, code.co_name))
        frame = frame.f_back
    out.reverse()
    return out


def _task_path(tid: int, name: str) -> str:
    return f"/proc/self/task/{tid}/{name}"


def task_state(tid: int, files: TaskFiles | None = None) -> str:
    """Linux scheduler state letter of thread ``tid`` ('?' if unreadable)."""
    try:
        if files is not None and files.tid == tid:
            return files.read("stat").rsplit(")", 1)[1].split()[0]
        with open(_task_path(tid, "stat")) as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return "?"


# x86_64 / aarch64 syscall numbers of what a stalled control thread can be blocked in
_SYSCALLS = {202: "futex", 98: "futex", 230: "sleep", 115: "sleep", 35: "sleep", 101: "sleep"}


def task_syscall(tid: int, files: TaskFiles | None = None) -> str:
    """The system call thread ``tid`` is blocked in (``sleep``, ``futex``, ``running``, ...)."""
    try:
        if files is not None and files.tid == tid:
            first = files.read("syscall").split()[0]
        else:
            with open(_task_path(tid, "syscall")) as f:
                first = f.read().split()[0]
    except (OSError, IndexError):
        return "?"
    if first == "running":
        return "running"
    try:
        return _SYSCALLS.get(int(first), f"syscall {first}")
    except ValueError:
        return first


_NAN = float("nan")
_USER_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


@dataclass(frozen=True, slots=True)
class TaskSample:
    """The kernel's running account of one thread, at ``t_s`` (``time.perf_counter`` [s]).

    ``exec_s`` on a CPU and ``wait_s`` runnable without one [s] (``schedstat``: ns, exact);
    ``nvcsw`` / ``nivcsw`` voluntary (it blocked) and involuntary (preempted) context
    switches (``status``); ``majflt`` page faults that read a disk (``stat``); ``steal_s``
    the hypervisor's steal summed over all CPUs [s] (``/proc/stat``, in 10 ms ticks)."""

    t_s: float
    exec_s: float = _NAN
    wait_s: float = _NAN
    nvcsw: int = -1
    nivcsw: int = -1
    majflt: int = -1
    steal_s: float = _NAN


class TaskFiles:
    """The /proc files of one thread (``stat``, ``status``, ``schedstat``, ``syscall``) and
    ``/proc/stat``, opened once and re-read with one ``pread`` each.

    The watchdog samples them while the control thread is late, holding the GIL the late
    tick needs: opening, reading and closing each file through Python's file objects, parsing
    ``status`` line by line, took 0.3 ms a sample (two per stall), and formatting the stacks
    (source lines read through ``linecache``) another 0.4 ms."""

    NAMES = ("stat", "status", "schedstat", "syscall")

    def __init__(self, tid: int) -> None:
        self.tid = tid
        self.fds: dict[str, int] = {}
        for name, path in [(n, _task_path(tid, n)) for n in self.NAMES] + [
                ("cpu", "/proc/stat")]:
            with contextlib.suppress(OSError):
                self.fds[name] = os.open(path, os.O_RDONLY | os.O_CLOEXEC)

    def read(self, name: str) -> str:
        """The file's text now ("" if it cannot be read)."""
        fd = self.fds.get(name)
        if fd is None:
            return ""
        try:
            return os.pread(fd, 4096, 0).decode("ascii", "replace")
        except OSError:
            return ""

    def close(self) -> None:
        for fd in self.fds.values():
            with contextlib.suppress(OSError):
                os.close(fd)
        self.fds.clear()


def _counter(text: str, key: str) -> int:
    """The integer after ``key`` in a ``status`` text (-1 if absent)."""
    i = text.find(key)
    if i < 0:
        return -1
    try:
        start = i + len(key)
        end = text.find("\n", start)
        return int(text[start:end if end >= 0 else None].strip())
    except ValueError:
        return -1


def sample_task(tid: int, files: TaskFiles | None = None) -> TaskSample:
    """Sample thread ``tid`` of this process (fields it cannot read stay nan / -1); with
    ``files`` (that thread's, kept open) one ``pread`` per file."""
    own = files is None or files.tid != tid
    tf = TaskFiles(tid) if own else files
    assert tf is not None
    try:
        t = time.perf_counter()
        fields: dict[str, Any] = {}
        sched = tf.read("schedstat").split()
        if len(sched) >= 2:
            fields["exec_s"], fields["wait_s"] = int(sched[0]) * 1e-9, int(sched[1]) * 1e-9
        status = tf.read("status")
        if status:
            fields["nvcsw"] = _counter(status, "\nvoluntary_ctxt_switches:")
            fields["nivcsw"] = _counter(status, "nonvoluntary_ctxt_switches:")
        stat = tf.read("stat").rsplit(")", 1)
        if len(stat) == 2 and len(stat[1].split()) > 10:
            fields["majflt"] = int(stat[1].split()[9])       # field 12 of stat(5)
        total = tf.read("cpu").split("\n", 1)[0].split()
        if len(total) > 8 and total[0] == "cpu":
            fields["steal_s"] = int(total[8]) / _USER_HZ
        return TaskSample(t, **fields)
    finally:
        if own:
            tf.close()


class GcRecorder:
    """Records each cyclic-GC pass via ``gc.callbacks`` (a few us per pass)."""

    def __init__(self) -> None:
        self.passes: deque[GcPass] = deque(maxlen=GC_EVENTS)
        self._t0 = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the passes so far (start-up is not steady state)."""
        self.passes.clear()
        self.total = [0, 0, 0]
        self.max_s = [0.0, 0.0, 0.0]
        self.sum_s = [0.0, 0.0, 0.0]

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        dur = time.perf_counter() - self._t0
        g = info.get("generation", 0)
        self.total[g] += 1
        self.max_s[g] = max(self.max_s[g], dur)
        self.sum_s[g] += dur
        self.passes.append(GcPass(self._t0, dur, g, threading.current_thread().name,
                                  info.get("collected", 0)))

    def install(self) -> None:
        if self not in gc.callbacks:
            gc.callbacks.append(self)

    def remove(self) -> None:
        with contextlib.suppress(ValueError):
            gc.callbacks.remove(self)

    def between(self, t0: float, t1: float) -> list[GcPass]:
        return [p for p in list(self.passes) if p.t_s < t1 and p.t_s + p.dur_s > t0]

    def to_json(self) -> dict[str, Any]:
        return {"passes": list(self.total), "max_ms": [x * 1e3 for x in self.max_s],
                "total_ms": [x * 1e3 for x in self.sum_s], "enabled": gc.isenabled(),
                "counts": list(gc.get_count()), "tracked_young": len(gc.get_objects(0))}


CLOCK_MONOTONIC = 1             # time.perf_counter's clock on Linux
TFD_CLOEXEC = 0o2000000
TFD_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))


class _Itimerspec(ctypes.Structure):
    _fields_ = (("it_interval", _Timespec), ("it_value", _Timespec))


class DeadlineTimer:
    """A one-shot kernel timer on ``time.perf_counter``'s clock (Linux ``timerfd``).

    ``arm(t_s)`` (any thread, a ~1 us system call that keeps the GIL) sets it to fire at
    ``t_s``, replacing the previous time; ``wait()`` blocks without the GIL until it fires."""

    def __init__(self) -> None:
        if not sys.platform.startswith("linux"):
            raise OSError("the stall watchdog needs Linux (timerfd)")
        libc = ctypes.CDLL(None, use_errno=True)
        self.fd = int(libc.timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC))
        if self.fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        settime = ctypes.PyDLL(None).timerfd_settime      # PyDLL: the caller keeps the GIL
        settime.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)
        settime.restype = ctypes.c_int
        self._settime = settime
        self._spec = _Itimerspec()
        self._ptr = ctypes.addressof(self._spec)

    def arm(self, t_s: float) -> None:
        """Fire at ``time.perf_counter()`` time ``t_s`` [s] (once)."""
        sec = int(t_s)
        value = self._spec.it_value
        value.tv_sec = sec
        value.tv_nsec = max(1, int((t_s - sec) * 1e9))      # 0/0 would disarm it
        self._settime(self.fd, TFD_TIMER_ABSTIME, self._ptr, None)

    def wait(self) -> None:
        """Block until the armed time has passed."""
        with contextlib.suppress(OSError):
            os.read(self.fd, 8)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


class Watchdog:
    """Watches a control loop that calls ``arm(deadline)`` before it sleeps toward a deadline
    and publishes ``woke`` (the last deadline it woke for) and ``done`` (the last deadline
    whose tick finished), all on ``time.perf_counter`` [s]. A tick not finished ``bound_s``
    after its deadline is a stall, whether the thread woke late or was held up in the tick."""

    def __init__(self, bound_s: float, gc_rec: GcRecorder, rt_priority: int = 0) -> None:
        self.bound_s = bound_s
        self.rt_priority = rt_priority     # SCHED_FIFO above the loop's, so it sees CPU stalls
        self.gc = gc_rec
        self.due = float("inf")
        self.woke = float("-inf")
        self.done = float("-inf")
        self.control_tid = 0
        self.stalls: list[Stall] = []
        self.count = 0
        self.active = False            # recording starts at reset() (steady state)
        self.stop = threading.Event()
        self.timer: DeadlineTimer | None = None
        self.watching = float("inf")   # the deadline of the stall being recorded
        self._ended = -1               # eventfd: the control thread says the tick is over
        self.files: TaskFiles | None = None    # the control thread's /proc files, kept open
        self.thread = threading.Thread(target=self._run, name="sitl-watchdog", daemon=True)

    def start(self) -> None:
        self.timer = DeadlineTimer()
        self._ended = os.eventfd(0, os.EFD_CLOEXEC)
        self.thread.start()

    def arm(self, deadline: float) -> None:
        """Control thread, before it sleeps toward ``deadline``: the tick is due then."""
        self.due = deadline
        assert self.timer is not None, "arm() before start()"
        self.timer.arm(deadline + self.bound_s)

    def tick_done(self, deadline: float) -> None:
        """Control thread: the tick due at ``deadline`` is over (a stall being recorded is
        told so through an eventfd: the watchdog waits for it without the GIL)."""
        self.done = deadline
        if deadline >= self.watching:         # (>=: a freeze moves the loop's deadlines on)
            with contextlib.suppress(OSError):
                os.eventfd_write(self._ended, 1)

    def close(self) -> None:
        """Stop the watchdog thread (it is blocked on the timer or the eventfd: wake it)."""
        self.stop.set()
        if self.timer is not None:
            self.timer.arm(time.perf_counter())
            with contextlib.suppress(OSError):
                os.eventfd_write(self._ended, 1)
            self.thread.join(timeout=1.0)
            self.timer.close()
            if self.files is not None and not self.thread.is_alive():
                self.files.close()
            with contextlib.suppress(OSError):
                os.close(self._ended)

    def reset(self) -> None:
        """Forget stalls so far (start-up is not steady state)."""
        self.stalls.clear()
        self.count = 0
        self.active = True

    def _run(self) -> None:
        if self.rt_priority > 0:
            set_fifo(self.rt_priority)
        perf = time.perf_counter
        timer = self.timer
        assert timer is not None
        while not self.stop.is_set():
            timer.wait()
            due = self.due
            t_check = due + self.bound_s
            now = perf()
            if self.stop.is_set() or not self.active or self.done >= due or now < t_check:
                continue          # finished meanwhile, or re-armed for a later deadline
            self.watching = due
            self._record(due, now - t_check)
            while self.done < due and not self.stop.is_set():
                with contextlib.suppress(OSError):      # (a stale count: the loop re-checks)
                    os.eventfd_read(self._ended)        # blocks without the GIL
            self.watching = float("inf")
            self._finish(due)

    def _files(self) -> TaskFiles | None:
        """The control thread's /proc files, open (reopened if the thread changed)."""
        tid = self.control_tid
        if not tid:
            return None
        if self.files is None or self.files.tid != tid:
            if self.files is not None:
                self.files.close()
            self.files = TaskFiles(tid)
        return self.files

    def _record(self, due: float, own_late: float) -> None:
        self.count += 1
        tid = self.control_tid
        files = self._files()
        state = task_state(tid, files) if tid else "?"
        call = task_syscall(tid, files) if tid else "?"
        stall = Stall(due, detected_s=time.perf_counter(), control_state=state,
                      control_syscall=call, in_tick=self.woke >= due,
                      watchdog_late_s=own_late,
                      at_detect=sample_task(tid, files) if tid else None)
        if len(self.stalls) < MAX_STALLS:
            names = {t.ident: t.name for t in threading.enumerate()}
            me = threading.get_ident()
            stall.stacks = {names.get(ident, str(ident)): stack_of(frame)
                            for ident, frame in sys._current_frames().items() if ident != me}
        if len(self.stalls) < MAX_KEPT:
            self.stalls.append(stall)

    def woke_late(self, deadline: float, lateness: float) -> None:
        """Control thread: it woke ``lateness`` [s] after ``deadline``."""
        if self.stalls and self.stalls[-1].deadline_s == deadline:
            self.stalls[-1].lateness_s = lateness

    def _finish(self, deadline: float) -> None:
        """The stalled tick is over: run-queue share since detection, overlapping GC."""
        if not self.stalls or self.stalls[-1].deadline_s != deadline:
            return
        st = self.stalls[-1]
        now = time.perf_counter()
        st.overrun_s = now - deadline
        if st.lateness_s != st.lateness_s:
            st.lateness_s = 0.0 if st.in_tick else st.overrun_s
        if self.control_tid and st.at_detect is not None:
            st.account(st.at_detect, sample_task(self.control_tid, self._files()))
        st.gc = self.gc.between(deadline, now)

    def to_json(self) -> dict[str, Any]:
        causes: dict[str, int] = {}
        for s in self.stalls:
            causes[s.cause] = causes.get(s.cause, 0) + 1
        return {"bound_ms": self.bound_s * 1e3, "count": self.count, "causes": causes,
                "gc": self.gc.to_json(), "stalls": [s.to_json() for s in self.stalls]}
