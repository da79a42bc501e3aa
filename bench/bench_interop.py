"""Issue-3 numbers for ``flightcore sitl`` seen from real MAVLink clients.

``.venv/bin/python -m bench interop`` (about 3 minutes, real time). Prints:

- time from spawning ``flightcore sitl`` to its first HEARTBEAT on the GCS port (target <= 1 s;
  includes Python start-up), and to its ready line, over a few starts;
- CPU use of the vehicle idle on the ground (process CPU time / wall time over 10 s from
  /proc/<pid>/stat) with both links streaming to listening clients, and the stream rates seen;
- the paper helix over MAVLink (pymavlink, SET_POSITION_TARGET_LOCAL_NED at 50 Hz with velocity
  and acceleration feed-forward, shifted to start at the takeoff point): 3-D RMSE against the
  commanded trajectory at the same instant, and the ratio to the offline lockstep run of the
  same trajectory with the ``default`` controller computed in this run (target <= 2x), on the
  paper-nominal plant (``--scenario paper-nominal``, no drag) and on the airframe as flown by
  plain ``flightcore sitl``;
- setpoint-to-actuation latency and loop health from the vehicle's ``--stats-json``.

Environment: ``BENCH_HELIX_S`` shortens the helix (default 50 s, the paper's).
"""

from __future__ import annotations

import math
import os
import statistics
import threading
import time
from typing import Any

HELIX_S = float(os.environ.get("BENCH_HELIX_S", "50"))
METRICS_FROM_S = 5.0
HEARTBEAT_TRIALS = 5
IDLE_S = 10.0
PREARM_CHECK = 0x10000000             # MAV_SYS_STATUS_PREARM_CHECK


def _first_heartbeat_s() -> tuple[float, float]:
    """Seconds from spawn to the first HEARTBEAT on the GCS remote port, and to the ready line.

    A thread blocks on the (already bound) client socket from before the spawn, so the time is
    the arrival time, not the time the ready line was read.
    """
    from pymavlink import mavutil

    from tests.integration.sitl_harness import SitlPorts, SitlVehicle
    ports = SitlPorts.pick()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports.gcs_remote}")
    got: list[float] = []

    def wait_hb() -> None:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None:
                got.append(time.monotonic())
                return

    t = threading.Thread(target=wait_hb, daemon=True)
    t.start()
    v = SitlVehicle(ports=ports, stats_json=False)
    try:
        v.start(timeout_s=30.0)
        t.join(10.0)
        if not got:
            raise RuntimeError(f"no HEARTBEAT within 10 s of the ready line\n{v.output()}")
        return got[0] - v.started_at, v.ready_at - v.started_at
    finally:
        v.stop()
        conn.close()


class _Drain:
    """Bound UDP sockets that read and count MAVLink messages (a listening client per link)."""

    def __init__(self, ports: tuple[int, ...]) -> None:
        from pymavlink import mavutil
        self.conns = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{p}") for p in ports]
        self.counts: list[dict[str, int]] = [{} for _ in ports]
        self._stop = threading.Event()
        self.ready = threading.Event()          # pre-arm checks healthy (controller designed)
        self._threads = [threading.Thread(target=self._run, args=(i,), daemon=True)
                         for i in range(len(ports))]

    def __enter__(self) -> _Drain:
        for t in self._threads:
            t.start()
        return self

    def _run(self, i: int) -> None:
        c, counts = self.conns[i], self.counts[i]
        while not self._stop.is_set():
            m = c.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
                if (m.get_type() == "SYS_STATUS"
                        and m.onboard_control_sensors_health & PREARM_CHECK):
                    self.ready.set()

    def reset(self) -> None:
        for c in self.counts:
            c.clear()

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        for c in self.conns:
            c.close()


def _idle_cpu() -> tuple[float, dict[str, float], dict[str, float], dict[str, Any] | None]:
    """Vehicle CPU fraction on the ground over IDLE_S, and message rates per link [Hz]."""
    from tests.integration.sitl_harness import SitlPorts, SitlVehicle
    ports = SitlPorts.pick()
    v = SitlVehicle(ports=ports)
    with _Drain((ports.gcs_remote, ports.api_remote)) as drain:
        v.start(timeout_s=30.0)
        try:
            if not drain.ready.wait(60.0):       # gain design and warm-up are not idle
                raise RuntimeError(f"vehicle not ready within 60 s\n{v.output()}")
            time.sleep(1.0)
            drain.reset()
            c0, w0 = v.cpu_seconds(), time.monotonic()
            time.sleep(IDLE_S)
            c1, w1 = v.cpu_seconds(), time.monotonic()
            counts = [dict(c) for c in drain.counts]
        finally:
            v.stop()
    wall = w1 - w0
    rates = [{k: n / wall for k, n in sorted(c.items())} for c in counts]
    return (c1 - c0) / wall, rates[0], rates[1], v.stats


