"""A plain pymavlink client that flies the paper helix through ``flightcore sitl`` offboard.

Used by tests/integration/test_interop_pymavlink.py (short helix) and bench/bench_interop.py
(full helix). It talks to the API link like an onboard computer: PARAM_SET MIS_TAKEOFF_ALT, arm,
NAV_TAKEOFF, then SET_POSITION_TARGET_LOCAL_NED at ``rate_hz`` carrying position, velocity and
acceleration feed-forward and yaw (type_mask 0x0800: only yaw rate ignored), DO_SET_MODE OFFBOARD,
and records LOCAL_POSITION_NED (requested at 100 Hz with SET_MESSAGE_INTERVAL).

Tracking error is measured against the commanded trajectory at the same instant: a sample taken
at vehicle time ``time_boot_ms`` is placed on this process's monotonic clock with the vehicle
clock offset measured by TIMESYNC (tc1 = vehicle time at arrival, the exchange with the smallest
one-way bound, see ``clock_offset``, before and after the flight; their difference is reported as
drift). Without a TIMESYNC answer it falls back to ``min(receive time - time_boot)`` over the
samples. A freeze of this process (VM steal, cgroup throttling) is detected from a send later
than FREEZE_S: if TIMESYNC shows that the vehicle clock paused as well, the helix resumes where
it stopped; the samples around a freeze are left out, before it the offset measured before the
flight applies, after it the one measured after.
"""

from __future__ import annotations

import math
import select
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.modes import px4_custom_mode
from flightcore.trajectory import PaperHelix, Shifted, Trajectory
from tests.conftest import STARTUP_S

MAV_FRAME_LOCAL_NED = 1
TYPE_MASK_PVA_YAW = 0x0800            # ignore yaw rate only; bit 9 (force) clear
OFFBOARD_CUSTOM = px4_custom_mode("OFFBOARD")
LOITER_CUSTOM = px4_custom_mode("AUTO.LOITER")
MAV_RESULT_ACCEPTED = 0
CMD_ARM, CMD_TAKEOFF, CMD_SET_MODE, CMD_SET_INTERVAL = 400, 22, 176, 511
LOCAL_POSITION_NED_ID = 32
PREARM_CHECK = 0x10000000             # MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS health
FREEZE_S = 0.25                       # a send this late means the process was frozen [s]
FREEZE_SETTLE_S = 3.0                 # samples left out after a freeze [s]


class ClientError(AssertionError):
    """The vehicle did not do what a PX4 vehicle does for this client."""


@dataclass(frozen=True, slots=True)
class HelixResult:
    """One MAVLink helix flight.

    Attributes
    ----------
    t_s, pos_ned_m, ref_ned_m : ndarray
        Sample times on the trajectory clock [s], vehicle and commanded positions NED [m].
    setpoints : int
        SET_POSITION_TARGET_LOCAL_NED sent.
    send_late_max_s : float
        Worst lateness of a setpoint against its 1/rate_hz schedule [s].
    start_ned_m : tuple
        Where the (shifted) helix started [m].
    clock : str
        How vehicle time was placed on the local clock.
    """

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    ref_ned_m: np.ndarray
    setpoints: int
    send_late_max_s: float
    start_ned_m: tuple[float, float, float]
    duration_s: float
    clock: str = ""                   # how vehicle time was mapped onto the local clock
    bad_sent: int = 0                 # malformed setpoints sent among the good ones
    freezes: int = 0                  # times this process was frozen > FREEZE_S (see clock)
    frozen_s: float = 0.0             # their total length (setpoint slots skipped) [s]
    left_out: int = 0                 # position samples around them left out of t_s

    def error_m(self) -> np.ndarray:
        return np.linalg.norm(self.pos_ned_m - self.ref_ned_m, axis=1)

    def rmse_m(self, from_s: float = 0.0) -> float:
        e = self.error_m()[self.t_s >= from_s]
        return float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan

    def max_error_m(self, from_s: float = 0.0) -> float:
        e = self.error_m()[self.t_s >= from_s]
        return float(e.max()) if e.size else math.nan


