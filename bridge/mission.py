"""Mission protocol (upload, download, clear, set-current) and the stored mission.

Upload: MISSION_COUNT -> vehicle requests each item with MISSION_REQUEST_INT (re-requested after
``ITEM_TIMEOUT_S``, ``RETRIES`` times) -> MISSION_ITEM_INT -> MISSION_ACK. Download:
MISSION_REQUEST_LIST -> MISSION_COUNT -> items on request. Only mission_type 0 (the mission)
is flown; mission_type 2 (the geofence) is stored for bridge.geofence; rally plans are answered
as empty / unsupported.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.topics import Outbox

ITEM_TIMEOUT_S = 0.25
RETRIES = 5
MAX_ITEMS = 500

# MAV_MISSION_RESULT
ACCEPTED = mav.MAV_MISSION_ACCEPTED
ERROR = mav.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = mav.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = mav.MAV_MISSION_UNSUPPORTED
NO_SPACE = mav.MAV_MISSION_NO_SPACE
INVALID = mav.MAV_MISSION_INVALID
INVALID_SEQUENCE = mav.MAV_MISSION_INVALID_SEQUENCE
OPERATION_CANCELLED = mav.MAV_MISSION_OPERATION_CANCELLED
MISSION_TYPE_MISSION = mav.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_ALL = mav.MAV_MISSION_TYPE_ALL
MISSION_TYPE_FENCE = mav.MAV_MISSION_TYPE_FENCE
FENCE_COMMANDS = frozenset({
    mav.MAV_CMD_NAV_FENCE_RETURN_POINT, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
GLOBAL_FRAMES = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})

NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mav.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TIME = mav.MAV_CMD_NAV_LOITER_TIME
NAV_RTL = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = mav.MAV_CMD_NAV_LAND
NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND,
                          NAV_TAKEOFF})
SUPPORTED_COMMANDS = NAV_COMMANDS | {
    DO_CHANGE_SPEED, mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, mav.MAV_CMD_IMAGE_START_CAPTURE,
    mav.MAV_CMD_VIDEO_START_CAPTURE, mav.MAV_CMD_VIDEO_STOP_CAPTURE,
    mav.MAV_CMD_SET_CAMERA_MODE, mav.MAV_CMD_DO_MOUNT_CONTROL, mav.MAV_CMD_DO_SET_ROI_LOCATION,
    mav.MAV_CMD_DO_SET_ROI_NONE, mav.MAV_CMD_DO_LAND_START, mav.MAV_CMD_DO_SET_ROI,
    mav.MAV_CMD_CONDITION_DELAY, mav.MAV_CMD_SET_GUIDED_SUBMODE_STANDARD}
FRAMES = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_MISSION,
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_INT,
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})

# MISSION_STATE
STATE_NO_MISSION = mav.MISSION_STATE_NO_MISSION
STATE_NOT_STARTED = mav.MISSION_STATE_NOT_STARTED
STATE_ACTIVE = mav.MISSION_STATE_ACTIVE
STATE_PAUSED = mav.MISSION_STATE_PAUSED
STATE_COMPLETE = mav.MISSION_STATE_COMPLETE


class MissionItem(NamedTuple):
    """One stored item, in MISSION_ITEM_INT units (x/y degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


class Upload(NamedTuple):
    n_items: int               # (not "count": that would shadow tuple.count)
    items: tuple[MissionItem, ...]
    peer: tuple[int, int]
    link: int
    last_request_t: float
    retries: int
    mission_type: int = MISSION_TYPE_MISSION


def item_from_msg(msg: Any, seq: int) -> MissionItem | int:
    """A MissionItem from MISSION_ITEM_INT / MISSION_ITEM, or a MAV_MISSION_RESULT error."""
    ps = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    frame, command = int(msg.frame), int(msg.command)
    if int(getattr(msg, "mission_type", 0)) == MISSION_TYPE_FENCE:
        return _fence_item(msg, seq, ps)
    if frame not in FRAMES:
        return UNSUPPORTED_FRAME
    if command not in SUPPORTED_COMMANDS:
        return UNSUPPORTED
    z = float(msg.z)
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:
        fx, fy = float(msg.x), float(msg.y)
        if not (math.isfinite(fx) and math.isfinite(fy)):
            return INVALID
        scale = 1e7 if frame in (0, 3, 5, 6) else 1e4
        x, y = round(fx * scale), round(fy * scale)
    if command in NAV_COMMANDS and command != NAV_RTL:
        if not math.isfinite(z) or abs(z) > 1e5:
            return INVALID
        if frame in (0, 3, 5, 6) and command != NAV_TAKEOFF and not (
                abs(x) <= 900_000_000 and abs(y) <= 1_800_000_000 and (x or y)):
            return INVALID
    if command == NAV_LOITER_TIME and not (math.isfinite(ps[0]) and 0 <= ps[0] <= 3600):
        return INVALID
    return MissionItem(seq, frame, command, int(msg.autocontinue), ps, x, y, z)


def _fence_item(msg: Any, seq: int, ps: tuple[float, float, float, float]
                ) -> MissionItem | int:
    """A geofence vertex/circle (global frames only, as PX4's mission_fence_point)."""
    frame, command = int(msg.frame), int(msg.command)
    if frame not in GLOBAL_FRAMES:
        return UNSUPPORTED_FRAME
    if command not in FENCE_COMMANDS:
        return UNSUPPORTED
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    elif math.isfinite(msg.x) and math.isfinite(msg.y):
        x, y = round(float(msg.x) * 1e7), round(float(msg.y) * 1e7)
    else:
        return INVALID
    if not (abs(x) <= 900_000_000 and abs(y) <= 1_800_000_000):
        return INVALID
    return MissionItem(seq, frame, command, int(msg.autocontinue), ps, x, y, float(msg.z))


def _accept_all(items: tuple[MissionItem, ...]) -> int:
    return ACCEPTED


def _never() -> bool:
    return False


def _nothing() -> None:
    return None


class _Sink:
    """What the mission protocol needs from the vehicle: an outbox, counters and a clock."""

    def __init__(self, outbox: Outbox, stats: Counter[str], clock: Callable[[], float]) -> None:
        self.outbox = outbox
        self.stats = stats
        self.clock = clock

    @property
    def t(self) -> float:
        return self.clock()

    def send(self, msg: Any, link: int | None) -> None:
        self.outbox.send(msg, link)

    def statustext(self, severity: int, text: str) -> None:
        self.outbox.statustext(severity, text)


class MissionProtocol:
    """Mission storage and transfer for one vehicle (the executor is ``bridge.navigator``).

    ``active()`` tells whether the vehicle flies the mission now (MISSION_CURRENT state);
    ``on_change()`` is called when the mission or its current item changes.
    """

    def __init__(self, outbox: Outbox, stats: Counter[str], clock: Callable[[], float]) -> None:
        self.v = _Sink(outbox, stats, clock)
        self.active: Callable[[], bool] = _never
        self.on_change: Callable[[], None] = _nothing
        self.items: tuple[MissionItem, ...] = ()
        self.fence: tuple[MissionItem, ...] = ()     # mission_type FENCE (bridge.geofence)
        self.on_fence: Callable[[tuple[MissionItem, ...]], int] = _accept_all
        self.current = 0
        self.done = False
        self.reached: int = -1
        self.upload: Upload | None = None

    @property
    def valid(self) -> bool:
        return any(it.is_nav for it in self.items)

    def state(self) -> int:
        if not self.items:
            return STATE_NO_MISSION
        if self.done:
            return STATE_COMPLETE
        return STATE_ACTIVE if self.active() else STATE_NOT_STARTED

    def current_msg(self) -> Any:
        return mav.MAVLink_mission_current_message(self.current, len(self.items), self.state(),
                                                   0)

    def set_current(self, seq: int) -> None:
        self.current = seq
        self.done = False
        self.v.send(self.current_msg(), None)
        self.on_change()

    def reach(self, seq: int) -> None:
        self.reached = seq
        self.v.send(mav.MAVLink_mission_item_reached_message(seq), None)

    def advance(self) -> bool:
        """Go to the next item; False when the mission is over."""
        if self.current + 1 >= len(self.items):
            self.done = True
            self.v.send(self.current_msg(), None)
            return False
        self.current += 1
        self.v.send(self.current_msg(), None)
        return True

    # ---------------------------------------------------------------- protocol
    def _ack(self, msg: Any, link: int, result: int, mission_type: int = 0) -> None:
        self.v.send(mav.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    result, mission_type), link)

    def _request(self, up: Upload) -> None:
        seq = len(up.items)
        self.v.send(mav.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], seq,
                                                            up.mission_type), up.link)

    def _list(self, mission_type: int) -> tuple[MissionItem, ...]:
        return self.fence if mission_type == MISSION_TYPE_FENCE else self.items

    def on_count(self, msg: Any, link: int) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE):
            self._ack(msg, link, ACCEPTED if msg.count == 0 else UNSUPPORTED, mtype)
            return
        count = int(msg.count)
        if count > MAX_ITEMS:
            self.v.stats["bad_input"] += 1
            self._ack(msg, link, NO_SPACE, mtype)
            return
        if count == 0:
            self._ack(msg, link, self._store_type((), mtype), mtype)
            return
        up = Upload(count, (), (msg.get_srcSystem(), msg.get_srcComponent()), link, self.v.t, 0,
                    mtype)
        self.upload = up
        self._request(up)

    def on_item(self, msg: Any, link: int) -> None:
        up = self.upload
        if up is None or int(getattr(msg, "mission_type", 0)) != up.mission_type:
            self.v.stats["mission_unexpected_item"] += 1
            return
        seq = int(msg.seq)
        if seq != len(up.items):
            if seq < len(up.items):              # a duplicate: ask again for the one we need
                self._request(up)
                return
            self.v.stats["bad_input"] += 1
            self.upload = None
            self._ack(msg, link, INVALID_SEQUENCE, up.mission_type)
            return
        item = item_from_msg(msg, seq)
        if isinstance(item, int):
            self.v.stats["bad_input"] += 1
            self.v.stats["mission_item_refused"] += 1
            self.upload = None
            self._ack(msg, link, item, up.mission_type)
            return
        items = (*up.items, item)
        if len(items) == up.n_items:
            self.upload = None
            result = self._store_type(items, up.mission_type)
            self._ack(msg, link, result, up.mission_type)
            if result == ACCEPTED and up.mission_type == MISSION_TYPE_MISSION:
                self.v.statustext(6, f"Mission uploaded: {len(items)} items")
            return
        self.upload = up._replace(items=items, last_request_t=self.v.t, retries=0)
        self._request(self.upload)

    def _store_type(self, items: tuple[MissionItem, ...], mission_type: int) -> int:
        """Store an uploaded plan of ``mission_type``; the MAV_MISSION_RESULT to answer."""
        if mission_type != MISSION_TYPE_FENCE:
            self._store(items)
            return ACCEPTED
        result = self.on_fence(items)
        if result == ACCEPTED:
            self.fence = items
        return result

    def _store(self, items: tuple[MissionItem, ...]) -> None:
        self.items = items
        self.current = 0
        self.done = False
        self.reached = -1
        self.v.send(self.current_msg(), None)
        self.on_change()

    def on_request_list(self, msg: Any, link: int) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        count = len(self._list(mtype)) if mtype in (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE) \
            else 0
        self.v.send(mav.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                      msg.get_srcComponent(), count, mtype),
                    link)

    def on_request(self, msg: Any, link: int) -> None:
        seq = int(msg.seq)
        mtype = int(getattr(msg, "mission_type", 0))
        plan = self._list(mtype)
        if mtype not in (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE) or not 0 <= seq < len(plan):
            self.v.stats["bad_input"] += 1
            self._ack(msg, link, INVALID_SEQUENCE, mtype)
            return
        it = plan[seq]
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        current = int(seq == self.current and mtype == MISSION_TYPE_MISSION)
        if msg.get_type() == "MISSION_REQUEST":
            scale = 1e-7 if it.frame in (0, 3, 5, 6) else 1e-4
            out = mav.MAVLink_mission_item_message(
                src[0], src[1], seq, it.frame, it.command, current,
                it.autocontinue, *it.params, it.x * scale, it.y * scale, it.z, mtype)
        else:
            out = mav.MAVLink_mission_item_int_message(
                src[0], src[1], seq, it.frame, it.command, current,
                it.autocontinue, *it.params, it.x, it.y, it.z, mtype)
        self.v.send(out, link)

    def on_clear_all(self, msg: Any, link: int) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype in (MISSION_TYPE_MISSION, MISSION_TYPE_ALL):
            self.upload = None
            self._store(())
        if mtype in (MISSION_TYPE_FENCE, MISSION_TYPE_ALL):
            self.upload = None
            self._store_type((), MISSION_TYPE_FENCE)
        self._ack(msg, link, ACCEPTED, mtype)

    def on_set_current(self, msg: Any, link: int) -> None:
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            self.v.stats["bad_input"] += 1
            return
        self.set_current(seq)

    def on_ack(self, msg: Any, link: int) -> None:
        pass                                     # end of a download; nothing to do

    def tick(self, t: float) -> None:
        """Re-request a missing upload item; give up after RETRIES."""
        up = self.upload
        if up is None or t - up.last_request_t < ITEM_TIMEOUT_S:
            return
        if up.retries >= RETRIES:
            self.upload = None
            self.v.send(mav.MAVLink_mission_ack_message(up.peer[0], up.peer[1],
                                                        OPERATION_CANCELLED, up.mission_type),
                        up.link)
            return
        self.upload = up._replace(last_request_t=t, retries=up.retries + 1)
        self._request(self.upload)
