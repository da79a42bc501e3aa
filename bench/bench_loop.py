"""Loop health of `flightcore sitl` against the OS floor measured beside it, in the same run.

Runs ``flightcore sitl --realtime`` at the controller's default rates (``--attitude-hz`` /
``--position-hz`` to change) with two UDP clients (API and GCS links, both receiving every
stream), the API client flying a 2 m circle in OFFBOARD with 50 Hz
SET_POSITION_TARGET_LOCAL_NED. **Beside** the vehicle, for the same wall-clock window, a floor
process per CPU (pinned) runs a bare absolute-deadline sleep loop at the same rate, at a
real-time priority above every vehicle thread: what the machine gives a sleeping process right
now, on whichever CPU the vehicle's threads run, that the vehicle's own work cannot delay (at
the control loop's priority a floor waited for a long tick on its CPU and counted it as the
host's). The floor figures are the worst over the CPUs. Prints the vehicle's
max lateness and the floor's, p99, deadline misses, and the misses attributable to the
process. Misses are grouped into stall events (a stall and its catch-up ticks); an event is the
host's when a floor wake-up was late by >= ``FLOOR_LATE_S`` within one period of it, when
the stall watchdog (``bridge.watchdog``) found the control thread runnable without a CPU, its
vCPU taken by the hypervisor (steal), or still asleep past its deadline, or when the floor on
the CPU the late tick ran on found that CPU slow (each floor wake-up runs a fixed ~10 us unit
of work; a VM's vCPU runs slower at times, which from inside looks like a long tick);
otherwise it is the process's own, listed with the watchdog's record (cause, thread state,
system call, the kernel's account of the tick, stacks) and the tick's CPU time.

    .venv/bin/python -m bench loop                    # 20 s flight
    .venv/bin/python -m bench loop --json             # one JSON document
    .venv/bin/python -m bench.bench_loop --minutes 10 --json > loop-10min.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.realtime import RT_PRIORITY_FLOOR, next_on_grid, set_fifo

REPO = Path(__file__).resolve().parents[1]
FLOOR_LATE_S = 0.001          # floor wake-ups later than this are kept as "host was busy" marks
REF_WORK_S = 10e-6            # the floor's fixed unit of work after each wake-up (calibrated)
SLOW_FACTOR = 3.0             # a unit slower than this times its median: the CPU was slow
# The stall watchdog fires once a tick is a control period late: only for ticks that have
# already missed. It needs the GIL to record (stacks, /proc): at 1 ms it took it from ticks
# that would still have ended in time (0.8-3 ms each record then; 0.15-0.35 ms now), and
# turned them into misses.
WATCHDOG_PERIODS = 1.0
TARGET_P99_US = 1000.0
TARGET_MAX_OVER_FLOOR_US = 1000.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ref_work(n: int) -> int:
    """The floor's fixed unit of work: ``n`` turns of a pure-Python loop."""
    acc = 0
    for i in range(n):
        acc = (acc + i * i) & 0xFFFF
    return acc


def ref_turns(target_s: float = REF_WORK_S) -> int:
    """Loop turns of ``ref_work`` that take ``target_s`` here (best of a few tries)."""
    n = 1000
    best = min(_timed(n) for _ in range(20))
    return max(10, int(n * target_s / best))


def _timed(n: int) -> float:
    t = time.perf_counter()
    ref_work(n)
    return time.perf_counter() - t