def _offline_rmse(start: tuple[float, float, float], duration_s: float,
                  scenario: str | None) -> tuple[float, float]:
    """Offline lockstep run of the same shifted helix with the ``default`` controller, on the
    plant of ``scenario`` (None: the airframe as flown by plain ``flightcore sitl``), from rest
    at the start point like the MAVLink flight: (RMSE from METRICS_FROM_S, RMSE all) [m]."""
    from dataclasses import replace

    from flightcore.config import load_controller
    from flightcore.params import load_vehicle
    from sitl.runner import run
    from sitl.scenario import load_scenario, parse_scenario
    from tests.integration.pymavlink_client import helix_from
    base = (load_scenario(scenario) if scenario is not None else
            parse_scenario("airframe", {"scenario": {"duration_s": duration_s}}))
    sc = replace(base, duration_s=duration_s, trajectory_name="paper-helix",
                 metrics_from_s=METRICS_FROM_S, plant_hz=1000, initial_pos_ned_m=start)
    res = run(sc, load_controller("default"), load_vehicle(), controller_name="default",
              trajectory=helix_from(start, duration_s))
    return res.metrics.rmse_m, res.metrics.rmse_all_m


def _helix(scenario: str | None) -> tuple[Any, dict[str, Any] | None]:
    from tests.integration.pymavlink_client import PymavlinkClient, fly_helix, takeoff
    from tests.integration.sitl_harness import SitlVehicle
    v = SitlVehicle(extra_args=["--scenario", scenario] if scenario else [])
    v.start(timeout_s=30.0)
    client = PymavlinkClient(v.ports.api_remote, v.ports.sysid)
    try:
        client.wait_heartbeat(10.0)
        takeoff(client, 2.0)
        result = fly_helix(client, HELIX_S, rate_hz=50.0)
    except BaseException:
        print(v.output())
        raise
    finally:
        client.close()
        v.stop()
    return result, v.stats


def _print_stats(stats: dict[str, Any] | None, indent: str = "  ") -> None:
    if not stats:
        print(f"{indent}(no --stats-json written)")
        return
    for key, val in stats.items():
        print(f"{indent}{key}: {val}")


def _rate_line(rates: dict[str, float], names: tuple[str, ...]) -> str:
    return ", ".join(f"{n} {rates.get(n, 0.0):.1f}" for n in names)


def main() -> None:
    hb, ready = zip(*(_first_heartbeat_s() for _ in range(HEARTBEAT_TRIALS)), strict=True)
    print(f"first HEARTBEAT after spawn [s] over {HEARTBEAT_TRIALS} starts: "
          f"median {statistics.median(hb):.3f}, max {max(hb):.3f} (target <= 1.0); "
          f"ready line median {statistics.median(ready):.3f}")

    cpu, gcs_rates, api_rates, idle_stats = _idle_cpu()
    print(f"idle on the ground, both links streaming: CPU {100 * cpu:.1f} % of one core "
          f"over {IDLE_S:.0f} s")
    names = ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE",
             "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
             "GPS_RAW_INT", "ALTITUDE", "HOME_POSITION", "BATTERY_STATUS")
    print(f"  GCS link rates [Hz]: {_rate_line(gcs_rates, names)}")
    print(f"  API link rates [Hz]: {_rate_line(api_rates, names)}")
    print(f"  total msgs/s: GCS {sum(gcs_rates.values()):.0f}, API {sum(api_rates.values()):.0f}")
    print("  idle vehicle --stats-json:")
    _print_stats(idle_stats, "    ")

    for scenario, what in (("paper-nominal", "paper-nominal plant (no drag, as "
                                             "'flightcore sim paper-nominal')"),
                           (None, "airframe plant with its drag (plain 'flightcore sitl')")):
        result, stats = _helix(scenario)
        off_from, off_all = _offline_rmse(result.start_ned_m, HELIX_S, scenario)
        mav_from, mav_all = result.rmse_m(METRICS_FROM_S), result.rmse_m(0.0)
        ratio = mav_from / off_from if off_from > 0 else math.inf
        load = os.getloadavg()[0]
        print(f"paper helix {HELIX_S:.0f} s over MAVLink, {what}: pymavlink, 50 Hz P+V+A "
              f"setpoints, {result.t_s.size} LOCAL_POSITION_NED samples, {result.setpoints} "
              f"setpoints (worst send lateness {1000 * result.send_late_max_s:.1f} ms; a "
              f"stalled client or vehicle shows here and in the RMSE), load average {load:.1f}, "
              f"clock: {result.clock}")
        print(f"  3-D RMSE t>={METRICS_FROM_S:.0f} s: MAVLink {1000 * mav_from:.2f} mm, offline "
              f"default {1000 * off_from:.2f} mm -> ratio {ratio:.2f}x (target <= 2x)")
        print(f"  3-D RMSE whole run (from rest into a 5 m/s reference): MAVLink "
              f"{1000 * mav_all:.1f} mm, offline {1000 * off_all:.1f} mm; MAVLink max error "
              f"t>={METRICS_FROM_S:.0f} s {1000 * result.max_error_m(METRICS_FROM_S):.2f} mm")
        print("  vehicle --stats-json (setpoint-to-actuation latency, loop health):")
        _print_stats(stats, "    ")
