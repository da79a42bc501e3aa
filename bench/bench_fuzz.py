"""Hostile load on `flightcore sitl` while it flies a circle in OFFBOARD.

Four flights of the same 2 m circle (1 m/s, 50 Hz position + velocity setpoints on the API
link), each with a floor loop per CPU beside the vehicle (``bench.bench_loop``):

1. ``clean``: no hostile traffic (the reference);
2. ``fuzz``: random and mutated datagrams at both links (random bytes, truncated frames, bad
   CRC, wrong length fields, bit flips, MAVLink 1 frames, several frames in one datagram, and
   hostile but well-formed messages: NaN/inf/huge setpoints, setpoints and commands for other
   systems, unknown commands, NaN parameters, huge mission counts, bad stream intervals, ...),
   sent from the flying client's own sockets so the links keep answering it;
3. ``flood``: a 10 kHz SET_POSITION_TARGET_LOCAL_NED flood on the GCS link;
4. ``clients``: 10 more clients at once on the API link (heartbeats, parameter and mission
   requests, commands for other systems, message requests).

Prints per flight: the vehicle's loop rate, max/p99 lateness and deadline misses against the
floor beside it, the tracking RMSE (LOCAL_POSITION_NED against the vehicle's own
POSITION_TARGET_LOCAL_NED of the same vehicle time, from 8 s after arming) and its change from
the clean flight, the same against the circle at the time of receipt (includes transport and
host delays), the link drop counters; and whether the vehicle survived (no crash, no handler
error, heartbeats to the end, clean exit).

    .venv/bin/python -m bench fuzz                         # 120 k datagrams, ~6 min
    .venv/bin/python -m bench fuzz --json
    .venv/bin/python -m bench fuzz --datagrams 20000 --seconds 20
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as _mav

from bench.bench_loop import REPO, Client, attribute, start_floors, stop_floors

RADIUS_M, OMEGA_RAD_S, ALT_M = 2.0, 0.5, 2.0
SETTLE_S = 8.0                 # tracking error is measured from this long after arming
SYSID = 1
OTHER = 42                     # a system id that is not ours

WANTED_IDS = frozenset({_mav.MAVLINK_MSG_ID_HEARTBEAT, _mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                        _mav.MAVLINK_MSG_ID_COMMAND_ACK,
                        _mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED})


# ------------------------------------------------------------------------ hostile datagrams
class Hostile:
    """Generator of hostile datagrams (deterministic for a seed)."""

    def __init__(self, seed: int = 1) -> None:
        from pymavlink.dialects.v10 import common as mav1
        from pymavlink.dialects.v20 import common as mav
        self.rng = random.Random(seed)
        self.mav = mav
        self.m2 = mav.MAVLink(None, srcSystem=250, srcComponent=191)
        self.m1 = mav1.MAVLink(None, srcSystem=250, srcComponent=191)
        self.mav1 = mav1
        self.kinds: list[tuple[str, Callable[[], bytes]]] = [
            ("random_bytes", self.random_bytes), ("truncated", self.truncated),
            ("bad_crc", self.bad_crc), ("wrong_length", self.wrong_length),
            ("bit_flips", self.bit_flips), ("mavlink1", self.mavlink1),
            ("multi_frame", self.multi_frame), ("hostile_content", self.hostile_content)]
        self.counts = dict.fromkeys((k for k, _ in self.kinds), 0)

    def __iter__(self) -> Iterator[bytes]:
        while True:
            yield self.next()

    def next(self) -> bytes:
        name, fn = self.rng.choice(self.kinds)
        self.counts[name] += 1
        return fn()

    def _num(self) -> float:
        """A value no field may carry (a finite in-range value would be a real command)."""
        return self.rng.choice([math.nan, math.inf, -math.inf, 1e38, -1e38, 3.4e38])

    def _pack(self, msg: Any) -> bytes:
        return bytes(msg.pack(self.m2))

    def content_message(self) -> Any:
        """A well-formed message with hostile content (never a valid command for us)."""
        mav, r, n = self.mav, self.rng, self._num
        c = r.randrange(12)
        if c == 0:      # non-finite / huge setpoint for us
            return mav.MAVLink_set_position_target_local_ned_message(
                r.getrandbits(32), SYSID, 1, r.choice([1, 7, 8, 9, 0, 255]),
                r.getrandbits(16) & ~0x7, n(), n(), n(), n(), n(), n(), n(), n(), n(), n(), n())
        if c == 1:      # a valid setpoint for another system
            return mav.MAVLink_set_position_target_local_ned_message(
                0, OTHER, 1, 1, 0, 50.0, 50.0, -50.0, 0, 0, 0, 0, 0, 0, 0, 0)
        if c == 2:      # non-unit / non-finite attitude target for us
            return mav.MAVLink_set_attitude_target_message(
                0, SYSID, 1, r.getrandbits(8) & ~0x80, [n(), n(), n(), n()], n(), n(), n(), n())
        if c == 3:      # an unknown command, NaN params
            return mav.MAVLink_command_long_message(
                SYSID, 1, r.randrange(31000, 31999), r.randrange(256), *[n() for _ in range(7)])
        if c == 4:      # any command, for another system
            return mav.MAVLink_command_long_message(
                OTHER, 1, r.getrandbits(16), 0, *[n() for _ in range(7)])
        if c == 5:      # PARAM_SET with a non-finite value
            return mav.MAVLink_param_set_message(
                SYSID, 1, r.choice([b"MPC_XY_VEL_MAX", b"LQR_Q_POS", b"\xff" * 16, b""]),
                r.choice([math.nan, math.inf, -math.inf]), r.randrange(256))
        if c == 6:      # parameter read with a huge or negative index / garbage name
            return mav.MAVLink_param_request_read_message(
                SYSID, 1, bytes(r.getrandbits(8) for _ in range(16)), r.randrange(-32768, 32767))
        if c == 7:      # huge mission count
            return mav.MAVLink_mission_count_message(SYSID, 1, r.choice([65535, 60000, 0]),
                                                     r.randrange(256))
        if c == 8:      # mission item out of any transfer, non-finite
            return mav.MAVLink_mission_item_int_message(
                SYSID, 1, r.randrange(65536), r.randrange(20), r.randrange(65536), 0, 1,
                n(), n(), n(), n(), r.getrandbits(31), r.getrandbits(31), n(), 0)
        if c == 9:      # message interval / message request with non-finite params
            return mav.MAVLink_command_long_message(
                SYSID, 1, r.choice([mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                                    mav.MAV_CMD_REQUEST_MESSAGE]), 0,
                r.choice([math.nan, math.inf, 1e12, -5.0]), r.choice([math.nan, -math.inf]),
                n(), n(), n(), n(), n())
        if c == 10:     # a heartbeat with out-of-range enums
            return mav.MAVLink_heartbeat_message(r.randrange(256), r.randrange(256),
                                                 r.randrange(256), r.getrandbits(32),
                                                 r.randrange(256), 3)
        return mav.MAVLink_file_transfer_protocol_message(
            r.randrange(256), SYSID, 1, [r.randrange(256) for _ in range(251)])

    def valid_frame(self) -> bytes:
        return self._pack(self.content_message())

    def random_bytes(self) -> bytes:
        r = self.rng
        data = bytes(r.getrandbits(8) for _ in range(r.randrange(1, 300)))
        if r.random() < 0.5:                   # start with a magic byte: the parser engages
            data = bytes([r.choice([0xFD, 0xFE])]) + data
        return data

    def truncated(self) -> bytes:
        f = self.valid_frame()
        return f[:self.rng.randrange(1, len(f))]

    def bad_crc(self) -> bytes:
        f = bytearray(self.valid_frame())
        i = len(f) - self.rng.choice([1, 2])
        f[i] ^= 1 + self.rng.randrange(255)
        return bytes(f)

    def wrong_length(self) -> bytes:
        f = bytearray(self.valid_frame())
        f[1] = self.rng.randrange(256)         # the payload length field
        return bytes(f)

    def bit_flips(self) -> bytes:
        f = bytearray(self.valid_frame())
        for _ in range(self.rng.randrange(1, 8)):
            i = self.rng.randrange(len(f))
            f[i] ^= 1 << self.rng.randrange(8)
        return bytes(f)

    def mavlink1(self) -> bytes:
        m, r = self.mav1, self.rng
        msg = r.choice([
            lambda: m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
            lambda: m.MAVLink_command_long_message(OTHER, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0),
            lambda: m.MAVLink_param_request_list_message(SYSID, 1),
            lambda: m.MAVLink_set_position_target_local_ned_message(
                0, SYSID, 1, 1, 0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)])()
        return bytes(msg.pack(self.m1))

    def multi_frame(self) -> bytes:
        out = b"".join(self.valid_frame() for _ in range(self.rng.randrange(2, 12)))
        return out[:self.rng.randrange(1, len(out) + 1)]

    def hostile_content(self) -> bytes:
        return self.valid_frame()


# ------------------------------------------------------------------------ the flight
def circle(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    a = OMEGA_RAD_S * t
    r = RADIUS_M
    return ((r * math.cos(a) - r, r * math.sin(a), -ALT_M),
            (-r * OMEGA_RAD_S * math.sin(a), r * OMEGA_RAD_S * math.cos(a), 0.0))


class Flyer(Client):
    """The flying API client: streams the circle and records LOCAL_POSITION_NED."""

    def __init__(self) -> None:
        super().__init__()
        self.t0: float | None = None
        self.samples: list[tuple[float, float, float, float]] = []
        self.heartbeats = 0
        self.t_armed = math.inf          # stream clock [s] at the ARM ack
        self.by_boot_ms: dict[int, tuple[float, float, float, float]] = {}
        self.targets: dict[int, tuple[float, float, float, float, float, float]] = {}

    def _rx(self) -> None:
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.peer = addr
            now = time.monotonic()
            # parse only what is used (the vehicle answers hostile requests with floods of
            # PARAM_VALUE etc.: parsing those here would delay this process's setpoints)
            if len(data) > 9 and data[0] == 0xFD and \
                    data[7] | data[8] << 8 | data[9] << 16 not in WANTED_IDS:
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.count += 1
                name = m.get_type()
                if name == "HEARTBEAT":
                    self.heartbeats += 1
                    if self.first_hb is None:
                        self.first_hb = now
                elif name == "COMMAND_ACK":
                    self.acks[m.command] = m.result
                elif name == "LOCAL_POSITION_NED" and self.t0 is not None:
                    self.samples.append((now - self.t0, m.x, m.y, m.z))
                    self.by_boot_ms[m.time_boot_ms] = (now - self.t0, m.x, m.y, m.z)
                elif name == "POSITION_TARGET_LOCAL_NED" and self.t0 is not None:
                    self.targets[m.time_boot_ms] = (m.x, m.y, m.z, m.vx, m.vy, m.vz)

    def stream(self, stop: threading.Event) -> None:
        from pymavlink.dialects.v20 import common as mav
        mask = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        self.t0 = t0 = time.monotonic()
        nxt = t0
        while not stop.is_set():
            now = time.monotonic()
            p, v = circle(now - t0)
            self.send(mav.MAVLink_set_position_target_local_ned_message(
                int((now - t0) * 1000), SYSID, 1, mav.MAV_FRAME_LOCAL_NED, mask, *p, *v,
                0, 0, 0, 0.0, 0.0))
            nxt += 0.02
            time.sleep(max(0.0, nxt - time.monotonic()))

    def target_rmse_m(self) -> float:
        """RMSE [m] of LOCAL_POSITION_NED against the vehicle's own POSITION_TARGET_LOCAL_NED
        (the latest one applied at or before the sample's vehicle time, moved on with its
        velocity): the controller's tracking, free of transport delays."""
        import bisect
        tms = sorted(self.targets)
        errs = []
        for ms, (t, x, y, z) in self.by_boot_ms.items():
            i = bisect.bisect_right(tms, ms) - 1
            if t < self.t_armed + SETTLE_S or i < 0 or ms - tms[i] > 50:
                continue
            tx, ty, tz, vx, vy, vz = self.targets[tms[i]]
            dt = (ms - tms[i]) * 1e-3
            errs.append((x - tx - vx * dt) ** 2 + (y - ty - vy * dt) ** 2
                        + (z - tz - vz * dt) ** 2)
        return math.sqrt(sum(errs) / len(errs)) if errs else math.nan

    def rmse_m(self, lag_s: float) -> float:
        """RMSE [m] of the received position against the circle ``lag_s`` earlier."""
        errs = []
        for t, x, y, z in self.samples:
            if t < self.t_armed + SETTLE_S:
                continue
            (rx, ry, rz), _ = circle(t - lag_s)
            errs.append((x - rx) ** 2 + (y - ry) ** 2 + (z - rz) ** 2)
        return math.sqrt(sum(errs) / len(errs)) if errs else math.nan