def floor_loop(rate_hz: float, out: Path, realtime: bool, cpu: int | None = None) -> None:
    """The floor process: sleep to absolute deadlines until SIGINT, then write JSON.

    After each wake-up it runs a fixed unit of work (``ref_work``, ~``REF_WORK_S``) and keeps
    its duration: at the top real-time priority nothing in the guest but interrupts preempts
    it, so a unit that takes ``SLOW_FACTOR`` times its median marks a moment when this CPU ran
    slow (the hypervisor's steal, or a host that slowed the vCPU down): a ``slow_marks``
    entry."""
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    if realtime:
        realtime = not set_fifo(RT_PRIORITY_FLOOR)        # above every vehicle thread
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    period = 1.0 / rate_hz
    turns = ref_turns()
    lat: list[float] = []
    work: list[tuple[float, float]] = []
    marks: list[tuple[float, float]] = []
    perf = time.perf_counter
    t0 = off_grid(perf(), period)
    k = 0
    while not stop.is_set():
        k += 1
        dl = t0 + k * period
        d = dl - perf()
        if d > 0:
            time.sleep(d)
        woke = perf()
        late = woke - dl
        lat.append(late)
        ref_work(turns)
        work.append((woke, perf() - woke))
        if late > FLOOR_LATE_S:
            marks.append((dl, late))
        if late > 0.5:                     # frozen: re-anchor like the vehicle does
            t0, k = off_grid(perf(), period), 0
    lat.sort()
    n = len(lat)
    durs = sorted(w for _, w in work)
    median = durs[len(durs) // 2] if durs else math.nan
    out.write_text(json.dumps({
        "realtime": realtime, "wakeups": n, "cpu": cpu,
        "p50_us": lat[n // 2] * 1e6 if n else math.nan,
        "p99_us": lat[int(0.99 * n)] * 1e6 if n else math.nan,
        "max_us": lat[-1] * 1e6 if n else math.nan,
        "misses": sum(x > period for x in lat), "late_marks": marks,
        "ref_median_us": median * 1e6,
        "ref_p99_us": durs[int(0.99 * len(durs))] * 1e6 if durs else math.nan,
        "slow_marks": [(t, w) for t, w in work if w > SLOW_FACTOR * median]}))


def off_grid(t_s: float, period_s: float) -> float:
    """The first time after ``t_s`` half a period after a multiple of ``period_s``: the
    vehicle's deadlines are on that grid (``bridge.runner.next_on_grid``), so a floor at the
    same rate wakes between its ticks. At a random phase a floor on the control thread's CPU
    preempted every tick in some runs (64 % of the wake-ups of one 10-minute run, CPU 37 %
    against 25-29 %) and almost none in others."""
    return next_on_grid(t_s - 0.5 * period_s, period_s) + 0.5 * period_s


class Client:
    """A UDP MAVLink client bound before the vehicle starts; counts what it receives."""

    def __init__(self) -> None:
        from pymavlink.dialects.v20 import common as mav
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mav = mav.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.count = 0
        self.first_hb: float | None = None
        self.acks: dict[int, int] = {}
        self.stop = False
        self.thread = threading.Thread(target=self._rx, daemon=True)
        self.thread.start()

    def _rx(self) -> None:
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.peer = addr
            for m in self.mav.parse_buffer(data) or []:
                self.count += 1
                name = m.get_type()
                if name == "HEARTBEAT" and self.first_hb is None:
                    self.first_hb = time.monotonic()
                elif name == "COMMAND_ACK":
                    self.acks[m.command] = m.result

    def send(self, msg: Any) -> None:
        if self.peer is not None:
            self.sock.sendto(bytes(msg.pack(self.mav)), self.peer)

    def command(self, cmd: int, *params: float, timeout: float = 10.0) -> int | None:
        from pymavlink.dialects.v20 import common as mav
        ps = list(params) + [math.nan] * (7 - len(params))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.acks.pop(cmd, None)
            self.send(mav.MAVLink_command_long_message(1, 1, cmd, 0, *ps))
            t = time.monotonic() + 0.5
            while time.monotonic() < t and cmd not in self.acks:
                time.sleep(0.01)
            if self.acks.get(cmd) == 0:
                return 0
            time.sleep(0.2)
        return self.acks.get(cmd)


def circle_streamer(api: Client, t_launch: float, stop: threading.Event) -> None:
    """50 Hz position + velocity setpoints on a 2 m circle at 1 m/s, 2 m up (NED)."""
    from pymavlink.dialects.v20 import common as mav
    m = mav
    ignore_acc_yawrate = (m.POSITION_TARGET_TYPEMASK_AX_IGNORE
                          | m.POSITION_TARGET_TYPEMASK_AY_IGNORE
                          | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                          | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    r, w = 2.0, 0.5
    t0 = time.monotonic()
    nxt = t0
    while not stop.is_set():
        now = time.monotonic()
        t = now - t0
        ang = w * t
        sp = mav.MAVLink_set_position_target_local_ned_message(
            int((now - t_launch) * 1000), 1, 1, m.MAV_FRAME_LOCAL_NED, ignore_acc_yawrate,
            r * math.cos(ang) - r, r * math.sin(ang), -2.0,
            -r * w * math.sin(ang), r * w * math.cos(ang), 0.0, 0, 0, 0, 0.0, 0.0)
        api.send(sp)
        nxt += 0.02
        time.sleep(max(0.0, nxt - time.monotonic()))


def watchdog_ms(attitude_hz: int | None) -> float:
    """The watchdog's bound [ms]: ``WATCHDOG_PERIODS`` control periods."""
    if attitude_hz is None:
        from flightcore.config import load_controller
        attitude_hz = load_controller("default").attitude_hz
    return WATCHDOG_PERIODS * 1e3 / attitude_hz


def run_vehicle(seconds: float, fly: bool, tmp: Path, rates: tuple[int | None, int | None],
                floor_hz: float | None) -> dict[str, Any]:
    """One vehicle run; with ``floor_hz`` a floor process runs beside it the whole time."""
    from pymavlink.dialects.v20 import common as mav
    api, gcs = Client(), Client()
    stats = tmp / f"stats-{int(fly)}.json"
    cmd = [sys.executable, "-m", "tools.cli", "sitl", "--realtime",
           "--api-port", str(_free_port()), "--api-remote", f"127.0.0.1:{api.port}",
           "--gcs-port", str(_free_port()), "--gcs-remote", f"127.0.0.1:{gcs.port}",
           "--stats-json", str(stats), "--watchdog-ms", f"{watchdog_ms(rates[0]):g}"]
    for flag, val in zip(("--attitude-hz", "--position-hz"), rates, strict=True):
        if val is not None:
            cmd += [flag, str(val)]
    floors = start_floors(floor_hz, tmp, f"{int(fly)}") if floor_hz is not None else []
    t_launch = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    stop = threading.Event()
    try:
        while api.first_hb is None and time.monotonic() - t_launch < 20:
            time.sleep(0.005)
        hb_s = (api.first_hb or math.nan) - t_launch
        if fly:
            threading.Thread(target=circle_streamer, args=(api, t_launch, stop),
                             daemon=True).start()
            time.sleep(0.5)
            api.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, timeout=120.0)   # PX4 OFFBOARD
            api.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=120.0)  # when ready
        t0 = time.monotonic()
        c0 = api.count + gcs.count
        time.sleep(seconds)
        rx_rate = (api.count + gcs.count - c0) / (time.monotonic() - t0)
        stop.set()
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
        floor_data = stop_floors(floors)
        api.stop = gcs.stop = True
    data: dict[str, Any] = json.loads(stats.read_text())
    data["first_heartbeat_s"] = hb_s
    data["client_rx_msgs_per_s"] = rx_rate
    if floors:
        data["floor"] = floor_data
    return data


def start_floors(rate_hz: float, tmp: Path, tag: str) -> list[tuple[subprocess.Popen[bytes],
                                                                    Path]]:
    """One floor process pinned to each CPU the vehicle may run on."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]
    out = []
    for cpu in cpus:
        path = tmp / f"floor-{tag}-{cpu}.json"
        cmd = [sys.executable, "-m", "bench.bench_loop", "--floor-out", str(path),
               "--floor-hz", str(rate_hz)]
        if cpu is not None:
            cmd += ["--floor-cpu", str(cpu)]
        out.append((subprocess.Popen(cmd, cwd=REPO), path))
    return out


def stop_floors(floors: list[tuple[subprocess.Popen[bytes], Path]]) -> dict[str, Any]:
    """Stop the floor processes; their worst case (max of max, max of p99, all late marks)."""
    docs = []
    for proc, path in floors:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        if path.is_file():
            docs.append(json.loads(path.read_text()))
    if not docs:
        return {}
    return {"cpus": len(docs), "realtime": all(d["realtime"] for d in docs),
            "wakeups": sum(d["wakeups"] for d in docs),
            "p50_us": max(d["p50_us"] for d in docs), "p99_us": max(d["p99_us"] for d in docs),
            "max_us": max(d["max_us"] for d in docs),
            "misses": max(d["misses"] for d in docs),
            "late_marks": sorted(m for d in docs for m in d["late_marks"]),
            "ref_median_us": {d["cpu"]: d.get("ref_median_us") for d in docs},
            "ref_p99_us": {d["cpu"]: d.get("ref_p99_us") for d in docs},
            "slow_marks": {d["cpu"]: d.get("slow_marks", []) for d in docs}}


def attribute(fly: dict[str, Any]) -> dict[str, Any]:
    """Split the vehicle's deadline misses into stall events (a stall and the catch-up ticks
    right after it) and attribute each event, in this order: seen by the floor beside it (a
    floor wake-up late), host per the watchdog (runnable without a CPU, its vCPU stolen, or
    woken late from its sleep by the kernel), a slow CPU (the floor pinned to the CPU the
    late tick ended on ran its fixed unit of work ``SLOW_FACTOR`` times slower than usual
    within a period of the event), a slow CPU seen by the tick itself (the vehicle's CPU-speed
    probe, ``bridge.cpu_probe``, at the start or end of one of the event's late wake-ups
    ``SLOW_FACTOR`` times its median: the floor, asleep nearly all the time, misses the
    short slow windows of a vCPU that the busy control thread runs into), off its CPU
    unswitched (the first late wake-up spent more time off its CPU than it missed by, with no
    voluntary or involuntary context switch of the control thread: neither the GIL nor I/O
    nor a higher priority held it, so its vCPU was taken or interrupts ran), or the
    process's own (listed with the watchdog's record
    when it has one, the control thread's CPU time and switches, and where each late
    wake-up's time went)."""
    period = fly["control_period_us"] * 1e-6
    marks = sorted(fly.get("floor", {}).get("late_marks", []))
    stalls = {round(s["deadline_s"], 6): s for s in fly.get("watchdog", {}).get("stalls", [])}
    host_causes = ("cpu", "timer", "steal")
    slow = {int(k): v for k, v in fly.get("floor", {}).get("slow_marks", {}).items()
            if k is not None and k != "None"}
    probe = fly.get("cpu_probe") or {}
    probe_med = (probe.get("start_p50_us", math.nan) * 1e-6,
                 probe.get("end_p50_us", math.nan) * 1e-6)
    phases = {round(w[0], 6): p for w, p in zip(fly["miss_windows"],
                                                 fly.get("miss_phases_us") or [], strict=False)}
    events: list[StallEvent] = []
    for t0, t1, *more in sorted(fly["miss_windows"]):
        if events and t0 <= events[-1].end_s + period:
            events[-1].add(t0, t1, more)
        else:
            events.append(StallEvent.first(t0, t1, more, period))
    out: dict[str, Any] = {"events": len(events), "seen_by_floor": 0, "host_by_watchdog": 0,
                           "slow_cpu": 0, "slow_cpu_probe": 0, "off_cpu_unswitched": 0,
                           "process": 0, "process_events": 0, "process_misses": [],
                           "probe_slow_misses": [], "process_max_lateness_us": 0.0}
    for ev in events:
        t0, t1, n = ev.start_s, ev.end_s, len(ev.deadlines)
        recs = [stalls[k] for k in (round(d, 6) for d in ev.deadlines) if k in stalls]
        if any(m0 < t1 + period and m0 + ml > t0 - period for m0, ml in marks):
            out["seen_by_floor"] += n
        elif any(r["cause"] in host_causes for r in recs):
            out["host_by_watchdog"] += n
        elif any(t0 - period < ts < t1 + period for cpu in ev.cpus_on
                 for ts, _ in slow.get(cpu, [])):
            out["slow_cpu"] += n                       # the floor's unit of work ran slow there
        elif _probe_slow(ev.probes, probe_med):
            out["slow_cpu_probe"] += n                 # the tick's own probe ran slow
            if len(out["probe_slow_misses"]) < 20:     # the evidence, listed
                out["probe_slow_misses"].append(ev.evidence(phases))
        elif ev.unswitched_s >= ev.first_over_s:
            # the first late wake-up spent longer than its miss off its CPU without blocking
            # (no voluntary switch: not the GIL, not I/O) or being preempted (no involuntary
            # one): the vCPU was taken or interrupts ran; without that time it was in time
            out["off_cpu_unswitched"] += n
        else:
            out["process"] += n
            out["process_events"] += 1
            out["process_max_lateness_us"] = max(out["process_max_lateness_us"],
                                                 ev.latest_s * 1e6)
            if len(out["process_misses"]) < 20:
                r = recs[0] if recs else {}
                out["process_misses"].append({
                    **ev.evidence(phases),
                    "first_off_cpu_unswitched_us": round(ev.unswitched_s * 1e6),
                    "switches_blocked_preempted": ev.switches[:8],
                    "cause": r.get("cause"), "state": r.get("control_state"),
                    "syscall": r.get("control_syscall"), "in_tick": r.get("in_tick"),
                    **{k: r.get(k) for k in ("exec_frac", "cpu_wait_frac", "stolen_frac",
                                             "blocked", "preempted", "major_faults",
                                             "host_steal_s")},
                    "control_stack": (r.get("stacks", {}).get("sitl-control") or [""])[-1:],
                    "io_stack": (r.get("stacks", {}).get("sitl-io") or [""])[-1:]})
    return out


