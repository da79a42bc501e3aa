"""The navigator: setpoints of the auto modes (PX4 navigator: takeoff, loiter, land, RTL, mission).

    VehicleStatus + estimate + mission  ->  TrajectorySetpoint (None = rotors idle)

HOLD flies the position where it was entered (or a DO_REPOSITION line). TAKEOFF climbs on a
line to MIS_TAKEOFF_ALT (or the commanded altitude). LAND descends at MPC_LAND_SPEED. RTL
(PX4-like): climb to max(RTL_RETURN_ALT, current altitude) above home, fly home at
MPC_XY_CRUISE, descend at MPC_Z_V_AUTO_DN to 2 m, land at MPC_LAND_SPEED. MISSION: fly each
navigation item on a straight segment; an item is reached when the segment is done and the
vehicle is within its acceptance radius (param2, else NAV_ACC_RAD), after its hold time
(param1); started on the ground, the vehicle first climbs vertically (PX4's implicit takeoff).

The navigator owns only its own state; it asks the commander for a mode change (takeoff done,
mission RTL item) through ``switch_mode``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from enum import Enum

from pymavlink.dialects.v20 import common as mav

from bridge.geo import to_ned
from bridge.guidance import Segment, line
from bridge.mission import MissionProtocol
from bridge.mission_items import (
    AMSL_FRAMES,
    DO_CHANGE_SPEED,
    DO_JUMP,
    LAND_COMMANDS,
    NAV_DELAY,
    NAV_RTL,
    NAV_WAYPOINT,
    TAKEOFF_COMMANDS,
    MissionItem,
)
from bridge.modes import FlightMode
from bridge.params import ParamStore
from bridge.topics import Outbox, VehicleSetup, VehicleStatus
from flightcore.stages import Estimate, PositionTarget

LAND_START_M = 2.0              # RTL: final landing phase starts this high above home [m]
TAKEOFF_DONE_M = 0.15           # takeoff complete within this of the target altitude [m]
MAX_TAKEOFF_CLIMB_M = 1000.0    # a takeoff altitude further above is refused as bad input [m]


class Phase(Enum):
    """Sub-steps of the auto modes that have several."""

    NONE = "none"
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LAND = "land"


def _no_switch(mode: FlightMode, hold: PositionTarget | None) -> None:
    return None


class Navigator:
    """Auto-mode setpoints for one vehicle.

    Parameters
    ----------
    setup : VehicleSetup
        The vehicle (its home origin).
    params : ParamStore
        The parameter table (MPC_*, RTL_*, MIS_*, NAV_* read at use).
    mission : MissionProtocol
        The stored mission (executed here, stored and transferred there).
    outbox : Outbox
        Where its STATUSTEXTs go.
    status, estimate, clock : callables
        The commander's current VehicleStatus, the current estimate, vehicle time [s].
    """

    def __init__(self, setup: VehicleSetup, params: ParamStore, mission: MissionProtocol,
                 outbox: Outbox, *, status: Callable[[], VehicleStatus],
                 estimate: Callable[[], Estimate], clock: Callable[[], float]) -> None:
        self.setup = setup
        self.params = params
        self.mission = mission
        self.out = outbox
        self.status = status
        self.estimate = estimate
        self.clock = clock
        self.switch_mode: Callable[[FlightMode, PositionTarget | None], None] = _no_switch
        self.mode = FlightMode.HOLD
        self.segment: Segment | None = None
        self.phase = Phase.NONE
        self.hold: PositionTarget | None = None
        self.held_yaw = 0.0
        self.takeoff_alt_rel_m = 2.5
        self.hold_until: float | None = None
        self.jumps: dict[int, int] = {}         # DO_JUMP item -> jumps done

    def param(self, name: str) -> float:
        return self.params.get(name)

    # ------------------------------------------------------------------ events
    def on_mode(self, mode: FlightMode, hold: PositionTarget | None) -> None:
        """The commander entered ``mode``: forget the previous mode's setpoints."""
        self.mode = mode
        self.segment = None
        self.phase = Phase.NONE
        self.hold = hold
        self.held_yaw = self.estimate().euler_rad[2]
        if mode is FlightMode.MISSION:
            m = self.mission
            if m.done:
                m.current = 0
                m.done = False
            self.mission_restart()

    def on_armed(self) -> None:
        """Armed: a takeoff commanded while disarmed starts now, from here; a mission anew."""
        if self.mode is FlightMode.TAKEOFF and self.segment is not None:
            self.segment = replace(self.segment, start=self.estimate().pos_ned_m,
                                   t0_s=self.clock())
        elif self.mode is FlightMode.MISSION:
            self.mission_restart()

    def _jump(self, it: MissionItem) -> bool:
        """DO_JUMP as PX4's mission: to item param1 while fewer than param2 jumps were done
        (param2 < 0: always). True when it jumped."""
        target, repeat = it.params[0], it.params[1]
        if not (math.isfinite(target) and math.isfinite(repeat)):
            return False
        done = self.jumps.get(it.seq, 0)
        if not 0 <= int(target) < len(self.mission.items) or (0 <= repeat <= done):
            return False
        self.jumps[it.seq] = done + 1
        self.mission.jump(int(target))
        return True

    def mission_restart(self) -> None:
        """Forget the active segment (new mission, new current item)."""
        if self.mission.current == 0:
            self.jumps.clear()
        if self.mode is FlightMode.MISSION:
            self.segment = None
            self.phase = Phase.NONE
            self.hold_until = None

    @property
    def landing(self) -> bool:
        """In a landing descent (LAND, or RTL's last phase)."""
        return self.mode is FlightMode.LAND or (self.mode is FlightMode.RTL
                                                and self.phase is Phase.LAND)

    # ------------------------------------------------------------------ commands
    def takeoff(self, alt_amsl: float | None, lat: float | None, lon: float | None,
                yaw: float | None) -> str | None:
        """NAV_TAKEOFF to ``alt_amsl`` as PX4's Takeoff::set_takeoff_position (navigator).

        The altitude is at least MIS_TAKEOFF_ALT above the current one (a lower or missing
        one is raised to it, announced "Using minimum takeoff altitude"), and never below
        the current altitude (no descent). None when started, else why not.
        """
        origin = self.setup.home
        est = self.estimate()
        p = est.pos_ned_m
        here_amsl = origin.alt_m - p[2]
        min_amsl = here_amsl + self.param("MIS_TAKEOFF_ALT")
        if alt_amsl is None:
            target = min_amsl
            self.out.statustext(mav.MAV_SEVERITY_INFO, f"Using minimum takeoff altitude: "
                                f"{self.param('MIS_TAKEOFF_ALT'):.2f} m")
        else:
            if alt_amsl - here_amsl > MAX_TAKEOFF_CLIMB_M:
                return "altitude"
            target = alt_amsl
            if target < min_amsl - 0.1:
                self.out.statustext(mav.MAV_SEVERITY_CRITICAL, f"Using minimum takeoff "
                                    f"altitude: {self.param('MIS_TAKEOFF_ALT'):.2f} m")
            target = max(target, min_amsl)
        if target < here_amsl:
            target = here_amsl
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Already higher than takeoff altitude")
        goal = (p[0], p[1], origin.alt_m - target)
        if lat is not None and lon is not None:
            n, e, _ = to_ned(origin, lat, lon, origin.alt_m)
            if math.hypot(n - p[0], e - p[1]) < 50.0:
                goal = (n, e, goal[2])
        self.switch_mode(FlightMode.TAKEOFF, None)
        self.takeoff_alt_rel_m = self.status().home_ned_m[2] - goal[2]
        self.segment = line(p, goal, self.clock(), speed_xy=1.0,
                            speed_up=self.param("MPC_TKO_SPEED"),
                            speed_down=self.param("MPC_Z_V_AUTO_DN"), acc_m_s2=2.0,
                            yaw_rad=est.euler_rad[2] if yaw is None else yaw)
        return None

    def goto(self, goal: tuple[float, float, float], yaw: float | None, speed: float | None
             ) -> None:
        """DO_REPOSITION: fly to ``goal`` (NED) in HOLD."""
        est = self.estimate()
        self.switch_mode(FlightMode.HOLD, None)
        sp = self.param("MPC_XY_CRUISE") if speed is None else speed
        self.segment = line(est.pos_ned_m, goal, self.clock(), speed_xy=sp,
                            speed_up=self.param("MPC_Z_V_AUTO_UP"),
                            speed_down=self.param("MPC_Z_V_AUTO_DN"),
                            acc_m_s2=self.param("MPC_ACC_HOR"),
                            yaw_rad=est.euler_rad[2] if yaw is None else yaw)

    # ------------------------------------------------------------------ setpoints
    def target(self, est: Estimate, t: float) -> PositionTarget | None:
        """The setpoint of the current auto mode (None = rotors at idle / stopped)."""
        status = self.status()
        on_ground = status.on_ground
        mode = status.mode
        if mode in (FlightMode.HOLD, FlightMode.POSCTL):
            if on_ground:
                return None
            if self.segment is not None:
                return self.segment.sample(t)
            if self.hold is None:
                self.hold = _hold_here(est)
            return self.hold
        if mode is FlightMode.TAKEOFF:
            seg = self.segment
            if seg is None:
                return None
            if seg.done(t) and abs(est.pos_ned_m[2] - seg.end[2]) < TAKEOFF_DONE_M:
                self.out.statustext(mav.MAV_SEVERITY_INFO, "Takeoff complete")
                self.switch_mode(FlightMode.HOLD, seg.sample(t))
                return self.hold
            return seg.sample(t)
        if mode is FlightMode.LAND:
            if on_ground:
                return None
            if self.segment is None:
                p = est.pos_ned_m
                self.segment = Segment(p, (p[0], p[1], 0.5), self.param("MPC_LAND_SPEED"), 1.0,
                                       t, est.euler_rad[2])
            return self.segment.sample(t)
        if mode is FlightMode.RTL:
            return self._rtl(status, est, t)
        if mode is FlightMode.MISSION:
            return self._mission(status, est, t)
        return None

    def _line(self, start: tuple[float, float, float], end: tuple[float, float, float],
              t: float, yaw: float | None, speed_up: float | None = None) -> Segment:
        return line(start, end, t, speed_xy=self.param("MPC_XY_CRUISE"),
                    speed_up=self.param("MPC_Z_V_AUTO_UP") if speed_up is None else speed_up,
                    speed_down=self.param("MPC_Z_V_AUTO_DN"),
                    acc_m_s2=self.param("MPC_ACC_HOR"), yaw_rad=yaw)

    def _rtl(self, status: VehicleStatus, est: Estimate, t: float) -> PositionTarget | None:
        if status.on_ground:
            return None
        home = status.home_ned_m
        if self.phase is Phase.NONE or self.segment is None:
            alt = max(self.param("RTL_RETURN_ALT"), home[2] - est.pos_ned_m[2])
            p = est.pos_ned_m
            self.segment = self._line(p, (p[0], p[1], home[2] - alt), t, est.euler_rad[2],
                                      self.param("MPC_Z_V_AUTO_UP"))
            self.phase = Phase.CLIMB
        seg = self.segment
        if seg.done(t):
            end = seg.end
            if self.phase is Phase.CLIMB:
                self.segment = self._line(end, (home[0], home[1], end[2]), t, seg.yaw_rad)
                self.phase = Phase.RETURN
            elif self.phase is Phase.RETURN:
                low = home[2] - LAND_START_M
                self.segment = self._line(end, (home[0], home[1], max(end[2], low)), t,
                                          seg.yaw_rad)
                self.phase = Phase.DESCEND
            elif self.phase is Phase.DESCEND:
                self.segment = Segment(end, (home[0], home[1], home[2] + 0.5),
                                       self.param("MPC_LAND_SPEED"), 1.0, t, seg.yaw_rad)
                self.phase = Phase.LAND
                self.out.statustext(mav.MAV_SEVERITY_INFO, "RTL: landing")
            seg = self.segment
        return seg.sample(t)

    def item_ned(self, it: MissionItem, est: Estimate, home_ned: tuple[float, float, float]
                 ) -> tuple[float, float, float]:
        """Local NED of an item's position (lat/lon 0 = here)."""
        origin = self.setup.home
        home_alt = origin.alt_m - home_ned[2]
        if it.command == NAV_DELAY:                     # MAV_FRAME_MISSION: here
            return est.pos_ned_m
        alt = it.z if it.frame in AMSL_FRAMES else home_alt + it.z
        if it.x == 0 and it.y == 0:
            p = est.pos_ned_m
            return (p[0], p[1], origin.alt_m - alt)
        return to_ned(origin, it.lat_deg, it.lon_deg, alt)

    def _mission(self, status: VehicleStatus, est: Estimate, t: float) -> PositionTarget | None:
        m = self.mission
        if not m.items:
            return None
        home = status.home_ned_m
        if m.done:
            if status.on_ground:
                return None
            if self.hold is None:
                self.hold = _hold_here(est)
            return self.hold
        for _ in range(2 * len(m.items) + 1):         # DO items take effect, then the next
            it = m.items[m.current]
            if it.is_nav:
                break
            if it.command == DO_CHANGE_SPEED and math.isfinite(it.params[1]) \
                    and 0.0 < it.params[1] <= 20.0:
                self.params.set(self.params.index["MPC_XY_CRUISE"], it.params[1])
            if it.command == DO_JUMP and self._jump(it):
                continue
            if not m.advance():
                return self._mission(status, est, t)
        else:
            return None
        if it.command == NAV_RTL:
            m.reach(it.seq)
            m.advance()
            self.switch_mode(FlightMode.RTL, None)
            return self._rtl(self.status(), est, t)
        if not status.armed:
            return None
        start = self.segment.sample(t).pos_ned_m if self.segment is not None else est.pos_ned_m
        assert start is not None
        goal = self.item_ned(it, est, home)
        if self.segment is None:
            if status.on_ground and it.command not in TAKEOFF_COMMANDS:
                alt = max(self.param("MIS_TAKEOFF_ALT"), home[2] - goal[2])
                self.segment = Segment(start, (start[0], start[1], home[2] - alt),
                                       self.param("MPC_TKO_SPEED"), 2.0, t, est.euler_rad[2])
                self.phase = Phase.CLIMB
            elif it.command in TAKEOFF_COMMANDS:
                self.segment = Segment(start, (start[0], start[1], goal[2]),
                                       self.param("MPC_TKO_SPEED"), 2.0, t, est.euler_rad[2])
                self.phase = Phase.NONE
            elif it.command in LAND_COMMANDS:
                self.segment = self._line(start, (goal[0], goal[1], start[2]), t,
                                          est.euler_rad[2])
                self.phase = Phase.RETURN
            else:
                self.segment = self._line(start, goal, t, _item_yaw(it, est))
                self.phase = Phase.NONE
        seg = self.segment
        if not seg.done(t):
            return seg.sample(t)
        if self.phase is Phase.CLIMB:                 # implicit takeoff done: now fly the item
            self.segment = None
            self.phase = Phase.NONE
            return self._mission(status, est, t)
        if it.command in LAND_COMMANDS:
            if self.phase is Phase.RETURN:
                e = seg.end
                self.segment = Segment(e, (e[0], e[1], home[2] + 0.5),
                                       self.param("MPC_LAND_SPEED"), 1.0, t, seg.yaw_rad)
                self.phase = Phase.LAND
                return self.segment.sample(t)
            if status.on_ground:
                m.reach(it.seq)
                m.advance()
                return None
            return seg.sample(t)
        radius = it.params[1] if math.isfinite(it.params[1]) and it.params[1] > 0.0 \
            and it.command != NAV_DELAY else self.param("NAV_ACC_RAD")
        if math.dist(est.pos_ned_m, seg.end) > radius:
            return seg.sample(t)
        if it.command == NAV_DELAY:
            hold_s = _delay_s(it)
        else:
            hold_s = it.params[0] if math.isfinite(it.params[0]) \
                and it.command not in TAKEOFF_COMMANDS else 0.0
        if self.hold_until is None:
            self.hold_until = t + max(0.0, hold_s)
        if t < self.hold_until:
            return seg.sample(t)
        self.hold_until = None
        m.reach(it.seq)
        hold = seg.sample(t)
        if m.advance():
            self.segment = None
            return self._mission(status, est, t)
        self.hold = hold
        self.out.statustext(mav.MAV_SEVERITY_INFO, "Mission finished, loitering")
        return hold


def _delay_s(it: MissionItem) -> float:
    """NAV_DELAY: param1 seconds (-1: until the time of day param2-4, not supported: 0)."""
    d = it.params[0]
    return d if math.isfinite(d) and d >= 0.0 else 0.0


def _hold_here(est: Estimate) -> PositionTarget:
    return PositionTarget(est.pos_ned_m, (0.0, 0.0, 0.0), yaw_rad=est.euler_rad[2])


def _item_yaw(it: MissionItem, est: Estimate) -> float | None:
    yaw = it.params[3]
    if math.isfinite(yaw) and abs(yaw) <= 360.0 and it.command == NAV_WAYPOINT:
        return math.radians(yaw)
    return est.euler_rad[2]
