"""Real-time runner behaviour over UDP: --speed, --duration, SIGTERM, ports answered."""

from __future__ import annotations

import json
import math
import signal
import socket
import time
from pathlib import Path

from bridge.modes import MainMode, px4_custom_mode
from tests.conftest import STARTUP_S
from tests.integration.test_sitl_pymavlink import Sitl

POSITION_ONLY = 0x09F8      # type_mask: position (+ yaw) used, the rest ignored


def test_speed_runs_k_times_real_time(tmp_path: Path) -> None:
    s = Sitl(tmp_path, "--speed", "4")
    try:
        a = s.latest("ATTITUDE")
        w0 = time.monotonic()
        time.sleep(2.0)
        b = s.latest("ATTITUDE")
        w1 = time.monotonic()
        ratio = (b.time_boot_ms - a.time_boot_ms) / 1000.0 / (w1 - w0)
        assert 2.5 < ratio < 5.0, ratio
    finally:
        s.close()


def test_duration_exits_by_itself_with_stats(tmp_path: Path) -> None:
    s = Sitl(tmp_path, "--duration", "3")
    out, _ = s.proc.communicate(timeout=30)
    assert s.proc.returncode == 0
    assert "deadline misses" in out and "setpoint-to-actuation" in out
    stats = json.loads(s.stats.read_text())
    for key in ("rate_hz", "jitter_p50_us", "jitter_p99_us", "jitter_max_us", "deadline_misses",
                "latency_p99_us", "cpu_percent"):
        assert key in stats
    assert s.tlog.stat().st_size > 0
    s.conn.close()


def test_sigterm_is_a_clean_shutdown(tmp_path: Path) -> None:
    s = Sitl(tmp_path)
    time.sleep(0.5)
    s.proc.send_signal(signal.SIGTERM)
    out, err = s.proc.communicate(timeout=30)
    assert s.proc.returncode == 0, err
    assert "jitter" in out and s.stats.exists()
    data = s.tlog.read_bytes()
    assert len(data) > 100 and data[8] == 0xFD         # record: uint64 stamp + MAVLink 2 packet
    s.conn.close()


def test_only_the_main_thread_takes_the_stop_signals(tmp_path: Path) -> None:
    """The kernel hands a process-directed signal to any thread that does not block it, and
    only the main thread runs Python's handlers: a SIGINT given to the I/O or control thread
    left the main thread asleep in its wait and the vehicle running (7 of 60 stops right
    after start-up, loaded). Every thread but the main one blocks SIGINT, SIGTERM and
    SIGUSR1 (``bridge.runner.signals_to_main_thread``)."""
    s = Sitl(tmp_path)
    try:
        assert s.latest("HOME_POSITION") is not None       # every thread is up by now
        masks = {}
        for task in Path(f"/proc/{s.proc.pid}/task").iterdir():
            status = (task / "status").read_text()
            name = (task / "comm").read_text().strip()
            blk = int(next(ln.split()[1] for ln in status.splitlines()
                           if ln.startswith("SigBlk:")), 16)
            masks[int(task.name), name] = blk
        stop_bits = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1)) \
            | (1 << (signal.SIGUSR1 - 1))
        main = masks.pop(next(k for k in masks if k[0] == s.proc.pid))
        assert main & stop_bits == 0
        assert len(masks) >= 2 and all(m & stop_bits == stop_bits for m in masks.values()), \
            {k: hex(m) for k, m in masks.items()}
        s.proc.send_signal(signal.SIGINT)
        s.proc.communicate(timeout=30)
        assert s.proc.returncode == 0
    finally:
        if s.proc.poll() is None:            # a failed check: leave no vehicle behind
            s.proc.kill()
            s.proc.communicate()
        s.conn.close()


def test_gcs_link_answers_whoever_talks_to_it(tmp_path: Path) -> None:
    from pymavlink.dialects.v20 import common as mav
    s = Sitl(tmp_path)
    try:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        link = mav.MAVLink(None, srcSystem=255, srcComponent=230)
        sock.sendto(bytes(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(link)),
                    ("127.0.0.1", s.gcs_port))
        parser = mav.MAVLink(None)
        got = set()
        end = time.monotonic() + 5.0
        while time.monotonic() < end and "HEARTBEAT" not in got:
            try:
                data = sock.recv(65535)
            except TimeoutError:
                continue
            got.update(m.get_type() for m in parser.parse_buffer(data) or [])
        assert "HEARTBEAT" in got
        sock.close()
    finally:
        s.close()


def test_a_handler_bug_does_not_stop_the_vehicle(monkeypatch) -> None:
    import argparse

    from pymavlink.dialects.v20 import common as mav

    from bridge import handlers
    from bridge.runner import Runner
    from tests.ports import free_port
    from tools.sitl_cli import register
    from tools.sitl_setup import build_options

    def boom(v, msg, link) -> None:
        raise RuntimeError("injected bug")
    monkeypatch.setitem(handlers.HANDLERS, "PING", boom)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.5)
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    args = p.parse_args(["sitl", "--api-port", str(free_port()), "--api-remote",
                         f"127.0.0.1:{client.getsockname()[1]}", "--gcs-port",
                         str(free_port()), "--gcs-remote", f"127.0.0.1:{free_port()}"])
    r = Runner(build_options(args))
    r.start()
    try:
        gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        parser = mav.MAVLink(None)
        ping = bytes(mav.MAVLink_ping_message(1, 1, 0, 0).pack(gcs))
        client.sendto(ping, r.links[1].bind_addr)
        time.sleep(0.5)
        seen = 0
        end = time.monotonic() + 5.0
        while time.monotonic() < end and seen < 2:
            try:
                data = client.recv(65535)
            except TimeoutError:
                continue
            seen += sum(m.get_type() == "HEARTBEAT" for m in parser.parse_buffer(data) or [])
        assert seen >= 2
        assert r.errors == 1
    finally:
        r.shutdown()
        client.close()