@dataclass
class StallEvent:
    """A stall and the catch-up misses right after it, from the runner's ``miss_windows``
    (``(deadline, end, cpu, on, work, blocked, preempted, probe start, probe end, faults,
    waits before)`` [s]; older records carry fewer fields)."""

    start_s: float
    end_s: float
    first_over_s: float             # how far the first late wake-up ran past its period
    unswitched_s: float             # its time off its CPU without a context switch
    deadlines: list[float] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)            # CPU time of each wake-up
    cpus_on: set[int] = field(default_factory=set)              # the CPUs they ended on
    probes: list[tuple[float, float]] = field(default_factory=list)
    faults: list[int] = field(default_factory=list)
    switches: list[tuple[int, int]] = field(default_factory=list)   # blocked, preempted
    waits_before: list[int] = field(default_factory=list)   # voluntary switches since the last
    latest_s: float = 0.0           # the latest wake-up's lateness

    @classmethod
    def first(cls, t0: float, t1: float, more: list[Any], period: float) -> StallEvent:
        ev = cls(t0, t1, t1 - (t0 + period), _unswitched_off_cpu(more))
        ev.add(t0, t1, more)
        return ev

    def add(self, t0: float, t1: float, more: list[Any]) -> None:
        """One more miss window of this event."""
        self.end_s = max(self.end_s, t1)
        self.deadlines.append(t0)
        self.cpu_s.append(more[0] if more else math.nan)
        self.cpus_on.add(more[1] if len(more) > 1 else -1)
        self.probes.append((more[5], more[6]) if len(more) > 6 else (math.nan, math.nan))
        self.faults.append(more[7] if len(more) > 7 else -1)
        self.switches.append((more[3], more[4]) if len(more) > 4 else (-1, -1))
        self.waits_before.append(more[8] if len(more) > 8 else -1)
        late = (t1 - t0) - more[2] if len(more) > 2 else t1 - t0   # the wake-up's lateness
        self.latest_s = max(self.latest_s, late)

    def evidence(self, phases: dict[float, Any]) -> dict[str, Any]:
        """What the event's late wake-ups record (the first 8)."""
        return {"deadline_s": self.start_s, "misses": len(self.deadlines),
                "late_to_end_us": round((self.end_s - self.start_s) * 1e6),
                "tick_cpu_us": [round(c * 1e6) if c == c else None for c in self.cpu_s[:8]],
                "probe_us": [[round(x * 1e6, 1) if x == x else None for x in p]
                             for p in self.probes[:8]],
                "page_faults": self.faults[:8],
                "waits_before": self.waits_before[:8],
                "phases_us": [phases.get(round(d, 6)) for d in self.deadlines[:8]]}


