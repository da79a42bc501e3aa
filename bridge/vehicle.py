"""The vehicle core: plant + cascade + mode logic stepped at fixed rates, free of I/O.

``Vehicle.tick()`` advances one attitude period: the position stage (with the mode logic) when
due, the attitude stage and mixer, then the 1000 Hz plant for the period. Incoming MAVLink
messages go through ``Vehicle.handle``; everything the vehicle wants sent lands in
``Vehicle.outbox`` as ``Out`` (a message for one link or all) or ``StreamAction`` (for the
stream scheduler). Time is simulated time since boot, so a lockstep test drives it exactly.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge import auto
from bridge.geo import Geo, to_geo
from bridge.guidance import Segment, line
from bridge.mission import MissionProtocol
from bridge.modes import FlightMode, LandedState, Refusal, check_transition
from bridge.offboard import (
    AttitudeSetpoint,
    PositionSetpoint,
    Reject,
    VelocityShaper,
    decode_attitude_target,
    decode_position_target,
)
from bridge.params import VEHICLE_PARAMS, ParamStore, controller_params
from flightcore.cascade import Cascade, Rates
from flightcore.config import ControllerConfig
from flightcore.frames import euler_to_quat
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget
from sitl.dynamics import NO_EXO, rest_state
from sitl.plant import ExitStatus, Plant
from sitl.runner import estimate

ZURICH = Geo(47.397742, 8.545594, 488.0)
IDLE_THRUST_FRACTION = 0.1            # armed on the ground: rotors carry 10 % of the weight
LAND_DETECT_S = 0.3                   # resting on the ground this long = landed
TAKEOFF_DETECT_M = 0.1                # above the ground this far = airborne


class Out(NamedTuple):
    """A message to send: on ``link`` (index) or on every link when None."""

    msg: Any
    link: int | None = None


class StreamAction(NamedTuple):
    """Ask the stream scheduler of ``link`` to send ``msgid`` once (interval None) or to set
    its interval [us] (0 = default, -1 = off)."""

    link: int
    msgid: int
    interval_us: float | None = None


class Snapshot(NamedTuple):
    """Immutable vehicle state for the telemetry streams (one per attitude tick)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    armed: bool
    mode: FlightMode
    landed: LandedState
    ready: bool
    origin: Geo
    home_ned_m: tuple[float, float, float]
    target: PositionTarget | None
    target_t_s: float                  # vehicle time the target is for [s]
    att_target: AttitudeTarget
    thrust_norm: float
    battery_frac: float
    mission_seq: int
    mission_count: int
    mission_done: bool
    sysid: int
    compid: int


@dataclass(frozen=True, slots=True)
class VehicleSetup:
    """What a vehicle is: ids, home, controller and airframe."""

    controller: ControllerConfig
    airframe: VehicleParams
    sysid: int = 1
    compid: int = 1
    home: Geo = ZURICH
    plant_hz: int = 1000
    plant: VehicleParams | None = None   # the simulated airframe if it differs from the model

    @property
    def plant_params(self) -> VehicleParams:
        return self.plant if self.plant is not None else self.airframe


class Phase(Enum):
    """Sub-steps of the auto modes that have several."""

    NONE = "none"
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LAND = "land"


@dataclass(slots=True)
class FlightState:
    """Mutable flight state of the mode logic (reset on arming)."""

    took_off: bool = False
    armed_t: float = 0.0
    landed_t: float = 0.0
    ground_time_s: float = 0.0
    hold: PositionTarget | None = None
    segment: Segment | None = None
    phase: Phase = Phase.NONE
    held_yaw: float = 0.0
    takeoff_alt_rel_m: float = 2.5
    idle: bool = True
    extra: dict[str, float] = field(default_factory=dict)


