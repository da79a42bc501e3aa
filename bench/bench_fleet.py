"""How many real-time vehicles one machine carries: ``flightcore sitl --count N --mqtt``.

For each N of a staircase: start N vehicles (default rates: 500 Hz loop, PX4 stream sets, MQTT
on at 10 Hz per topic into a local mosquitto), wait until all are up, restart their loop-health
record (SIGUSR1: boot is not steady state), hold ``--hold`` s while a bare 500 Hz sleep loop
runs beside them on every CPU (the OS timer floor, same run; the worst CPU's) and an MQTT
subscriber stamps every ATTITUDE, then stop them and read each vehicle's loop health. N holds
when every vehicle keeps the loop bound of the reliability work: jitter p99 <= 1 ms, max
lateness <= the floor loop's max + 1 ms, no deadline miss. On a loaded machine, where the floor
loop itself is late, a second verdict compares with the floor (p99 <= floor p99 + 1 ms, max <=
floor max + 1 ms, deadline misses per wake-up <= the floor loop's overruns per period + 0.1 %).
Reported per N: worst p99/max, misses, CPU per vehicle (% of one
core, steady state, MQTT thread included) and the end-to-end telemetry latency from the moment
the vehicle sends a state (the tap stamps it) to the MQTT subscriber, p50/p99.

    .venv/bin/python -m bench fleet                  # staircase 1, 5, 10, 15, 20, 25, 30
    .venv/bin/python -m bench fleet --json --counts 1,5,10 --hold 20
    .venv/bin/python -m bench fleet --armed          # every vehicle armed on the ground
                                                     # (full-rate physics, as when flying)
    .venv/bin/python -m bench fleet --realtime       # SCHED_FIFO loops (as bench loop runs
                                                     # the vehicle) and a SCHED_FIFO floor
    .venv/bin/python -m bench fleet --processes 20   # one process per vehicle (the old layout)

The vehicles run as ``flightcore sitl --count N`` does: P processes (one per CPU unless
``--processes``), each stepping its vehicles in one control loop (``bridge.fleet_host``); a
vehicle's jitter is measured when its own tick starts.

Baselines in the same run: one vehicle without MQTT first (CPU per vehicle is also printed as
a ratio to it) and the floor loop beside every step (jitter ratio). Vehicles are idle
(disarmed on the ground) unless ``--armed``. Load matters: the load average is printed with
every step.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from bench.bench_loop import off_grid
from bridge.realtime import RT_PRIORITY_FLOOR, set_fifo

REPO = Path(__file__).resolve().parents[1]
FLOOR_HZ = 500
DEFAULT_COUNTS = (1, 5, 10, 15, 20, 25, 30)
P99_BOUND_US = 1000.0
MAX_MARGIN_US = 1000.0


def floor_loop(seconds: float, hz: int = FLOOR_HZ, realtime: bool = False,
               cpu: int | None = None) -> dict[str, float]:
    """Wake-up lateness of a bare absolute-deadline sleep loop (the OS floor) [us]; with
    ``realtime`` at a SCHED_FIFO priority above every vehicle thread (as ``bench loop`` runs
    its floor: the vehicles cannot delay it), on CPU ``cpu`` only when given."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    if realtime:
        set_fifo(RT_PRIORITY_FLOOR)
    period = 1.0 / hz
    lat = []
    t0 = off_grid(time.perf_counter(), period)   # between the hosts' ticks, as bench loop's
    for k in range(1, int(seconds * hz) + 1):
        dl = t0 + k * period
        d = dl - time.perf_counter()
        if d > 0:
            time.sleep(d)
        lat.append(time.perf_counter() - dl)
    lat.sort()
    return {"p50_us": _pct(lat, 0.5) * 1e6, "p99_us": _pct(lat, 0.99) * 1e6,
            "max_us": lat[-1] * 1e6,
            "overrun_fraction": sum(x > period for x in lat) / max(1, len(lat))}