def send_hostile(sock: socket.socket, addr: Callable[[], tuple[str, int] | None],
                 datagrams: list[bytes], rate_hz: float, stop: threading.Event,
                 sent: list[int]) -> None:
    """``datagrams`` (made beforehand) at ``rate_hz`` from ``sock``, bursts of 10."""
    t0 = time.monotonic()
    k = 0
    n = len(datagrams)
    while k < n and not stop.is_set():
        peer = addr()
        if peer is None:
            time.sleep(0.05)
            continue
        for data in datagrams[k:k + 10]:
            with contextlib.suppress(OSError):
                sock.sendto(data, peer)
            k += 1
        sent[0] = k
        delay = t0 + k / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def setpoint_flood(port: int, rate_hz: float, stop: threading.Event, sent: list[int]) -> None:
    """Well-formed setpoints for another system at ``rate_hz`` on one link."""
    from pymavlink.dialects.v20 import common as mav
    m = mav.MAVLink(None, srcSystem=251, srcComponent=190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    buf = bytes(mav.MAVLink_set_position_target_local_ned_message(
        0, OTHER, 1, 1, 0, 9.0, 9.0, -9.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(m))
    own = bytes(mav.MAVLink_set_position_target_local_ned_message(
        0, SYSID, 1, 1, 0, math.nan, 0, -9.0, 0, 0, 0, 0, 0, 0, 0, 0).pack(m))
    t0 = time.monotonic()
    k = 0
    try:
        while not stop.is_set():
            for _ in range(20):
                sock.sendto(own if k % 2 else buf, ("127.0.0.1", port))
                k += 1
            sent[0] = k
            delay = t0 + k / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        sock.close()


def extra_clients(port: int, n: int, stop: threading.Event, sent: list[int]) -> None:
    """``n`` more clients on one link, each at ~20 Hz: heartbeats, param/mission requests,
    message requests, commands for other systems."""
    from pymavlink.dialects.v20 import common as mav
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    links = [mav.MAVLink(None, srcSystem=200 + i, srcComponent=190) for i in range(n)]
    msgs = [lambda: mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
            lambda: mav.MAVLink_param_request_read_message(SYSID, 1, b"MPC_XY_VEL_MAX", -1),
            lambda: mav.MAVLink_mission_request_list_message(SYSID, 1, 0),
            lambda: mav.MAVLink_command_long_message(SYSID, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                                     mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                     0, 0, 0, 0, 0, 0),
            lambda: mav.MAVLink_command_long_message(OTHER, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)]
    k = 0
    try:
        while not stop.is_set():
            for s, m in zip(socks, links, strict=True):
                with_msg = msgs[k % len(msgs)]()
                with contextlib.suppress(OSError):
                    s.sendto(bytes(with_msg.pack(m)), ("127.0.0.1", port))
                k += 1
            sent[0] = k
            time.sleep(0.05)
    finally:
        for s in socks:
            s.close()


def _free_ports(n: int) -> list[int]:
    """``n`` different UDP ports on 127.0.0.1, free right now (held open together)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def _start_vehicle(api_remote: int, gcs_remote: int, stats: Path,
                   heard: Callable[[], bool]) -> tuple[subprocess.Popen[str], int, int]:
    """The vehicle on free ports: (process, api port, gcs port), once ``heard()`` (its first
    heartbeat) or after 60 s. A port picked free can be taken before the vehicle binds it
    (other processes on the machine): on "cannot bind the links" it starts again on fresh
    ports, up to three times."""
    for attempt in range(3):
        api_port, gcs_port = _free_ports(2)
        cmd = [sys.executable, "-m", "tools.cli", "sitl", "--realtime", "--api-port",
               str(api_port), "--api-remote", f"127.0.0.1:{api_remote}", "--gcs-port",
               str(gcs_port), "--gcs-remote", f"127.0.0.1:{gcs_remote}", "--stats-json",
               str(stats), "--watchdog-ms", "3"]
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        end = time.monotonic() + 60.0
        while proc.poll() is None and not heard() and time.monotonic() < end:
            time.sleep(0.02)
        if proc.poll() is None:
            return proc, api_port, gcs_port
        _, err = proc.communicate()
        if "cannot bind the links" not in err or attempt == 2:
            raise RuntimeError(f"flightcore sitl exited with {proc.returncode}: {err[-2000:]}")
    raise AssertionError("unreachable")


def fly(kind: str, seconds: float, datagrams: int, tmp: Path, seed: int = 1,
        floor: bool = True) -> dict[str, Any]:
    """One circle flight under ``kind`` of hostile load; returns its figures."""
    from pymavlink.dialects.v20 import common as mav
    api, gcs = Flyer(), Client()
    stats = tmp / f"stats-{kind}.json"
    floors = start_floors(500.0, tmp, kind) if floor else []
    proc, api_port, gcs_port = _start_vehicle(api.port, gcs.port, stats,
                                              lambda: api.first_hb is not None)
    stop, hostile_stop = threading.Event(), threading.Event()
    sent = [[0], [0]]
    gens = [Hostile(seed), Hostile(seed + 1)]
    made = ([[g.next() for _ in range(datagrams // 2)] for g in gens] if kind == "fuzz"
            else [[], []])                 # made before the flight: no generator CPU in it
    threads: list[threading.Thread] = []
    t_launch = time.monotonic()
    out: dict[str, Any] = {"kind": kind}
    try:
        while api.first_hb is None and time.monotonic() - t_launch < 30:
            time.sleep(0.01)
        for msg_id in (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                       mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED):
            api.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20000)
        threading.Thread(target=api.stream, args=(stop,), daemon=True).start()
        time.sleep(0.5)
        api.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0, timeout=120.0)   # PX4 OFFBOARD
        api.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=120.0)  # when ready
        api.t_armed = time.monotonic() - (api.t0 or time.monotonic())
        time.sleep(2.0)
        rate = datagrams / max(seconds - 2.0, 1.0)
        if kind == "fuzz":
            for i, (sock, cl) in enumerate(((api.sock, api), (gcs.sock, gcs))):
                threads.append(threading.Thread(
                    target=send_hostile, args=(sock, lambda c=cl: c.peer, made[i], rate / 2,
                                               hostile_stop, sent[i]), daemon=True))
        elif kind == "flood":
            threads.append(threading.Thread(target=setpoint_flood,
                                            args=(gcs_port, 10_000.0, hostile_stop, sent[0]),
                                            daemon=True))
        elif kind == "clients":
            threads.append(threading.Thread(target=extra_clients,
                                            args=(api_port, 10, hostile_stop, sent[0]),
                                            daemon=True))
        for th in threads:
            th.start()
        time.sleep(max(seconds, SETTLE_S + 4.0))
        hostile_stop.set()
        for th in threads:
            th.join(10)
        time.sleep(0.5)
        out["alive_at_end"] = proc.poll() is None
        hb0 = api.heartbeats
        time.sleep(1.5)
        out["heartbeats_last_1_5_s"] = api.heartbeats - hb0
        stop.set()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        out["exit_code"] = proc.returncode
        out["stderr_tail"] = err.strip().splitlines()[-5:]
    finally:
        stop.set()
        hostile_stop.set()
        if proc.poll() is None:
            proc.kill()
        floor_data = stop_floors(floors)
        api.stop = gcs.stop = True
    st: dict[str, Any] = json.loads(stats.read_text()) if stats.is_file() else {}
    out["hostile_sent"] = sent[0][0] + sent[1][0]
    if kind == "fuzz":
        out["hostile_kinds"] = {k: gens[0].counts[k] + gens[1].counts[k] for k in gens[0].counts}
    out["rmse_m"] = api.rmse_m(lag_s=0.0)
    out["target_rmse_m"] = api.target_rmse_m()
    out["samples"] = len(api.samples)
    if st:
        out.update(rate_hz=st["rate_hz"], target_hz=st["target_hz"],
                   max_lateness_us=st["jitter_max_us"], p99_us=st["jitter_p99_us"],
                   deadline_misses=st["deadline_misses"], handler_errors=st["handler_errors"],
                   inbox_dropped=st["inbox_dropped"], links=st["links"],
                   vehicle_counters={k: v for k, v in st["vehicle"].items()
                                     if k.startswith(("bad", "not_for", "rx_", "ign"))},
                   watchdog=st.get("watchdog", {}).get("causes", {}))
        if floor_data:
            st["floor"] = floor_data
            out["floor_max_us"] = st["floor"]["max_us"]
            out["floor_p99_us"] = st["floor"]["p99_us"]
            att = attribute(st)
            out["misses_attributable_to_process"] = att["process"]
    return out


def cli(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--datagrams", type=int, default=120_000, help="hostile datagrams (fuzz)")
    ap.add_argument("--seconds", type=float, default=125.0, help="fuzz flight length [s]")
    ap.add_argument("--other-seconds", type=float, default=30.0,
                    help="clean / flood / clients flight length [s]")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind, secs in (("clean", args.other_seconds), ("fuzz", args.seconds),
                           ("flood", args.other_seconds), ("clients", args.other_seconds)):
            runs.append(fly(kind, secs, args.datagrams, Path(tmp)))
    clean = runs[0]
    for r in runs:
        r["rmse_change_m"] = r["rmse_m"] - clean["rmse_m"]
        r["target_rmse_change_m"] = r["target_rmse_m"] - clean["target_rmse_m"]
        r["survived"] = bool(r.get("alive_at_end") and r.get("exit_code") == 0
                             and r.get("handler_errors", 1) == 0
                             and r.get("heartbeats_last_1_5_s", 0) > 0)
    doc = {"load_avg_1_5_15": list(os.getloadavg()), "cpus": os.cpu_count(), "runs": runs}
    if args.json:
        print(json.dumps(doc, indent=1, default=str))
        return
    print(f"load {doc['load_avg_1_5_15']} on {doc['cpus']} CPUs")
    for r in runs:
        print(f"{r['kind']:8s} sent {r['hostile_sent']:7d} hostile; survived={r['survived']} "
              f"rate {r.get('rate_hz', math.nan):.1f} Hz; lateness max "
              f"{r.get('max_lateness_us', math.nan):.0f} us (floor "
              f"{r.get('floor_max_us', math.nan):.0f}), p99 {r.get('p99_us', math.nan):.0f} us "
              f"(floor {r.get('floor_p99_us', math.nan):.0f}), misses "
              f"{r.get('deadline_misses')} ({r.get('misses_attributable_to_process')} process); "
              f"tracking RMSE vs own target {r['target_rmse_m'] * 100:.2f} cm (change "
              f"{r['target_rmse_change_m'] * 100:+.2f} cm), vs the circle at receipt "
              f"{r['rmse_m'] * 100:.2f} cm ({r['rmse_change_m'] * 100:+.2f} cm)")
        print(f"         links {r.get('links')}; inbox dropped {r.get('inbox_dropped')}")
    fz = runs[1]
    print(f"fuzz kinds: {fz.get('hostile_kinds')}; vehicle counters: "
          f"{fz.get('vehicle_counters')}")


def main(argv: list[str] | None = None) -> None:
    """``python -m bench NAME [options]`` (see ``cli``)."""
    cli(argv or [])


if __name__ == "__main__":
    cli(sys.argv[1:])

