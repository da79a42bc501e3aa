"""Mission protocol (upload, download, clear, set-current) for the mission, fence and rally plans,
as PX4's MavlinkMissionManager (mavlink_mission.cpp).

Upload: MISSION_COUNT -> MISSION_REQUEST_INT for each item, re-requested every
``RETRY_TIMEOUT_S`` until ``PROTOCOL_TIMEOUT_S`` without an answer ("Operation timeout") ->
MISSION_ITEM(_INT) -> MISSION_ACK. An item out of sequence is ignored; a repeated
MISSION_COUNT before the first item re-requests it, after it is refused "Busy". Download:
MISSION_REQUEST_LIST -> MISSION_COUNT -> items on request. Fence and rally plans are stored and
served, not enforced. The executor of the mission is ``bridge.navigator``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.mission_items import (
    DO_CHANGE_SPEED,
    GLOBAL_FRAMES,
    NAV_LAND,
    NAV_RTL,
    NAV_TAKEOFF,
    MissionItem,
    item_from_msg,
)
from bridge.topics import Outbox

__all__ = ["DO_CHANGE_SPEED", "NAV_LAND", "NAV_RTL", "NAV_TAKEOFF", "MissionItem",
           "MissionProtocol", "item_from_msg"]

RETRY_TIMEOUT_S = 0.25             # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
PROTOCOL_TIMEOUT_S = 5.0           # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
MAX_ITEMS = 500
MISSION = mav.MAV_MISSION_TYPE_MISSION
TYPES = (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY)
MISSION_PLANNER = 190              # MAV_COMP_ID_MISSIONPLANNER

# MAV_MISSION_RESULT
ACCEPTED = mav.MAV_MISSION_ACCEPTED
ERROR = mav.MAV_MISSION_ERROR
NO_SPACE = mav.MAV_MISSION_NO_SPACE
INVALID_SEQUENCE = mav.MAV_MISSION_INVALID_SEQUENCE
MISSION_TYPE_ALL = mav.MAV_MISSION_TYPE_ALL

STATE_NO_MISSION = mav.MISSION_STATE_NO_MISSION
STATE_NOT_STARTED = mav.MISSION_STATE_NOT_STARTED
STATE_ACTIVE = mav.MISSION_STATE_ACTIVE
STATE_PAUSED = mav.MISSION_STATE_PAUSED
STATE_COMPLETE = mav.MISSION_STATE_COMPLETE


class Upload(NamedTuple):
    mission_type: int
    n_items: int
    items: tuple[MissionItem, ...]
    peer: tuple[int, int]
    link: int
    last_recv_t: float
    last_request_t: float


def _never() -> bool:
    return False


def _nothing() -> None:
    return None


def _accept_all(items: tuple[MissionItem, ...]) -> int:
    return ACCEPTED


def _mtype(msg: Any) -> int:
    return int(getattr(msg, "mission_type", MISSION))


class MissionProtocol:
    """Plans and their transfer for one vehicle.

    ``active()`` tells whether the vehicle flies the mission now (MISSION_CURRENT state);
    ``on_change()`` is called when the mission or its current item changes.
    """

    def __init__(self, outbox: Outbox, stats: Counter[str], clock: Callable[[], float],
                 ids: tuple[int, int] = (1, 1)) -> None:
        self.out = outbox
        self.stats = stats
        self.clock = clock
        self.sysid, self.compid = ids
        self.active: Callable[[], bool] = _never
        self.on_change: Callable[[], None] = _nothing
        # a new geofence plan is checked and taken by its user (bridge.safety): the result
        self.on_fence: Callable[[tuple[MissionItem, ...]], int] = _accept_all
        self.plans: dict[int, tuple[MissionItem, ...]] = dict.fromkeys(TYPES, ())
        self.current = 0
        self.done = False
        self.reached: int = -1
        self.upload: Upload | None = None
        self.last_done: tuple[int, int] | None = None     # (type, count) of the last upload

    @property
    def items(self) -> tuple[MissionItem, ...]:
        return self.plans[MISSION]

    @property
    def fence(self) -> tuple[MissionItem, ...]:
        return self.plans[mav.MAV_MISSION_TYPE_FENCE]

    @property
    def valid(self) -> bool:
        return any(it.is_nav for it in self.items)

    def for_us(self, msg: Any) -> bool:
        """PX4 CHECK_SYSID_COMPID_MISSION: our system; our component, the mission planner's
        or all."""
        return int(msg.target_system) == self.sysid and int(msg.target_component) in (
            self.compid, MISSION_PLANNER, 0)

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
        self.out.send(self.current_msg(), None)
        self.on_change()

    def reach(self, seq: int) -> None:
        self.reached = seq
        self.out.send(mav.MAVLink_mission_item_reached_message(seq), None)

    def advance(self) -> bool:
        """Go to the next item; False when the mission is over."""
        if self.current + 1 >= len(self.items):
            self.done = True
            self.out.send(self.current_msg(), None)
            return False
        self.current += 1
        self.out.send(self.current_msg(), None)
        return True

    def jump(self, seq: int) -> None:
        """DO_JUMP: continue at item ``seq``."""
        self.current = seq
        self.out.send(self.current_msg(), None)

    # ---------------------------------------------------------------- protocol
    def _ack(self, peer: tuple[int, int], link: int, result: int, mission_type: int) -> None:
        self.out.send(mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type),
                      link)

    def _request(self, up: Upload) -> None:
        self.out.send(mav.MAVLink_mission_request_int_message(
            up.peer[0], up.peer[1], len(up.items), up.mission_type), up.link)

    @staticmethod
    def _peer(msg: Any) -> tuple[int, int]:
        return (msg.get_srcSystem(), msg.get_srcComponent())

    def on_count(self, msg: Any, link: int) -> None:
        """handle_mission_count: start an upload (0 clears), or re-request item 0 when the
        count comes again before it; a count in the middle of an upload is refused."""
        mtype, count, peer = _mtype(msg), int(msg.count), self._peer(msg)
        up = self.upload
        if up is not None:
            if not up.items:
                self.upload = up._replace(last_recv_t=self.clock())
                self._request(self.upload)
                return
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "WPM: REJ. CMD: Busy")
            self._ack(peer, link, ERROR, mtype)
            return
        if mtype not in TYPES:
            self._ack(peer, link, mav.MAV_MISSION_INVALID, mtype)
            return
        if count > MAX_ITEMS:
            self.stats["bad_input"] += 1
            self._ack(peer, link, NO_SPACE, mtype)
            return
        if count == 0:
            self._ack(peer, link, self._store(mtype, ()), mtype)
            return
        t = self.clock()
        self.upload = Upload(mtype, count, (), peer, link, t, t)
        self._request(self.upload)

    def on_item(self, msg: Any, link: int) -> None:
        """handle_mission_item_both: the expected item is stored and the next requested;
        others are ignored (or, after the upload, the last one ACK'd again)."""
        up, seq, mtype, peer = self.upload, int(msg.seq), _mtype(msg), self._peer(msg)
        if up is None:
            if self.last_done is not None and self.last_done == (mtype, seq + 1):
                self._ack(peer, link, ACCEPTED, mtype)         # our ACK was lost
            else:
                self.stats["mission_unexpected_item"] += 1
                self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: No transfer")
                self._ack(peer, link, ERROR, mtype)
            return
        if mtype != up.mission_type:
            self._ack(peer, link, ERROR, mtype)
            return
        if seq != len(up.items):
            self.stats["mission_item_out_of_sequence"] += 1
            return
        item = item_from_msg(msg, seq, mtype)
        if isinstance(item, int):
            self.stats["bad_input"] += 1
            self.stats["mission_item_refused"] += 1
            self.upload = None
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: Invalid item")
            self._ack(peer, link, item, mtype)
            return
        items = (*up.items, item)
        t = self.clock()
        if len(items) == up.n_items:
            self.upload = None
            self.last_done = (mtype, up.n_items)
            result = self._store(mtype, items)
            self._ack(peer, link, result, mtype)
            if mtype == MISSION:
                self.out.statustext(mav.MAV_SEVERITY_INFO, f"Mission uploaded: {len(items)} items")
            return
        self.upload = up._replace(items=items, last_recv_t=t, last_request_t=t)
        self._request(self.upload)

    def _store(self, mtype: int, items: tuple[MissionItem, ...]) -> int:
        """Store an uploaded plan; the MAV_MISSION_RESULT to answer (a fence its user may
        refuse)."""
        if mtype == mav.MAV_MISSION_TYPE_FENCE:
            result = self.on_fence(items)
            if result != ACCEPTED:
                return result
        self.plans[mtype] = items
        if mtype != MISSION:
            return ACCEPTED
        self.current = 0
        self.done = False
        self.reached = -1
        self.out.send(self.current_msg(), None)
        self.on_change()
        return ACCEPTED

    def on_request_list(self, msg: Any, link: int) -> None:
        mtype = _mtype(msg)
        count = len(self.plans.get(mtype, ()))
        self.out.send(mav.MAVLink_mission_count_message(msg.get_srcSystem(),
                                                        msg.get_srcComponent(), count, mtype),
                      link)

    def on_request(self, msg: Any, link: int) -> None:
        seq, mtype = int(msg.seq), _mtype(msg)
        plan = self.plans.get(mtype, ())
        if not 0 <= seq < len(plan):
            self.stats["bad_input"] += 1
            self._ack(self._peer(msg), link, INVALID_SEQUENCE, mtype)
            return
        it = plan[seq]
        src = self._peer(msg)
        current = int(mtype == MISSION and seq == self.current)
        if msg.get_type() == "MISSION_REQUEST":
            scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1.0
            out = mav.MAVLink_mission_item_message(
                src[0], src[1], seq, it.frame, it.command, current, it.autocontinue,
                *it.params, it.x * scale, it.y * scale, it.z, mtype)
        else:
            out = mav.MAVLink_mission_item_int_message(
                src[0], src[1], seq, it.frame, it.command, current, it.autocontinue,
                *it.params, it.x, it.y, it.z, mtype)
        self.out.send(out, link)

    def on_clear_all(self, msg: Any, link: int) -> None:
        mtype = _mtype(msg)
        if self.upload is not None:
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "WPM: IGN CLEAR CMD: Busy")
            return
        for t in TYPES:
            if mtype in (t, MISSION_TYPE_ALL):
                self._store(t, ())
        self._ack(self._peer(msg), link, ACCEPTED, mtype)

    def on_set_current(self, msg: Any, link: int) -> None:
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            self.stats["bad_input"] += 1
            return
        self.set_current(seq)

    def on_ack(self, msg: Any, link: int) -> None:
        pass                                     # end of a download; nothing to do

    def tick(self, t: float) -> None:
        """Re-request the awaited item every RETRY_TIMEOUT_S; give up after
        PROTOCOL_TIMEOUT_S without an answer (MavlinkMissionManager::send)."""
        up = self.upload
        if up is None:
            return
        if t - up.last_recv_t > PROTOCOL_TIMEOUT_S:
            self.upload = None
            self.stats["mission_timeout"] += 1
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Operation timeout")
            return
        if t - up.last_request_t >= RETRY_TIMEOUT_S:
            self.upload = up._replace(last_request_t=t)
            self._request(self.upload)