def test_a_freeze_pauses_vehicle_time_instead_of_failing_offboard(tmp_path: Path) -> None:
    """A host freeze (cgroup throttling, VM steal) stops the vehicle and its client alike;
    vehicle time pauses over it, so the offboard failsafe does not fire.

    The mode is read from HEARTBEATs received *while* the setpoint stream goes on: a client
    that stops streaming to wait for a HEARTBEAT loses offboard after COM_OF_LOSS_T for real
    (on a loaded machine draining the buffered telemetry alone can take that long)."""
    from pymavlink import mavutil
    mav = mavutil.mavlink
    s = Sitl(tmp_path)
    hb = None
    try:
        assert s.recv("HOME_POSITION", STARTUP_S) is not None              # initialised

        def sp() -> None:
            s.conn.mav.set_position_target_local_ned_send(
                0, 7, 1, mav.MAV_FRAME_LOCAL_NED, POSITION_ONLY, 0, 0, -1.5, 0, 0, 0, 0, 0, 0,
                0.0, 0.0)
        sp()
        assert s.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                         MainMode.OFFBOARD, 0) == mav.MAV_RESULT_ACCEPTED
        assert s.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            sp()
            time.sleep(0.05)
        s.proc.send_signal(signal.SIGSTOP)
        time.sleep(1.5)                                              # > COM_OF_LOSS_T
        s.proc.send_signal(signal.SIGCONT)
        resumed = time.monotonic()
        while time.monotonic() < resumed + 3.0:
            sp()
            time.sleep(0.05)
            while (m := s.conn.recv_match(blocking=False)) is not None:
                if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 7 \
                        and time.monotonic() > resumed + 1.5:        # > COM_OF_LOSS_T after
                    hb = m
    finally:
        s.close()
    stats = json.loads(s.stats.read_text())
    why = {k: stats.get(k) for k in ("stalls", "stall_s", "deadline_misses", "jitter_max_us",
                                     "vehicle", "links")}   # (to tell a real loss on failure)
    assert hb is not None and hb.custom_mode == px4_custom_mode("OFFBOARD"), why
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, why
    assert stats["stalls"] >= 1 and stats["vehicle"].get("offboard_loss", 0) == 0, why


def test_the_stall_watchdog_records_late_ticks_and_stops_cleanly(tmp_path: Path) -> None:
    """``--watchdog-ms``: the loop arms the watchdog's kernel timer at each deadline; with a
    20 us bound every tick is late, so it records stalls (stacks, control-thread state), and a
    SIGTERM still ends the process at once (the blocked watchdog is woken)."""
    s = Sitl(tmp_path, "--watchdog-ms", "0.02")
    try:
        assert s.latest("HOME_POSITION") is not None     # design done: it records from here
        time.sleep(2.0)
        s.proc.send_signal(signal.SIGTERM)
        _, err = s.proc.communicate(timeout=30)
    finally:
        s.conn.close()
    assert s.proc.returncode == 0, err
    stats = json.loads(s.stats.read_text())
    wd = stats["watchdog"]
    assert wd["bound_ms"] == 0.02 and wd["count"] > 0 and wd["stalls"], wd
    assert wd["stalls"][0]["stacks"], wd["stalls"][0]
    # with the watchdog, every wake-up timed the CPU-speed probe at its start and end
    probe = stats["cpu_probe"]
    assert probe["wakeups"] > 100 and 0 < probe["end_p50_us"] < 1000, probe
    assert 0 < probe["start_p50_us"] < 1000 and 0 <= probe["slow_wakeups"] < probe["wakeups"]


def test_every_miss_records_where_its_wake_up_went(tmp_path: Path) -> None:
    """Armed at 20x real time, no tick fits its 100 us period: each miss in the stats has
    its wake-up split (inbox, the tick's parts, the rest), aligned with its window."""
    from bridge.runner import MISS_PHASES
    s = Sitl(tmp_path, "--speed", "20")
    try:
        assert s.latest("HOME_POSITION") is not None     # design done: it records from here
        assert s.command(400, 1) == 0                    # armed: full ticks, plant stepped
        time.sleep(2.0)
        s.proc.send_signal(signal.SIGTERM)
        s.proc.communicate(timeout=30)
    finally:
        s.conn.close()
    assert s.proc.returncode == 0
    stats = json.loads(s.stats.read_text())
    windows, phases = stats["miss_windows"], stats["miss_phases_us"]
    assert windows and len(phases) == len(windows)
    assert stats["cpu_probe"] == {}                       # no watchdog, no probe
    for (t0, t1, cpu, _, work, blocked, preempted, *probe, faults, waits), p in zip(
            windows, phases, strict=True):
        assert len(probe) == 2 and all(math.isnan(x) for x in probe) and faults >= 0
        assert waits >= 0                  # voluntary switches since the last wake-up ended
        period = 1.0 / (500 * 20)                    # deadlines on the clock's period grid
        assert abs(t0 / period - round(t0 / period)) < 1e-3
        assert tuple(p) == MISS_PHASES and min(p.values()) >= 0
        assert sum(p.values()) <= (t1 - t0) * 1e6 + 2     # within the wake-up (us rounding)
        assert 0 < work <= t1 - t0 and 0 <= cpu <= work + 1e-3
        assert blocked >= 0 and preempted >= 0            # its context switches (getrusage)
    assert any(p["plant"] > 0 and p["attitude"] > 0 for p in phases)   # flying ticks
