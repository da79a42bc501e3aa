"""Storage faults of the telemetry log: a full disk, a read-only disk, ``kill -9``.

The disks are small tmpfs mounts made by the test (root); where mounting is impossible the
tests skip with the reason, and fail in CI (FLIGHTCORE_REQUIRE_REAL_CLIENTS, see .ci/run).
The vehicle must keep flying: hovering after take-off, still streaming, a clean exit.
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

from tests.conftest import require_tool
from tests.integration.pymavlink_client import PymavlinkClient, takeoff
from tests.integration.sitl_harness import SitlPorts, SitlVehicle


@contextlib.contextmanager
def tmpfs(where: Path, *options: str) -> Iterator[Path]:
    """A 64 KiB tmpfs at ``where`` (unmounted afterwards); skips (fails in CI) if impossible."""
    where.mkdir()
    opts = ",".join(("size=64k", *options))
    try:
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                             capture_output=True, text=True, timeout=30)
        ok, why = res.returncode == 0, res.stderr.strip()
    except (OSError, subprocess.TimeoutExpired) as exc:
        ok, why = False, str(exc)
    require_tool(ok, f"a tmpfs mount for the log disk (mount -t tmpfs: {why or 'failed'})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


def records(path: Path) -> list[tuple[float, bytes]]:
    """(time [s since epoch], packet) of each tlog record; asserts the file ends on a record."""
    data = path.read_bytes()
    out = []
    i = 0
    while i < len(data):
        assert i + 8 + 8 <= len(data), f"half record at byte {i} of {len(data)}"
        (us,) = struct.unpack_from(">Q", data, i)
        magic = data[i + 8]
        assert magic in (0xFD, 0xFE), f"no MAVLink frame at byte {i + 8}"
        n = data[i + 9] + (12 + (13 if data[i + 10] & 1 else 0) if magic == 0xFD else 8)
        out.append((us * 1e-6, data[i + 8:i + 8 + n]))
        i += 8 + n
    assert i == len(data), "half record at the end"
    return out


def _fly_up(v: SitlVehicle) -> PymavlinkClient:
    client = PymavlinkClient(v.ports.api_remote, v.ports.sysid)
    client.wait_heartbeat(20.0)
    takeoff(client, 1.5, timeout_s=60.0)
    return client


def test_full_log_disk_says_so_and_the_flight_continues(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "disk") as disk:
        tlog = disk / "flight.tlog"
        v = SitlVehicle(SitlPorts.pick(), tlog=tlog).start()
        try:
            client = _fly_up(v)
            deadline = time.monotonic() + 120.0
            while "write failed" not in "".join(v._err) and time.monotonic() < deadline:
                client.pump(0.2)                  # 64 KiB fill in a few seconds of streams
            assert "No space left on device" in "".join(v._err), v.output()
            n0 = len(client.positions)
            client.pump(0.1)
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                client.pump(0.1)
            v.check_alive()
            assert len(client.positions) - n0 > 30          # still streaming
            assert abs(-client.last_position()[2] - 1.5) < 0.2   # still hovering
            client.close()
        finally:
            assert v.stop() == 0, v.output()
        assert v.stats is not None and v.stats["tlog"]["error"] == "No space left on device"
        assert v.stats["tlog"]["dropped_records"] > 0
        recs = records(tlog)                      # cut back to whole records
        assert len(recs) > 100


def test_read_only_log_disk_flies_without_a_log(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "ro", "ro") as disk:
        v = SitlVehicle(SitlPorts.pick(), tlog=disk / "flight.tlog").start()
        try:
            client = _fly_up(v)
            client.close()
            assert "cannot write tlog" in "".join(v._err)
            assert "running without a telemetry log" in "".join(v._err)
        finally:
            assert v.stop() == 0, v.output()
        assert v.stats is not None and "Read-only" in v.stats["tlog"]["error"]


def test_kill_9_leaves_the_log_readable_to_within_a_second(tmp_path: Path) -> None:
    tlog = tmp_path / "killed.tlog"
    v = SitlVehicle(SitlPorts.pick(), tlog=tlog, stats_json=False).start()
    try:
        client = _fly_up(v)
        client.pump(1.0)
        children = _children(v.pid)              # the design process (forked at start-up)
        t_kill = time.time()
        os.kill(v.pid, signal.SIGKILL)
        client.close()
    finally:
        v.kill()
        v.stop()
    recs = records(tlog)
    assert recs, "empty log"
    assert t_kill - recs[-1][0] < 1.0, f"last record {t_kill - recs[-1][0]:.2f} s before kill"
    assert children, "no design process found"
    end = time.monotonic() + 20.0                # it polls its parent every 0.5 s
    while time.monotonic() < end and any(_alive(pid) for pid in children):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in children), "orphaned design process after kill -9"


def _children(pid: int) -> list[int]:
    """Every child process of ``pid`` (from /proc, all threads)."""
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            kids += [int(k) for k in (task / "children").read_text().split()]
    return kids


def _alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"