def _probe_slow(probes: list[tuple[float, float]], median_s: tuple[float, float]) -> bool:
    """Whether the probe at the start or end of any of these wake-ups took ``SLOW_FACTOR``
    times its median (False without a probe: NaN compares false)."""
    return any(a > SLOW_FACTOR * median_s[0] or b > SLOW_FACTOR * median_s[1]
               for a, b in probes)


def _unswitched_off_cpu(more: list[Any]) -> float:
    """A miss window's time off its CPU [s] if the control thread neither blocked nor was
    preempted in that wake-up (``(cpu, on, work, blocked, preempted)``), else 0."""
    if len(more) < 5:
        return 0.0
    cpu, _, work, blocked, preempted = more[:5]
    if blocked != 0 or preempted != 0 or math.isnan(cpu):
        return 0.0
    return max(0.0, work - cpu)


def summary(fly: dict[str, Any], idle: dict[str, Any], seconds: float) -> dict[str, Any]:
    floor = fly["floor"]
    att = attribute(fly)
    wd = fly.get("watchdog", {})
    out = {
        "load_avg_1_5_15": list(os.getloadavg()),
        "cpus": os.cpu_count(), "flight_s": seconds, "realtime": fly["realtime"],
        "rate_hz": fly["rate_hz"], "target_hz": fly["target_hz"], "ticks": fly["ticks"],
        "max_lateness_us": fly["jitter_max_us"], "floor_max_us": floor["max_us"],
        # the latest wake-up outside the events attributed to the host: the wake-ups that
        # ended in time, and those of the process's own events
        "max_lateness_outside_host_events_us": max(
            fly.get("jitter_max_unmissed_us", math.nan), att["process_max_lateness_us"]),
        "p99_us": fly["jitter_p99_us"], "floor_p99_us": floor["p99_us"],
        "p50_us": fly["jitter_p50_us"], "floor_p50_us": floor["p50_us"],
        "deadline_misses": fly["deadline_misses"], "floor_misses": floor["misses"],
        "floor_ref_work_median_us": floor.get("ref_median_us"),
        "floor_ref_work_p99_us": floor.get("ref_p99_us"),
        "misses_attributable_to_process": att["process"],
        "miss_attribution": {k: v for k, v in att.items()
                             if k not in ("process_misses", "probe_slow_misses")},
        "stall_events": att["events"],
        "process_misses": att["process_misses"],
        "probe_slow_misses": att["probe_slow_misses"],
        "work_p99_us": fly["work_p99_us"], "work_max_us": fly["work_max_us"],
        "work_cpu_p99_us": fly.get("work_cpu_p99_us"),
        "work_cpu_max_us": fly.get("work_cpu_max_us"),
        "setpoint_to_rotor_p99_us": fly["rotor_latency_p99_us"],
        "cpu_percent": fly["cpu_percent"], "idle_cpu_percent": idle["cpu_percent"],
        "first_heartbeat_s": fly["first_heartbeat_s"], "boot_s": fly["boot_s"],
        "client_rx_msgs_per_s": fly["client_rx_msgs_per_s"],
        "gc": fly.get("gc"), "cpu_probe": fly.get("cpu_probe"),
        "wakeups": fly.get("wakeups"),
        **{k: fly.get(k) for k in ("blocked_wakeups", "preempted_wakeups", "faulted_wakeups",
                                   "rewaited_wakeups")},
        "watchdog_stalls": wd.get("count", 0),
        "watchdog_causes": wd.get("causes", {}),
        "handler_errors": fly["handler_errors"], "links": fly["links"],
    }
    out["pass"] = {
        "max_within_floor_plus_1ms":
            out["max_lateness_us"] <= out["floor_max_us"] + TARGET_MAX_OVER_FLOOR_US,
        "max_outside_host_events_within_floor_plus_1ms":
            out["max_lateness_outside_host_events_us"]
            <= out["floor_max_us"] + TARGET_MAX_OVER_FLOOR_US,
        "p99_le_1ms": out["p99_us"] <= TARGET_P99_US,
        "no_process_misses": att["process"] == 0}
    out["stalls"] = wd.get("stalls", [])[:10]
    return out