class Vehicle:
    """One simulated PX4-like multicopter.

    Parameters
    ----------
    setup : VehicleSetup
        Ids, home, controller configuration and airframe.
    cascade : Cascade or None
        The designed cascade; None until ``attach_cascade`` (the runner designs it in the
        background so heartbeats flow at once). Arming is refused until then.
    designer : callable or None
        ``designer(cascade, config, done)`` redesigns gains for a parameter change and calls
        ``done(error_or_None)``; the default runs ``cascade.redesign`` synchronously.
    """

    def __init__(self, setup: VehicleSetup, cascade: Cascade | None = None,
                 designer: Callable[..., None] | None = None) -> None:
        self.setup = setup
        cfg = setup.controller
        self.rates = Rates(setup.plant_hz, cfg.position_hz, cfg.attitude_hz)
        self.dt = 1.0 / setup.plant_hz
        self.plant = Plant(setup.plant_params, rest_state(), (0.0, 0.0, 0.0, 0.0))
        self.cascade = cascade
        self.designer = designer or _sync_designer
        self.params = ParamStore(VEHICLE_PARAMS + controller_params(cfg))
        self.params.set(self.params.index["MAV_SYS_ID"], setup.sysid)
        self.config = cfg
        self.k = 0
        self.next_pos_k = 0
        self.last_pos_k = -1
        self.pos_dt = 1.0 / cfg.position_hz    # time since the previous position step [s]
        self.actuation_time = 0.0
        self._rx_age = 0.0
        self.mode = FlightMode.HOLD
        self.armed = False
        self.landed = LandedState.ON_GROUND
        self.fs = FlightState()
        self.outbox: list[Out | StreamAction] = []
        self.stats: Counter[str] = Counter()
        self.sp: PositionSetpoint | AttitudeSetpoint | None = None
        self.sp_t = -math.inf
        self.shaper = VelocityShaper()       # reference for velocity-only setpoint axes
        self.sp_fresh = False                 # a setpoint not yet used by a control step
        self.sp_used = False                  # set by the step that first used one
        self.target: PositionTarget | None = None
        self.target_t = 0.0
        self.u: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.battery = 1.0
        self.mission = MissionProtocol(self)
        self.est = estimate(self.plant.x, self.plant.omega, self.plant.specific_force_frd())
        self.pending_params: set[int] = set()
        self.deferred: list[Callable[[], None]] = []     # run when the cascade is attached
        w_h = setup.airframe.hover_omega_rad_s * math.sqrt(IDLE_THRUST_FRACTION)
        self.idle_rotors = (w_h, w_h, w_h, w_h)
        self.snapshot = self._snapshot()
        self._dirty = True

    # ------------------------------------------------------------------ time and stepping
    @property
    def t(self) -> float:
        """Simulated time since boot [s]."""
        return self.k * self.dt

    @property
    def ready(self) -> bool:
        return self.cascade is not None

    def attach_cascade(self, cascade: Cascade) -> None:
        """The first design is done: the vehicle becomes armable, deferred requests run."""
        self.cascade = cascade
        self._dirty = True
        self.statustext(6, "Controller ready")
        for link in (0, 1):                   # home is known from now on: announce it
            self.request_stream(link, 242, None)
        pending, self.deferred = self.deferred, []
        for job in pending:
            job()

    def param(self, name: str) -> float:
        return self.params.get(name)

    def tick(self, clock: Callable[[], float] | None = None) -> None:
        """Advance one attitude period (position stage when due, attitude stage, plant).

        ``clock`` (wall time) stamps ``actuation_time`` when a fresh setpoint first reaches
        the rotor commands (setpoint-to-actuation latency).
        """
        t = self.t
        plant = self.plant
        if self.at_rest():                   # disarmed on the ground: nothing moves
            self.k += self.rates.attitude_every
            dirty = self._dirty
            if self.k >= self.next_pos_k:
                self.pos_dt = 1.0 / self.config.position_hz
                self.last_pos_k = self.k
                self.next_pos_k = self.k + self.rates.position_every
                self._position_tick(self.est, t)
                dirty = True
            self.mission.tick(self.t)
            self.snapshot = self._snapshot() if dirty else self.snapshot._replace(t_s=self.t)
            self._dirty = False
            return
        est = self.est                        # the state now (estimated at the last tick end)
        self.sp_used = False
        # The position stage runs at its rate, and at once on a fresh offboard setpoint (then
        # rephased), so a setpoint reaches the rotors within one control period.
        fresh = self.sp_fresh and self.armed and self.mode is FlightMode.OFFBOARD
        if self.k >= self.next_pos_k or fresh:
            self.pos_dt = (self.k - self.last_pos_k) * self.dt if self.last_pos_k >= 0 \
                else 1.0 / self.config.position_hz
            self.last_pos_k = self.k
            self.next_pos_k = self.k + self.rates.position_every
            self._position_tick(est, t)
        if not self.armed:
            u: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        elif self.fs.idle or self.cascade is None:
            u = self.idle_rotors
        else:
            u = self.cascade.attitude_step(est, t)
        self.u = u
        if self.sp_used and clock is not None:
            self.actuation_time = clock()
        dt = self.dt
        for _ in range(self.rates.attitude_every):
            if plant.step(u, NO_EXO, dt) is not ExitStatus.OK:
                self._plant_failure(plant.status)
                break
        self.k += self.rates.attitude_every
        plant = self.plant                    # (replaced after a crash)
        self.est = estimate(plant.x, plant.omega, plant.specific_force_frd(NO_EXO))
        if self.armed:
            self.battery = max(0.0, self.battery - self.rates.attitude_every * dt / 1800.0)
        self.mission.tick(self.t)
        self.snapshot = self._snapshot()      # state and time both at the end of the tick

    def at_rest(self) -> bool:
        """Disarmed, resting on the ground with stopped rotors (the plant step is a no-op)."""
        p = self.plant
        return (not self.armed and p.landed and p.omega == (0.0, 0.0, 0.0, 0.0)
                and self.landed is LandedState.ON_GROUND)

    def _plant_failure(self, status: ExitStatus) -> None:
        self.stats[f"plant_{status.value}"] += 1
        if status in (ExitStatus.NAN, ExitStatus.GROUND_CRASH):
            x = self.plant.x
            yaw = x[10] if math.isfinite(x[10]) else 0.0
            n, e = (x[0], x[2]) if math.isfinite(x[0] + x[2]) else (0.0, 0.0)
            self.plant = Plant(self.setup.plant_params, rest_state(pos_ned_m=(n, e, 0.0),
                                                                   yaw_rad=yaw))
            self.statustext(2, f"Crash: {status.value}, vehicle reset")
            self._disarm("crash")
        else:
            self.plant.status = ExitStatus.OK

    # ------------------------------------------------------------------ mode logic
    def _position_tick(self, est: Estimate, t: float) -> None:
        self._detect_landing(est, t)
        self._auto_disarm(t)
        self._offboard_loss(t)
        target = self._mode_target(est, t)
        fs = self.fs
        self.target_t = t
        if target is None or not self.armed or self.cascade is None:
            fs.idle = True
            self.target = target
            if self.cascade is not None:
                self.cascade.reset()
            return
        fs.idle = False
        self.target = target
        if isinstance(target, AttitudeTarget):
            self.cascade.set_attitude_target(target)
        else:
            self._position_step(target, est, t)
        if self.sp_fresh and self.mode is FlightMode.OFFBOARD:
            self.sp_fresh = False
            self.sp_used = True

    def _position_step(self, target: PositionTarget, est: Estimate, t: float) -> None:
        """Cascade position step with the true time since the last one (steps come early on
        fresh setpoints, so they are not evenly spaced)."""
        assert self.cascade is not None
        self.cascade.position_step(target, est, t, self.pos_dt)

    def _detect_landing(self, est: Estimate, t: float) -> None:
        fs = self.fs
        alt = -est.pos_ned_m[2]
        if self.landed is LandedState.ON_GROUND:
            if alt > TAKEOFF_DETECT_M and not self.plant.landed:
                fs.took_off = True
                fs.ground_time_s = 0.0
                self.landed = LandedState.IN_AIR
        else:
            fs.ground_time_s = fs.ground_time_s + self.pos_dt \
                if self.plant.landed else 0.0
            if fs.ground_time_s >= LAND_DETECT_S:
                self.landed = LandedState.ON_GROUND
                fs.landed_t = t
                if self.armed:
                    self.statustext(6, "Landing detected")
        if self.landed is not LandedState.ON_GROUND:
            if self.mode is FlightMode.TAKEOFF:
                self.landed = LandedState.TAKEOFF
            elif self.mode is FlightMode.LAND or (self.mode is FlightMode.RTL
                                                   and fs.phase is Phase.LAND):
                self.landed = LandedState.LANDING
            else:
                self.landed = LandedState.IN_AIR

    def _auto_disarm(self, t: float) -> None:
        if not self.armed or self.landed is not LandedState.ON_GROUND:
            return
        fs = self.fs
        if fs.took_off:
            delay = self.param("COM_DISARM_LAND")
            if delay >= 0.0 and t - fs.landed_t >= delay:
                self._disarm("Disarmed by landing")
                if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.MISSION):
                    self.set_mode_internal(FlightMode.HOLD)
        else:
            delay = self.param("COM_DISARM_PRFLT")
            if delay > 0.0 and t - fs.armed_t >= delay:
                self._disarm("Disarmed: no takeoff")

    def _offboard_loss(self, t: float) -> None:
        if self.mode is not FlightMode.OFFBOARD or self.offboard_live(t):
            return
        action = int(self.param("COM_OBL_RC_ACT"))
        self.stats["offboard_loss"] += 1
        in_air = self.landed is not LandedState.ON_GROUND and self.armed
        new = FlightMode.HOLD
        if in_air and action == 3:
            new = FlightMode.RTL
        elif in_air and action == 4:
            new = FlightMode.LAND
        self.statustext(4, f"Failsafe: offboard lost, {new.px4_name}")
        self.set_mode_internal(new)

    def offboard_live(self, t: float | None = None) -> bool:
        now = self.t if t is None else t
        return self.sp is not None and now - self.sp_t <= self.param("COM_OF_LOSS_T")

    def _hold_here(self, est: Estimate) -> PositionTarget:
        return PositionTarget(est.pos_ned_m, (0.0, 0.0, 0.0), yaw_rad=est.euler_rad[2])

    def _mode_target(self, est: Estimate, t: float) -> PositionTarget | AttitudeTarget | None:
        """The setpoint of the current mode (None = rotors at idle / stopped)."""
        fs = self.fs
        on_ground = self.landed is LandedState.ON_GROUND
        mode = self.mode
        if mode in (FlightMode.HOLD, FlightMode.POSCTL):
            if on_ground:
                return None
            if fs.segment is not None:
                return fs.segment.sample(t)
            if fs.hold is None:
                fs.hold = self._hold_here(est)
            return fs.hold
        if mode is FlightMode.TAKEOFF:
            seg = fs.segment
            if seg is None:
                return None
            if seg.done(t) and abs(est.pos_ned_m[2] - seg.end[2]) < 0.15:
                self.statustext(6, "Takeoff complete")
                self.set_mode_internal(FlightMode.HOLD, hold=seg.sample(t))
                return fs.hold
            return seg.sample(t)
        if mode is FlightMode.LAND:
            if on_ground:
                return None
            if fs.segment is None:
                fs.segment = self._land_segment(est, t)
            return fs.segment.sample(t)
        if mode is FlightMode.RTL:
            return auto.rtl_target(self, est, t)
        if mode is FlightMode.MISSION:
            return auto.mission_target(self, est, t)
        if mode is FlightMode.OFFBOARD:
            return self._offboard_target(est, t)
        return None

    def _offboard_target(self, est: Estimate, t: float) -> PositionTarget | AttitudeTarget | None:
        sp = self.sp
        if sp is None:
            return None
        if isinstance(sp, AttitudeSetpoint):
            P = self.setup.airframe
            return sp.target(t, P.max_thrust_n, P.mass_kg * P.gravity_m_s2)
        target = sp.target(t, est, self.fs.held_yaw, self.param("COM_OF_LOSS_T"))
        target = self.shaper.shape(sp, target, est, max(self.pos_dt, self.dt),
                                   self.param("MPC_ACC_HOR"))
        if self.landed is LandedState.ON_GROUND and target.pos_ned_m is not None \
                and target.pos_ned_m[2] > -0.3 and (target.vel_ned_m_s or (0, 0, 0))[2] >= -0.1:
            return None                      # setpoint on the ground: stay at idle
        return target

    def _land_segment(self, est: Estimate, t: float) -> Segment:
        p = est.pos_ned_m
        return Segment(p, (p[0], p[1], 0.5), self.param("MPC_LAND_SPEED"), 1.0, t,
                       est.euler_rad[2])

    def climb_segment(self, est: Estimate, t: float, goal: tuple[float, float, float],
                      speed_up: float) -> Segment:
        return line(est.pos_ned_m, goal, t, speed_xy=self.param("MPC_XY_CRUISE"),
                    speed_up=speed_up, speed_down=self.param("MPC_Z_V_AUTO_DN"),
                    acc_m_s2=self.param("MPC_ACC_HOR"), yaw_rad=est.euler_rad[2])

    # ------------------------------------------------------------------ actions
    def set_mode_internal(self, mode: FlightMode, *, hold: PositionTarget | None = None) -> None:
        """Enter ``mode`` (no checks) and run its entry actions."""
        fs = self.fs
        est = self.est
        if mode is not self.mode:
            self.statustext(6, f"Mode: {mode.px4_name}")
        self.mode = mode
        fs.segment = None
        fs.phase = Phase.NONE
        fs.hold = hold
        fs.held_yaw = est.euler_rad[2]
        self.shaper.reset()
        if mode is FlightMode.MISSION:
            auto.mission_enter(self)

    def request_mode(self, mode: FlightMode) -> Refusal | None:
        """A GCS asks for ``mode``: None if accepted (repeats are harmless)."""
        if mode is self.mode:
            return None
        refusal = check_transition(mode, armed=self.armed,
                                   in_air=self.landed is not LandedState.ON_GROUND,
                                   offboard_live=self.offboard_live(),
                                   mission_valid=self.mission.valid)
        if refusal is not None:
            self.statustext(4, f"{refusal.value}: {mode.px4_name} rejected")
            return refusal
        if mode is FlightMode.TAKEOFF:
            self.takeoff(None, None, None, None)
            return None
        self.set_mode_internal(mode)
        return None

    def arm(self, force: bool = False) -> str | None:
        """Arm; None when armed (or already), else the reason."""
        if self.armed:
            return None
        if self.cascade is None:
            self.statustext(4, "Arming denied: controller initialising")
            return "initialising"
        if not force and self.mode in (FlightMode.LAND, FlightMode.RTL):
            self.statustext(4, f"Arming denied: not in {self.mode.px4_name}")
            return "mode"
        if not force and self.mode is FlightMode.OFFBOARD and not self.offboard_live():
            return "no offboard"
        self.armed = True
        self.cascade.reset()
        fs = self.fs
        fs.took_off = self.landed is not LandedState.ON_GROUND
        fs.armed_t = self.t
        fs.landed_t = self.t
        if self.landed is LandedState.ON_GROUND:
            self.home_ned = self.est.pos_ned_m
        if self.mode is FlightMode.TAKEOFF and fs.segment is not None:
            # a takeoff commanded while disarmed starts now, from here
            fs.segment = replace(fs.segment, start=self.est.pos_ned_m, t0_s=self.t)
        elif self.mode is FlightMode.MISSION:
            auto.mission_restart(self)
        self.statustext(6, "Armed")
        return None

    def disarm(self, force: bool = False) -> str | None:
        """Disarm; refused in the air unless forced. Already disarmed is fine."""
        if not self.armed:
            return None
        if not force and self.landed is not LandedState.ON_GROUND:
            self.statustext(4, "Disarming denied: in air")
            return "in air"
        self._disarm("Disarmed")
        return None

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.fs.idle = True
        self.statustext(6, text)
        # PX4 (UserModeIntention::onDisarm) leaves modes that prevent arming (LAND, RTL) on
        # disarm, back to the last user mode that allows it; we go to HOLD. Without this a
        # client that lands (or RTLs) cannot arm again: "Arming denied: not in AUTO.LAND".
        if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.TAKEOFF):
            self.set_mode_internal(FlightMode.HOLD)

    def takeoff(self, alt_amsl: float | None, lat: float | None, lon: float | None,
                yaw: float | None) -> str | None:
        """NAV_TAKEOFF: climb to ``alt_amsl`` (MIS_TAKEOFF_ALT above home when None)."""
        origin = self.setup.home
        home_alt = origin.alt_m - self.home_ned[2]
        rel = self.param("MIS_TAKEOFF_ALT") if alt_amsl is None else alt_amsl - home_alt
        if not 0.5 <= rel <= 500.0:
            return "altitude"
        p = self.est.pos_ned_m
        goal = (p[0], p[1], self.home_ned[2] - rel)
        if lat is not None and lon is not None:
            from bridge.geo import to_ned
            n, e, _ = to_ned(origin, lat, lon, origin.alt_m)
            if math.hypot(n - p[0], e - p[1]) < 50.0:
                goal = (n, e, goal[2])
        self.set_mode_internal(FlightMode.TAKEOFF)
        fs = self.fs
        fs.takeoff_alt_rel_m = rel
        seg = line(p, goal, self.t, speed_xy=1.0, speed_up=self.param("MPC_TKO_SPEED"),
                   speed_down=self.param("MPC_Z_V_AUTO_DN"), acc_m_s2=2.0,
                   yaw_rad=self.est.euler_rad[2] if yaw is None else yaw)
        fs.segment = seg
        return None

    def goto(self, goal: tuple[float, float, float], yaw: float | None, speed: float | None
             ) -> None:
        """DO_REPOSITION: fly to ``goal`` (NED) in HOLD."""
        est = self.est
        self.set_mode_internal(FlightMode.HOLD)
        sp = self.param("MPC_XY_CRUISE") if speed is None else speed
        seg = line(est.pos_ned_m, goal, self.t, speed_xy=sp,
                   speed_up=self.param("MPC_Z_V_AUTO_UP"),
                   speed_down=self.param("MPC_Z_V_AUTO_DN"),
                   acc_m_s2=self.param("MPC_ACC_HOR"),
                   yaw_rad=est.euler_rad[2] if yaw is None else yaw)
        self.fs.segment = seg

    # ------------------------------------------------------------------ messages
    def statustext(self, severity: int, text: str) -> None:
        self.outbox.append(Out(mav.MAVLink_statustext_message(severity, text[:50].encode())))

    def request_stream(self, link: int, msgid: int, interval_us: float | None) -> None:
        """Queue a REQUEST_MESSAGE (interval None) or SET_MESSAGE_INTERVAL for ``link``."""
        self.outbox.append(StreamAction(link, msgid, interval_us))

    def send(self, msg: Any, link: int | None) -> None:
        self.outbox.append(Out(msg, link))

    def handle(self, msg: Any, link: int = 0, age_s: float = 0.0) -> None:
        """Act on one received message (from link index ``link``).

        ``age_s`` is how long before the current vehicle time it arrived (the runner hands
        messages over at the next tick); setpoints are stamped with their arrival time.
        """
        from bridge import handlers
        self._dirty = True
        self._rx_age = min(max(age_s, 0.0), 0.1)
        handlers.dispatch(self, msg, link)
        self._rx_age = 0.0

    def accept_setpoint(self, sp: PositionSetpoint | AttitudeSetpoint | Reject,
                        kind: str) -> None:
        if isinstance(sp, Reject):
            self.stats[f"bad_{kind}_{sp.name.lower()}"] += 1
            self.stats["bad_input"] += 1
            return
        if isinstance(sp, PositionSetpoint):
            sp = sp.with_jerk_from(self.sp)
        self.sp = sp
        self.sp_t = sp.t_s
        self.sp_fresh = True
        self.stats[f"rx_{kind}"] += 1

    def on_position_target(self, msg: Any) -> None:
        self.accept_setpoint(decode_position_target(msg, self.t - self._rx_age,
                                                    self.est.euler_rad[2]), "position_target")

    def on_global_target(self, msg: Any) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: converted to LOCAL_NED, then as the local one."""
        from bridge.offboard import global_to_local
        local = global_to_local(msg, self.setup.home, self.home_geo().alt_m)
        if isinstance(local, Reject):
            self.accept_setpoint(local, "global_target")
            return
        self.accept_setpoint(decode_position_target(local, self.t - self._rx_age,
                                                    self.est.euler_rad[2]), "global_target")

    def on_attitude_target(self, msg: Any) -> None:
        self.accept_setpoint(decode_attitude_target(msg, self.t - self._rx_age),
                             "attitude_target")

    # ------------------------------------------------------------------ telemetry
    def _snapshot(self) -> Snapshot:
        est = self.est
        cas = self.cascade
        att = cas.att_target if cas is not None else AttitudeTarget(None, (0.0, 0.0, 0.0), 0.0)
        tgt = self.target if isinstance(self.target, PositionTarget) else None
        thrust = att.thrust_n / self.setup.airframe.max_thrust_n if self.armed else 0.0
        return Snapshot(self.t, est.pos_ned_m, est.vel_ned_m_s, est.euler_rad,
                        est.rate_frd_rad_s, euler_to_quat(*est.euler_rad), self.armed,
                        self.mode, self.landed, self.ready, self.setup.home, self.home_ned,
                        tgt, self.target_t, att, thrust, self.battery, self.mission.current,
                        len(self.mission.items), self.mission.done, self.setup.sysid,
                        self.setup.compid)

    def home_geo(self) -> Geo:
        return to_geo(self.setup.home, self.home_ned)


def _sync_designer(cascade: Cascade, config: ControllerConfig,
                   done: Callable[[Exception | None], None]) -> None:
    try:
        cascade.redesign(config)
    except Exception as exc:            # ConfigError, or python-control failures
        done(exc)
        return
    done(None)
