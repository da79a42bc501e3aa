"""The ``--mission`` path: upload the waypoints as MISSION_ITEM_INTs and fly AUTO.MISSION.

Waypoints are converted from local NED to latitude/longitude/relative altitude using one pair of
simultaneous GLOBAL_POSITION_INT and LOCAL_POSITION_NED samples (flat earth, fine for the few
hundred metres of a test flight). Each waypoint is preceded by a DO_CHANGE_SPEED with the leg's
average speed (as MAVSDK does). The error reported is the cross-track distance of the vehicle's
LOCAL_POSITION_NED to the straight legs.
"""

from __future__ import annotations

import math
import queue
import time
from typing import Any, NamedTuple, Protocol

from tools.fly import px4
from tools.fly.link import Link, LinkError, PosSample
from tools.fly.plan import Plan, Shape, YawMode, anchor, sample_points
from tools.fly.px4 import Cmd, Px4Mode
from tools.fly.runtime import Phase, PhaseClock, Progress
from tools.fly.tracking import ErrorStats, path_distance, stats

EARTH_RADIUS_M = 6378137.0
Vec3 = tuple[float, float, float]


class Commander(Protocol):
    """What a mission flight needs of ``tools.fly.commander.Commander`` (which calls it)."""

    link: Link
    phases: PhaseClock
    progress: Progress
    plan: Plan | None
    ground: Vec3
    shape: Shape
    yaw_mode: YawMode

    def position(self) -> Vec3: ...

    def check_link(self) -> None: ...


class Item(NamedTuple):
    """One MISSION_ITEM_INT (frame GLOBAL_RELATIVE_ALT_INT)."""

    command: Cmd
    params: tuple[float, float, float, float]
    lat_e7: int
    lon_e7: int
    alt_m: float


class GeoRef(NamedTuple):
    """A local NED point [m] and the same point in lat/lon [deg] and relative altitude [m]."""

    local_ned_m: Vec3
    lat_deg: float
    lon_deg: float
    rel_alt_m: float

    def to_global(self, p: Vec3) -> tuple[float, float, float]:
        dn, de, dd = (a - b for a, b in zip(p, self.local_ned_m, strict=True))
        lat = self.lat_deg + math.degrees(dn / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(de / (EARTH_RADIUS_M * math.cos(math.radians(
            self.lat_deg))))
        return lat, lon, self.rel_alt_m - dd


def build_items(points: tuple[tuple[float, Vec3], ...], ref: GeoRef, start: Vec3,
                acceptance_m: float = 0.5) -> list[Item]:
    """DO_CHANGE_SPEED + NAV_WAYPOINT per point (times [s] give the leg speeds)."""
    items: list[Item] = []
    prev_t, prev_p = None, start
    for t, p in points:
        if prev_t is not None and t > prev_t:
            speed = min(max(math.dist(prev_p, p) / (t - prev_t), 0.3), 15.0)
            items.append(Item(Cmd.DO_CHANGE_SPEED, (1.0, speed, -1.0, 0.0), 0, 0, 0.0))
        lat, lon, alt = ref.to_global(p)
        items.append(Item(Cmd.NAV_WAYPOINT, (0.0, acceptance_m, 0.0, math.nan),
                          round(lat * 1e7), round(lon * 1e7), alt))
        prev_t, prev_p = t, p
    return items


def upload(cmdr: Commander, items: list[Item], timeout_s: float = 1.5, retries: int = 5) -> None:
    """MISSION_COUNT, answer MISSION_REQUEST(_INT) per seq, expect MISSION_ACK accepted."""
    link = cmdr.link
    sysid, compid = link.target
    while not link.mission_rx.empty():
        link.mission_rx.get_nowait()
    link.send("mission_count_send", sysid, compid, len(items), 0)
    tries = 0
    while True:
        try:
            msg: Any = link.mission_rx.get(timeout=timeout_s)
        except queue.Empty:
            tries += 1
            if tries > retries:
                raise LinkError("mission upload: the vehicle stopped answering") from None
            link.send("mission_count_send", sysid, compid, len(items), 0)
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != 0:
                raise LinkError(f"mission upload refused (MAV_MISSION_RESULT {msg.type})")
            return
        seq = msg.seq
        if not 0 <= seq < len(items):
            continue
        it = items[seq]
        # PX4 (parse_mavlink_mission_item) takes items without a position only in
        # MAV_FRAME_MISSION
        frame = px4.FRAME_MISSION if it.command == Cmd.DO_CHANGE_SPEED \
            else px4.FRAME_GLOBAL_RELATIVE_ALT_INT
        link.send("mission_item_int_send", sysid, compid, seq, frame, int(it.command), 0, 1,
                  *it.params, it.lat_e7, it.lon_e7, it.alt_m, 0)


def _georef(cmdr: Commander) -> GeoRef:
    tel = cmdr.link.tel
    with tel.lock:
        gpi, lpn = tel.get("GLOBAL_POSITION_INT"), tel.get("LOCAL_POSITION_NED")
    if gpi is None or lpn is None:
        raise LinkError("mission needs GLOBAL_POSITION_INT and LOCAL_POSITION_NED")
    return GeoRef((lpn.x, lpn.y, lpn.z), gpi.lat / 1e7, gpi.lon / 1e7, gpi.relative_alt / 1000.0)


def fly_mission(cmdr: Commander) -> tuple[ErrorStats, dict[str, float]]:
    """Upload and fly the plan as a mission; returns cross-track error stats and extras."""
    link = cmdr.link
    hover = cmdr.position()
    plan = cmdr.plan = anchor(cmdr.shape, hover, cmdr.ground, cmdr.yaw_mode)
    points = sample_points(plan)
    with cmdr.phases.run(Phase.UPLOAD, f"uploading {len(points)} waypoints"):
        items = build_items(points, _georef(cmdr), hover)
        upload(cmdr, items)
    last_seq = len(items) - 1
    polyline = [hover, *(p for _, p in points)]
    final = points[-1][1]
    budget = 3.0 * plan.duration_s + 30.0
    with cmdr.phases.run(Phase.MISSION, f"flying {len(items)} mission items in AUTO.MISSION"):
        samples: list[PosSample] = []
        with link.tel.lock:
            link.tel.reached.clear()
            link.tel.recording = samples
        link.set_mode(Px4Mode.MISSION)
        t0 = time.monotonic()
        max_err = 0.0
        while True:
            cmdr.check_link()
            t = time.monotonic() - t0
            pos = cmdr.position()
            err = path_distance(pos, polyline)
            max_err = max(max_err, err)
            cmdr.progress.update(f"{plan.label} (mission)", t, plan.duration_s, err, max_err)
            near = math.dist(pos, final) < 0.6
            current = link.tel.get("MISSION_CURRENT")
            done_seq = last_seq in link.tel.reached or (
                current is not None and current.seq >= last_seq and near)
            if done_seq and near:
                break
            if link.tel.mode is not Px4Mode.MISSION and t > 3.0:
                raise LinkError(f"vehicle left AUTO.MISSION (now {link.mode_name()})")
            if t > budget:
                raise LinkError(f"mission not finished after {budget:.0f} s")
            time.sleep(0.05)
        cmdr.progress.finish()
        with link.tel.lock:
            link.tel.recording = None
    errs = [path_distance(s.pos_ned_m, polyline) for s in samples]
    ts = [s.t_rx_s - t0 for s in samples]
    return stats(ts, errs, "receipt"), {"waypoints": float(len(points)),
                                        "mission_items": float(len(items)),
                                        "mission_s": time.monotonic() - t0}