def cli(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench loop", description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=None, help="flight length [min]")
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    ap.add_argument("--attitude-hz", type=int, default=None)
    ap.add_argument("--position-hz", type=int, default=None)
    ap.add_argument("--floor-out", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--floor-hz", type=float, default=500.0, help=argparse.SUPPRESS)
    ap.add_argument("--floor-cpu", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.floor_out is not None:
        floor_loop(args.floor_hz, args.floor_out, realtime=True, cpu=args.floor_cpu)
        return
    minutes = args.minutes
    if minutes is None:
        minutes = float(os.environ.get("FLIGHTCORE_BENCH_LOOP_MINUTES", "0") or 0)
    seconds = minutes * 60.0 if minutes > 0 else 20.0
    from flightcore.config import load_controller
    cfg = load_controller("default")
    rate = args.attitude_hz or cfg.attitude_hz
    rates = (args.attitude_hz, args.position_hz)
    with tempfile.TemporaryDirectory() as tmp:
        idle = run_vehicle(5.0, False, Path(tmp), rates, None)
        fly = run_vehicle(seconds, True, Path(tmp), rates, float(rate))
    out = summary(fly, idle, seconds)
    if args.json:
        print(json.dumps(out, indent=1, default=str))
        return
    f = fly["floor"]
    print(f"load {out['load_avg_1_5_15']} on {out['cpus']} CPUs; flying a circle in OFFBOARD "
          f"{seconds:.0f} s at {out['rate_hz']:.1f} Hz (target {out['target_hz']:.0f}), "
          f"realtime={out['realtime']}, clients receive {out['client_rx_msgs_per_s']:.0f} msg/s")
    print(f"  lateness p50 {out['p50_us']:.0f} us, p99 {out['p99_us']:.0f} us, max "
          f"{out['max_lateness_us']:.0f} us | floor beside: p50 {f['p50_us']:.0f}, p99 "
          f"{f['p99_us']:.0f}, max {f['max_us']:.0f} us; max - floor max = "
          f"{out['max_lateness_us'] - f['max_us']:.0f} us; outside the host's events max "
          f"{out['max_lateness_outside_host_events_us']:.0f} us")
    print(f"  deadline misses {out['deadline_misses']} of {out['ticks']} ticks (floor "
          f"{f['misses']}); attribution {out['miss_attribution']}; watchdog stalls > "
          f"{watchdog_ms(args.attitude_hz):g} ms: {out['watchdog_stalls']} "
          f"{out['watchdog_causes']}")
    if out["cpu_probe"]:
        pr = out["cpu_probe"]
        print(f"  CPU-speed probe: p50 {pr['start_p50_us']:.1f} us at the start of a wake-up, "
              f"{pr['end_p50_us']:.1f} us at its end; {pr['slow_wakeups']} of "
              f"{pr['wakeups']} wake-ups had one {pr['slow_factor']:g}x slow")
    print(f"  of {out['wakeups']} wake-ups the loop thread blocked (the GIL) in "
          f"{out['blocked_wakeups']}, was preempted in {out['preempted_wakeups']}, took a "
          f"page fault in {out['faulted_wakeups']}, waited again after its sleep (the GIL "
          f"as it woke) before {out['rewaited_wakeups']}")
    print(f"  tick work p99 {out['work_p99_us']:.0f} us, max {out['work_max_us']:.0f} us; "
          f"setpoint-to-rotor p99 {out['setpoint_to_rotor_p99_us']:.0f} us; GC {out['gc']}")
    print(f"  CPU {out['cpu_percent']:.1f} % flying, {out['idle_cpu_percent']:.1f} % idle; "
          f"first heartbeat {out['first_heartbeat_s']:.3f} s, ready {out['boot_s']:.2f} s")
    print(f"  targets (max <= floor max + 1 ms, p99 <= 1 ms, no process misses): {out['pass']}")


def main(argv: list[str] | None = None) -> None:
    """``python -m bench NAME [options]`` (see ``cli``)."""
    cli(argv or [])


if __name__ == "__main__":
    cli(sys.argv[1:])