class PymavlinkClient:
    """A pymavlink connection listening on ``udpin:127.0.0.1:port`` for one vehicle."""

    def __init__(self, port: int, sysid: int, source_system: int = 254,
                 source_component: int = 191) -> None:
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}",
                                               source_system=source_system,
                                               source_component=source_component)
        self.sysid = sysid
        self.mav = self.conn.mav
        self.positions: list[tuple[float, float, float, float, float]] = []  # recv, tb, n, e, d
        self.custom_mode = -1
        self.armed = False
        self.prearm_ok = False
        self._acks: list[Any] = []
        self._params: dict[str, float] = {}
        self._timesync: list[tuple[int, int, float]] = []     # ts1 [ns], tc1 [ns], receive [s]

    def close(self) -> None:
        self.conn.close()

    # ---------------------------------------------------------------- receive
    def pump(self, timeout_s: float = 0.0) -> None:
        """Read everything pending (waiting at most ``timeout_s`` for the first packet)."""
        if timeout_s > 0:
            select.select([self.conn.port], [], [], timeout_s)
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            self._handle(msg, time.monotonic())

    def _handle(self, msg: Any, now: float) -> None:
        if msg.get_srcSystem() != self.sysid:
            return
        kind = msg.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.positions.append((now, msg.time_boot_ms / 1000.0, msg.x, msg.y, msg.z))
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.custom_mode = msg.custom_mode
            self.armed = bool(msg.base_mode & 128)
        elif kind == "SYS_STATUS":
            self.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_CHECK)
        elif kind == "COMMAND_ACK":
            self._acks.append(msg)
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            self._timesync.append((msg.ts1, msg.tc1, now))
        elif kind == "PARAM_VALUE":
            self._params[msg.param_id] = msg.param_value

    def wait(self, cond: Any, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0:
                raise ClientError(f"timed out after {timeout_s} s waiting for {what}")
            self.pump(min(left, 0.1))

    def wait_heartbeat(self, timeout_s: float = 10.0) -> None:
        self.wait(lambda: self.custom_mode >= 0, timeout_s, "HEARTBEAT")

    # ---------------------------------------------------------------- send
    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        """COMMAND_LONG, resent every 0.5 s like MAVSDK until its ACK; returns the result."""
        p = [*params, *([math.nan] * (7 - len(params)))]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._acks.clear()
            self.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
            t_resend = time.monotonic() + 0.5
            while time.monotonic() < min(t_resend, deadline):
                self.pump(0.05)
                for ack in self._acks:
                    if ack.command == cmd:
                        return int(ack.result)
        raise ClientError(f"no COMMAND_ACK for command {cmd} within {timeout_s} s")

    def accept(self, cmd: int, *params: float) -> None:
        result = self.command(cmd, *params)
        if result != MAV_RESULT_ACCEPTED:
            raise ClientError(f"command {cmd} {params} answered {result}, not ACCEPTED")

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> None:
        from pymavlink import mavutil
        self._params.pop(name, None)
        deadline = time.monotonic() + timeout_s
        while name not in self._params and time.monotonic() < deadline:
            self.mav.param_set_send(self.sysid, 1, name.encode(), value,
                                    mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            self.pump(0.5)
        if not math.isclose(self._params.get(name, math.nan), value, rel_tol=1e-6):
            raise ClientError(f"PARAM_SET {name}={value}: got {self._params.get(name)}")

    def send_setpoint(self, t_ms: int, pos: Any, vel: Any, acc: Any, yaw: float) -> None:
        self.mav.set_position_target_local_ned_send(
            t_ms & 0xFFFFFFFF, self.sysid, 1, MAV_FRAME_LOCAL_NED, TYPE_MASK_PVA_YAW,
            pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], acc[0], acc[1], acc[2], yaw, 0.0)

    def send_bad_setpoint(self, i: int, t_ms: int, pos: Any) -> None:
        """The ``i``-th (cyclic) malformed SET_POSITION_TARGET_LOCAL_NED: NaN position, inf
        velocity, an out-of-range position, an unknown frame, a type_mask ignoring everything,
        or the FORCE bit. A PX4-like vehicle drops and counts each."""
        nan, inf = math.nan, math.inf
        x, y, z = pos
        cases = (
            (1, TYPE_MASK_PVA_YAW, (nan, y, z), (0.0, 0.0, 0.0)),
            (1, TYPE_MASK_PVA_YAW, (x, y, z), (inf, 0.0, 0.0)),
            (1, TYPE_MASK_PVA_YAW, (x, 1e12, z), (0.0, 0.0, 0.0)),
            (99, TYPE_MASK_PVA_YAW, (x, y, z), (0.0, 0.0, 0.0)),
            (1, 0x0DFF, (x, y, z), (0.0, 0.0, 0.0)),
            (1, TYPE_MASK_PVA_YAW | 0x0200, (x, y, z), (0.0, 0.0, 0.0)),
        )
        frame, mask, p, v = cases[i % len(cases)]
        self.mav.set_position_target_local_ned_send(
            t_ms & 0xFFFFFFFF, self.sysid, 1, frame, mask, p[0], p[1], p[2], v[0], v[1], v[2],
            0.0, 0.0, 0.0, 0.0, 0.0)

    def clock_offset(self, exchanges: int = 20, timeout_s: float = 3.0) -> tuple[float, float]:
        """(vehicle-to-local clock offset [s], worst round trip [s]) from TIMESYNC: local
        monotonic time = vehicle time + offset.

        The vehicle stamps tc1 at the kernel's arrival time of our request, so the one-way
        delay to it is only our send call and loopback (~10-30 us) while the way back carries
        its I/O thread and our parsing: ``t_send - tc1`` is a lower bound of the offset, tight
        for the fastest exchange, and better than the round-trip midpoint (biased by half the
        asymmetry, ~0.1 ms = ~1 mm at helix speeds).
        """
        best: tuple[float, float] | None = None
        deadline = time.monotonic() + timeout_s
        for _ in range(exchanges):
            self._timesync.clear()
            t_send = time.monotonic()
            ts1 = time.monotonic_ns()
            self.mav.timesync_send(0, ts1)
            while time.monotonic() < deadline and not any(
                    r[0] == ts1 for r in self._timesync):
                self.pump(0.01)
            for echoed, tc1, t_recv in self._timesync:
                if echoed == ts1:
                    offset = t_send - tc1 * 1e-9
                    rtt = t_recv - t_send
                    best = (offset, rtt) if best is None else (max(best[0], offset),
                                                                max(best[1], rtt))
            time.sleep(0.005)
        if best is None:
            raise ClientError("no TIMESYNC answer")
        return best

    def last_position(self) -> tuple[float, float, float]:
        if not self.positions:
            raise ClientError("no LOCAL_POSITION_NED received")
        return self.positions[-1][2:5]


def takeoff(client: PymavlinkClient, alt_m: float, timeout_s: float = 30.0) -> None:
    """Arm and NAV_TAKEOFF to ``alt_m`` (through MIS_TAKEOFF_ALT, all params NaN); wait for HOLD."""
    client.set_param("MIS_TAKEOFF_ALT", alt_m)
    client.accept(CMD_SET_INTERVAL, LOCAL_POSITION_NED_ID, 10_000.0)      # 100 Hz
    client.wait(lambda: client.prearm_ok, STARTUP_S, "SYS_STATUS pre-arm checks healthy")
    client.accept(CMD_ARM, 1.0)
    client.accept(CMD_TAKEOFF)
    client.wait(lambda: bool(client.positions) and abs(-client.last_position()[2] - alt_m) < 0.1
                and client.custom_mode == LOITER_CUSTOM, timeout_s,
                f"hover at {alt_m} m in AUTO.LOITER")


def helix_from(start_ned_m: tuple[float, float, float], duration_s: float) -> Trajectory:
    """The paper helix, ``duration_s`` long, shifted to start at ``start_ned_m``."""
    h = PaperHelix(duration_s=duration_s)
    p0 = h(0.0).pos_ned_m
    return Shifted(h, tuple(s - p for s, p in zip(start_ned_m, p0, strict=True)))


def fly_helix(client: PymavlinkClient, duration_s: float, rate_hz: float = 50.0,
              settle_s: float = 1.0, bad_every: int = 0) -> HelixResult:
    """Fly the shifted helix offboard from the current hover; returns the tracking record.

    The vehicle must be hovering (after ``takeoff``). The helix starts where it hovers; before
    it, the start point is streamed for ``settle_s`` [s] and OFFBOARD is selected (the same
    setpoint repeated at ``rate_hz``, as PX4 needs a live stream to accept OFFBOARD). With
    ``bad_every`` = N > 0 every N-th good setpoint is followed at once by a malformed one
    (``send_bad_setpoint``), which must not disturb the flight.
    """
    start = client.last_position()
    traj = helix_from(start, duration_s)
    period = 1.0 / rate_hz
    r0 = traj(0.0)
    hold_until = time.monotonic() + settle_s
    mode_sent = False
    while time.monotonic() < hold_until or client.custom_mode != OFFBOARD_CUSTOM:
        client.send_setpoint(0, r0.pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), r0.yaw_rad)
        if not mode_sent and time.monotonic() > hold_until - settle_s / 2:
            client.mav.command_long_send(client.sysid, 1, CMD_SET_MODE, 0, 1.0, 6.0, 0.0,
                                         0, 0, 0, 0)
            mode_sent = True
        client.pump(period)
        if time.monotonic() > hold_until + 5.0:
            raise ClientError("OFFBOARD not shown in HEARTBEAT within 5 s of DO_SET_MODE")
    try:
        sync0: tuple[float, float] | None = client.clock_offset()
    except ClientError:
        sync0 = None
    n_pos0 = len(client.positions)
    t0 = t0_first = time.monotonic()
    k, late_max, bad, sent = 0, 0.0, 0, 0      # k: schedule slot (jumps over a freeze)
    freezes: list[tuple[float, float]] = []     # (local time a freeze ended, its length [s])
    while True:
        due = t0 + k * period
        now = time.monotonic()
        if due - now > 0:
            client.pump(due - now)
            continue
        if now - due > FREEZE_S:
            # this process was frozen (on a throttled VM the vehicle too, and it then pauses
            # its own time): if TIMESYNC shows the vehicle clock paused, resume the helix where
            # it stopped instead of commanding a jump of metres; else carry on in wall time.
            # The samples around a freeze are left out below.
            gap = now - due
            if sync0 is not None and client.clock_offset(3, 0.5)[0] - sync0[0] > gap / 2:
                t0 += gap
            now = time.monotonic()
            freezes.append((now, gap))
            k = max(k, math.floor((now - t0) / period))     # the schedule goes on from here
            due = t0 + k * period
        t = now - t0
        if t > duration_s:
            break
        late_max = max(late_max, now - due)
        r = traj(t)
        client.send_setpoint(int(t * 1000), r.pos_ned_m, r.vel_ned_m_s, r.acc_ned_m_s2,
                             r.yaw_rad)
        sent += 1
        if bad_every and sent % bad_every == 0:     # (counted on sends, not slots: a freeze
            client.send_bad_setpoint(bad, int(t * 1000), r.pos_ned_m)   # skips slots)
            bad += 1
        k += 1
        if client.custom_mode != OFFBOARD_CUSTOM:
            raise ClientError(f"left OFFBOARD at t={t:.2f} s (custom_mode {client.custom_mode})")
    end = traj(duration_s)
    for _ in range(int(rate_hz)):               # hold the end point for a second, then HOLD
        client.send_setpoint(0, end.pos_ned_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), end.yaw_rad)
        client.pump(period)
    client.accept(CMD_SET_MODE, 1.0, 4.0, 3.0)
    samples = np.array(client.positions[n_pos0:], dtype=float)
    if sync0 is not None:
        sync1 = client.clock_offset()
        clock = (f"TIMESYNC (worst rtt {1e6 * max(sync0[1], sync1[1]):.0f} us, drift "
                 f"{1e6 * (sync1[0] - sync0[0]):+.0f} us over the flight)")
    else:
        least = float(np.min(samples[:, 0] - samples[:, 1]))
        sync0 = sync1 = (least, 0.0)
        clock = "least-delayed telemetry sample (no TIMESYNC)"
    recv = samples[:, 0]
    if not freezes:
        t_s = samples[:, 1] + (sync0[0] + sync1[0]) / 2 - t0
        keep = np.ones(len(samples), dtype=bool)
    else:
        # before the first freeze: the clock offset measured before the flight; after the last
        # one (and FREEZE_SETTLE_S for the vehicle to settle): the one measured after it
        first = freezes[0][0] - freezes[0][1]
        before, after = recv < first, recv > freezes[-1][0] + FREEZE_SETTLE_S
        t_s = np.where(before, samples[:, 1] + sync0[0] - t0_first,
                       samples[:, 1] + sync1[0] - t0)
        keep = before | after
        clock += (f"; {len(freezes)} freeze(s) of {max(f[1] for f in freezes):.2f} s max, "
                  f"{np.count_nonzero(~keep)} samples around them left out")
    sel = keep & (t_s >= 0.0) & (t_s <= duration_s)
    t_s = t_s[sel]
    ref = np.array([traj(float(t)).pos_ned_m for t in t_s]).reshape(-1, 3)
    return HelixResult(t_s, samples[sel, 2:5], ref, sent, late_max, start, duration_s, clock,
                       bad, len(freezes), sum(f[1] for f in freezes),
                       int(np.count_nonzero(~keep)))
