"""Loop health of `flightcore sitl`: jitter at 250 Hz while streaming to two clients.

Runs ``flightcore sitl --attitude-hz 250 --position-hz 50`` with two UDP clients (API and GCS
links, both receiving every stream), the API client flying offboard with 50 Hz
SET_POSITION_TARGET_LOCAL_NED, and reports the vehicle's own loop statistics: rate, wake-up
jitter p50/p99/max, deadline misses, setpoint-to-actuation latency, CPU; plus the idle CPU on
the ground and the time to the first heartbeat. Baseline (same run): a bare sleep loop at
250 Hz in this process, i.e. the OS timer floor.

    .venv/bin/python -m bench loop                    # short run (20 s)
    .venv/bin/python -m bench.bench_loop --minutes 10
    FLIGHTCORE_BENCH_LOOP_MINUTES=10 .venv/bin/python -m bench loop
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 250


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def baseline(seconds: float) -> dict[str, float]:
    """Wake-up lateness of a bare absolute-deadline sleep loop at RATE_HZ (SCHED_FIFO if
    allowed, like the vehicle)."""
    rt = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        rt = True
    except (AttributeError, OSError):
        pass
    period = 1.0 / RATE_HZ
    lat = []
    t0 = time.perf_counter()
    n = int(seconds * RATE_HZ)
    for k in range(1, n + 1):
        dl = t0 + k * period
        d = dl - time.perf_counter()
        if d > 0:
            time.sleep(d)
        lat.append(time.perf_counter() - dl)
    if rt:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    lat.sort()
    return {"p50_us": lat[len(lat) // 2] * 1e6, "p99_us": lat[int(0.99 * len(lat))] * 1e6,
            "max_us": lat[-1] * 1e6, "misses": sum(x > period for x in lat)}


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

    def send(self, msg: object) -> None:
        if self.peer is not None:
            self.sock.sendto(bytes(msg.pack(self.mav)), self.peer)  # type: ignore[attr-defined]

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


def run_vehicle(seconds: float, fly: bool, tmp: Path) -> dict[str, object]:
    from pymavlink.dialects.v20 import common as mav
    api, gcs = Client(), Client()
    stats = tmp / f"stats-{int(fly)}.json"
    cmd = [sys.executable, "-m", "tools.cli", "sitl", "--realtime", "--attitude-hz", str(RATE_HZ),
           "--position-hz", "50", "--api-port", str(_free_port()), "--api-remote",
           f"127.0.0.1:{api.port}", "--gcs-port", str(_free_port()), "--gcs-remote",
           f"127.0.0.1:{gcs.port}", "--stats-json", str(stats)]
    t_launch = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        while api.first_hb is None and time.monotonic() - t_launch < 10:
            time.sleep(0.005)
        hb_s = (api.first_hb or math.nan) - t_launch
        if fly:
            sp = mav.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0x09F8, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
            stop = threading.Event()

            def stream() -> None:
                nxt = time.monotonic()
                while not stop.is_set():
                    sp.time_boot_ms = int((time.monotonic() - t_launch) * 1000)
                    api.send(sp)
                    nxt += 0.02
                    time.sleep(max(0.0, nxt - time.monotonic()))
            th = threading.Thread(target=stream, daemon=True)
            th.start()
            time.sleep(0.5)
            api.command(176, 1, 6, 0)
            api.command(400, 1)
        t0 = time.monotonic()
        c0 = api.count + gcs.count
        time.sleep(seconds)
        rx_rate = (api.count + gcs.count - c0) / (time.monotonic() - t0)
        if fly:
            stop.set()
        proc.send_signal(2)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        api.stop = gcs.stop = True
    data = json.loads(stats.read_text())
    data["first_heartbeat_s"] = hb_s
    data["client_rx_msgs_per_s"] = rx_rate
    return data


def main(minutes: float | None = None) -> None:
    if minutes is None:
        minutes = float(os.environ.get("FLIGHTCORE_BENCH_LOOP_MINUTES", "0") or 0)
    seconds = minutes * 60.0 if minutes > 0 else 20.0
    base = baseline(min(seconds, 20.0))
    with tempfile.TemporaryDirectory() as tmp:
        idle = run_vehicle(10.0, False, Path(tmp))
        fly = run_vehicle(seconds, True, Path(tmp))
    print(f"baseline sleep loop {RATE_HZ} Hz (OS timer floor): p50 {base['p50_us']:.0f} us, "
          f"p99 {base['p99_us']:.0f} us, max {base['max_us']:.0f} us, "
          f"{base['misses']} periods overrun")
    print(f"first heartbeat after launch: {fly['first_heartbeat_s']:.3f} s "
          f"(idle run {idle['first_heartbeat_s']:.3f} s); controller ready after "
          f"{fly['boot_s']:.2f} s")
    print(f"idle on the ground (disarmed, streaming to 2 clients): CPU "
          f"{idle['cpu_percent']:.1f} % of one core, jitter p99 {idle['jitter_p99_us']:.0f} us")
    print(f"flying offboard {seconds:.0f} s at {fly['rate_hz']:.1f} Hz (target "
          f"{fly['target_hz']:.0f}), clients receive {fly['client_rx_msgs_per_s']:.0f} msg/s, "
          f"realtime={fly['realtime']}:")
    print(f"  jitter p50 {fly['jitter_p50_us']:.0f} us, p99 {fly['jitter_p99_us']:.0f} us, "
          f"max {fly['jitter_max_us']:.0f} us; p99 / baseline p99 = "
          f"{fly['jitter_p99_us'] / max(base['p99_us'], 1e-9):.2f}")
    print(f"  deadline misses {fly['deadline_misses']} of {fly['ticks']} ticks (freezes > 0.5 s:"
          f" {fly['stalls']}, {fly['stall_s']:.2f} s); tick work p99 "
          f"{fly['work_p99_us']:.0f} us of {fly['control_period_us']:.0f} us")
    print(f"  setpoint-to-actuation n={fly['latency_n']}: p50 {fly['latency_p50_us']:.0f} us, "
          f"p99 {fly['latency_p99_us']:.0f} us, max {fly['latency_max_us']:.0f} us to the tick "
          f"that uses it; to its rotor command p50 {fly['rotor_latency_p50_us']:.0f} us, p99 "
          f"{fly['rotor_latency_p99_us']:.0f} us "
          f"(control period {fly['control_period_us']:.0f} us, position period "
          f"{fly['position_period_us']:.0f} us)")
    print(f"  CPU {fly['cpu_percent']:.1f} % of one core")
    verdict = "PASS" if fly["jitter_p99_us"] <= 1000 and fly["deadline_misses"] == 0 else "FAIL"
    print(f"  target p99 <= 1000 us and no deadline miss: {verdict}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=None, help="flight length [min]")
    main(ap.parse_args().minutes)