def _pct(vals: list[float], q: float) -> float:
    if not vals:
        return math.nan
    return vals[min(len(vals) - 1, max(0, math.ceil(q * len(vals)) - 1))]


class LatencyTap:
    """Subscribes to ``<prefix>/+/ATTITUDE``; latency = arrival - the payload's ``t``."""

    def __init__(self, port: int, prefix: str) -> None:
        import paho.mqtt.client as mqtt
        self.lat: list[float] = []
        self.armed: dict[str, bool] = {}
        self.homes: set[str] = set()       # vehicles whose controller is up (HOME_POSITION)
        self.recording = False
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2,
                                  client_id=f"bench-fleet-{os.getpid()}")
        self.client.on_connect = lambda c, *a: c.subscribe(
            [(f"{prefix}/+/ATTITUDE", 0), (f"{prefix}/+/status", 0),
             (f"{prefix}/+/HOME_POSITION", 0)])
        self.client.on_message = self._on_message
        self.client.connect("127.0.0.1", port, keepalive=30)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        now = time.time()
        if msg.topic.endswith("/HOME_POSITION"):
            self.homes.add(msg.topic)
            return
        if msg.topic.endswith("/status"):
            with contextlib.suppress(ValueError, AttributeError):
                self.armed[msg.topic] = bool(json.loads(msg.payload).get("armed"))
            return
        if self.recording and not msg.retain:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                self.lat.append(now - float(json.loads(msg.payload)["t"]))

    def stop(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def arm_all(gcs_base: int, count: int, sysid0: int) -> None:
    """Arm every vehicle over its GCS link (auto-disarm on the ground switched off first)."""
    from pymavlink.dialects.v20 import common as mav
    packer = mav.MAVLink(None, srcSystem=250, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for k in range(count):
            for msg in (mav.MAVLink_param_set_message(sysid0 + k, 1, b"COM_DISARM_PRFLT",
                                                      -1.0, mav.MAV_PARAM_TYPE_REAL32),
                        mav.MAVLink_command_long_message(sysid0 + k, 1,
                                                         mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                         1, 0, 0, 0, 0, 0, 0)):
                for _ in range(3):           # UDP: say it more than once
                    s.sendto(msg.pack(packer), ("127.0.0.1", gcs_base + k))
                    time.sleep(0.01)


def wait_home_udp(port: int, timeout_s: float) -> bool:
    """Listen where a vehicle's GCS link sends until its HOME_POSITION (controller up)."""
    from pymavlink.dialects.v20 import common as mav
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    end = time.monotonic() + timeout_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(0.5)
        while time.monotonic() < end:
            with contextlib.suppress(TimeoutError):
                data = s.recv(65535)
                if any(m.get_type() == "HOME_POSITION" for m in parser.parse_buffer(data) or []):
                    return True
    return False


def floor_beside(hold_s: float, realtime: bool) -> list[dict[str, float]]:
    """The floor loop on every CPU at once (pinned, one process each), for ``hold_s``: the
    vehicle hosts run on every CPU, so the OS floor they are held to is every CPU's (one
    unpinned floor loop samples one CPU at a time and misses what the other CPU's timer or
    host did meanwhile), as ``bench loop`` runs its floor per CPU."""
    cpus = sorted(os.sched_getaffinity(0))
    procs = [subprocess.Popen([sys.executable, "-m", "bench.bench_fleet", "--floor", str(hold_s),
                               "--floor-cpu", str(cpu), *(["--realtime"] if realtime else [])],
                              stdout=subprocess.PIPE, text=True, cwd=REPO) for cpu in cpus]
    return [json.loads(p.communicate(timeout=hold_s * 3 + 60)[0]) for p in procs]


SCHED_FIFO, SCHED_RR = 1, 2
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _descendants(root: int) -> list[int]:
    """``root`` and every process below it (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo += children.get(pid, [])
    return out


def rt_cpu_s(pids: list[int]) -> dict[int, float]:
    """CPU time [s] of every real-time (SCHED_FIFO/RR) thread of ``pids``, by thread id."""
    out: dict[int, float] = {}
    for pid in pids:
        with contextlib.suppress(OSError):
            for tid in os.listdir(f"/proc/{pid}/task"):
                with contextlib.suppress(OSError, IndexError, ValueError):
                    with open(f"/proc/{pid}/task/{tid}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                    if int(fields[38]) in (SCHED_FIFO, SCHED_RR):     # stat(5) field 41
                        out[int(tid)] = (int(fields[11]) + int(fields[12])) / CLK_TCK
    return out


def rt_budget() -> float:
    """The kernel's real-time budget: the share of each CPU's time real-time threads may use
    (``sched_rt_runtime_us / sched_rt_period_us``; 1.0 when unlimited or unknown)."""
    try:
        runtime = int(Path("/proc/sys/kernel/sched_rt_runtime_us").read_text())
        period = int(Path("/proc/sys/kernel/sched_rt_period_us").read_text())
    except (OSError, ValueError):
        return 1.0
    return 1.0 if runtime < 0 or period <= 0 else runtime / period


def run_step(count: int, hold_s: float, broker_port: int, armed: bool,
             mqtt: bool = True, extra_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """One N: start, settle, reset health, hold, stop; the step's numbers."""
    sys.path.insert(0, str(REPO))
    from tests.integration.fleet_harness import FleetProc

    prefix = "bench"
    tap = LatencyTap(broker_port, prefix)
    t_boot = time.monotonic()
    extra = ("--mqtt", f"mqtt://127.0.0.1:{broker_port}/{prefix}") if mqtt else ()
    extra += extra_args
    fleet = FleetProc(count, extra, ready_timeout_s=60.0 + 10.0 * count)
    try:
        fleet.start()
        # the links are up at "ready"; the controller design follows (HOME_POSITION is sent
        # once it is attached, and the vehicle's loop health starts there)
        deadline = time.monotonic() + 60.0 + 10.0 * count
        if not mqtt:
            wait_home_udp(fleet.gcs_remote, deadline - time.monotonic())
        while mqtt and len(tap.homes) < count and time.monotonic() < deadline:
            time.sleep(0.2)
        boot_s = time.monotonic() - t_boot
        if armed:
            arm_all(fleet.gcs, count, fleet.sysid)
        time.sleep(3.0)
        assert fleet.proc is not None
        fleet.proc.send_signal(signal.SIGUSR1)       # steady state from here
        time.sleep(0.2)
        tap.recording = True
        pids = _descendants(fleet.proc.pid)
        rt0, t_rt0 = rt_cpu_s(pids), time.monotonic()
        floors = floor_beside(hold_s, "--realtime" in extra)
        rt1, t_rt1 = rt_cpu_s(pids), time.monotonic()
        tap.recording = False
        armed_now = sum(tap.armed.values())
        load = os.getloadavg()
        stats = fleet.stop()
    finally:
        fleet.stop()
        tap.stop()
    base = {key: max(f[key] for f in floors) for key in floors[0]}
    vehicles = [v["stats"] for v in stats.get("vehicles", []) if v.get("stats")]
    lat = sorted(tap.lat)
    worst_p99 = max((v["jitter_p99_us"] for v in vehicles), default=math.nan)
    worst_max = max((v["jitter_max_us"] for v in vehicles), default=math.nan)
    misses = sum(v["deadline_misses"] for v in vehicles)
    complete = len(vehicles) == count
    holds = (complete and worst_p99 <= P99_BOUND_US
             and worst_max <= base["max_us"] + MAX_MARGIN_US and misses == 0)
    # on a loaded machine the floor loop itself misses: the same margins over the floor
    wakeups = sum(v["wakeups"] for v in vehicles)
    near_floor = (complete and worst_p99 <= max(P99_BOUND_US, base["p99_us"] + MAX_MARGIN_US)
                  and worst_max <= base["max_us"] + MAX_MARGIN_US
                  and misses <= (base["overrun_fraction"] + 0.001) * wakeups)
    mq = [v.get("mqtt") or {} for v in vehicles]
    causes: dict[str, int] = {}              # --watchdog-ms: late ticks by cause, every host
    for v in vehicles:
        for cause, n in (v.get("watchdog") or {}).get("causes", {}).items():
            causes[cause] = causes.get(cause, 0) + n
    return {
        "count": count, "mqtt": mqtt, "holds": holds, "holds_vs_floor": near_floor, "armed": armed,
        "boot_s": round(boot_s, 1),
        "vehicles_reporting": len(vehicles),
        "armed_at_end": armed_now,
        "jitter_p99_us_worst": round(worst_p99), "jitter_max_us_worst": round(worst_max),
        "floor_max_us": round(base["max_us"]), "floor_p99_us": round(base["p99_us"]),
        "floor_max_us_by_cpu": [round(f["max_us"]) for f in floors],
        "deadline_misses": misses,
        "ticks": sum(v["ticks"] for v in vehicles),
        "miss_fraction_of_wakeups": round(misses / max(1, wakeups), 5),
        "floor_overrun_fraction": round(base["overrun_fraction"], 5),
        "loop_hz_min": round(min((v["rate_hz"] for v in vehicles), default=math.nan), 1),
        "cpu_per_vehicle_pct": round(sum(v["cpu_percent"] for v in vehicles)
                                     / max(1, len(vehicles)), 2),
        "cpu_total_pct": round(sum(v["cpu_percent"] for v in vehicles), 1),
        "mqtt_published": sum(m.get("published", 0) for m in mq),
        "mqtt_queue_dropped": sum(m.get("queue_dropped", 0) for m in mq),
        "latency_n": len(lat),
        "latency_p50_ms": round(_pct(lat, 0.5) * 1e3, 2) if lat else None,
        "latency_p99_ms": round(_pct(lat, 0.99) * 1e3, 2) if lat else None,
        "loadavg_1m": round(load[0], 2), "hold_s": hold_s,
        "late_tick_causes": causes,
        # the fleet's real-time threads' share of all CPUs over the hold, against the
        # kernel's budget per CPU (past it the kernel throttles every real-time thread)
        "rt_cpu_share": round(sum(v - rt0.get(t, 0.0) for t, v in rt1.items())
                              / ((t_rt1 - t_rt0) * len(os.sched_getaffinity(0))), 3),
        "rt_budget": rt_budget(),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench fleet",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ap.add_argument("--counts", default=",".join(map(str, DEFAULT_COUNTS)),
                    help="the staircase of N (default %(default)s)")
    ap.add_argument("--hold", type=float, default=20.0, help="steady-state seconds per N")
    ap.add_argument("--armed", action="store_true", help="arm every vehicle on the ground")
    ap.add_argument("--keep-going", action="store_true",
                    help="climb the whole staircase even after an N that does not hold")
    ap.add_argument("--realtime", action="store_true",
                    help="vehicles with --realtime (SCHED_FIFO loops) and the floor loop real "
                         "time above them, as bench loop measures the reliability bound")
    ap.add_argument("--processes", type=int, default=None,
                    help="vehicle processes (sitl --processes; default one per CPU)")
    ap.add_argument("--watchdog-ms", type=float, default=None, metavar="MS",
                    help="the hosts' stall watchdog at this bound: late ticks by cause (gil, "
                         "cpu, timer, gc, work) in each step's late_tick_causes")
    ap.add_argument("--floor", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--floor-cpu", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args([] if argv is None else argv)
    if args.floor is not None:
        print(json.dumps(floor_loop(args.floor, realtime=args.realtime, cpu=args.floor_cpu)))
        return
    sys.path.insert(0, str(REPO))
    from tests.integration.test_mqtt_support import Mosquitto, mosquitto_path
    if mosquitto_path() is None:
        print("bench fleet: needs mosquitto (apt-get install mosquitto)")
        return
    counts = [int(c) for c in args.counts.split(",") if c.strip()]
    steps: list[dict[str, Any]] = []
    out = sys.stderr if args.json else sys.stdout
    ncpu = os.cpu_count() or 1
    load0 = os.getloadavg()[0]
    print(f"bench fleet: {ncpu} CPUs, load average {load0:.2f} at start; "
          f"{'armed' if args.armed else 'idle (disarmed)'} vehicles, MQTT on, "
          f"{'SCHED_FIFO loops, ' if args.realtime else ''}hold "
          f"{args.hold:g} s per N", file=out, flush=True)
    extra: tuple[str, ...] = ("--realtime",) if args.realtime else ()
    if args.processes is not None:
        extra += ("--processes", str(args.processes))
    if args.watchdog_ms is not None:
        extra += ("--watchdog-ms", str(args.watchdog_ms))
    with Mosquitto() as mq:
        alone = run_step(1, args.hold, mq.port, args.armed, mqtt=False, extra_args=extra)
        print(f"  baseline: 1 vehicle without MQTT: CPU {alone['cpu_per_vehicle_pct']} %, "
              f"jitter p99 {alone['jitter_p99_us_worst']} us (floor p99 "
              f"{alone['floor_p99_us']} us), misses {alone['deadline_misses']}, load "
              f"{alone['loadavg_1m']}", file=out, flush=True)
        for n in counts:
            step = run_step(n, args.hold, mq.port, args.armed, extra_args=extra)
            step["cpu_vs_alone"] = round(step["cpu_per_vehicle_pct"]
                                         / max(alone["cpu_per_vehicle_pct"], 1e-9), 2)
            step["jitter_p99_vs_floor"] = round(step["jitter_p99_us_worst"]
                                                / max(step["floor_p99_us"], 1), 2)
            steps.append(step)
            print(_line(step), file=out, flush=True)
            if not (step["holds"] or step["holds_vs_floor"]) and not args.keep_going:
                break
            if step["cpu_total_pct"] > 90.0 * ncpu:
                print("bench fleet: the vehicles use the whole machine, stopping", file=out)
                break
    held = [s["count"] for s in steps if s["holds"]]
    near = [s["count"] for s in steps if s["holds_vs_floor"]]
    summary = {"largest_n_holding": max(held) if held else 0,
               "realtime": args.realtime, "processes": args.processes or ncpu,
               "largest_n_holding_vs_floor": max(near) if near else 0, "cpus": ncpu,
               "loadavg_1m_start": round(load0, 2), "baseline_without_mqtt": alone,
               "p99_bound_us": P99_BOUND_US, "max_margin_us": MAX_MARGIN_US, "steps": steps}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"largest N holding the loop bound: {summary['largest_n_holding']} (holding it "
              f"relative to the floor loop beside them: "
              f"{summary['largest_n_holding_vs_floor']})")


def _line(s: dict[str, Any]) -> str:
    verdict = "HOLDS" if s["holds"] else "near floor" if s["holds_vs_floor"] else "fails"
    return (f"  N={s['count']:>3} {verdict}: jitter p99 worst "
            f"{s['jitter_p99_us_worst']} us ({s['jitter_p99_vs_floor']}x floor p99), max worst "
            f"{s['jitter_max_us_worst']} us (floor "
            f"max {s['floor_max_us']} us), misses {s['deadline_misses']} of {s['ticks']} "
            f"ticks, CPU {s['cpu_per_vehicle_pct']} %/vehicle ({s['cpu_vs_alone']}x one "
            f"vehicle without MQTT; {s['cpu_total_pct']} % total), "
            f"MQTT latency p50 {s['latency_p50_ms']} ms p99 {s['latency_p99_ms']} ms "
            f"(n={s['latency_n']}), boot {s['boot_s']} s, load {s['loadavg_1m']}"
            + (f", real-time CPU share {s['rt_cpu_share']:.0%} (budget {s['rt_budget']:.0%})"
               if s["rt_cpu_share"] > 0 else "")
            + (f", late ticks by cause {s['late_tick_causes']}" if s["late_tick_causes"] else ""))


if __name__ == "__main__":
    main(sys.argv[1:])
