"""The vehicle: its owners wired together, and the tick that orders their steps. No I/O.

``Vehicle.tick()`` advances one attitude period in this written order:

1. position step, when due (or at once on a fresh offboard setpoint):
   commander.detect_landing -> commander.auto_disarm -> commander.failsafe
   -> setpoint of the mode (navigator, or offboard input in OFFBOARD) -> control.position
2. control.rotors (attitude stage + mixer) on the estimate
3. simulator.step for the period (plant at its rate; a crash disarms)
4. in the air: the vehicle's IMU sample -> rotor-failure detector (on detection: the
   three-rotor controller, ``bridge.rotor_failure``); a scenario's scheduled rotor failures
5. mission transfer timers, then the Snapshot for the streams.

Incoming MAVLink goes through ``Vehicle.handle`` to the receiver (``bridge.handlers``);
everything the owners want sent lands in ``Vehicle.outbox``. Time is simulated time since
boot, so a lockstep test drives it exactly.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge import handlers
from bridge.commander import Commander
from bridge.control import Control
from bridge.core import Core
from bridge.geo import Geo, to_geo
from bridge.geofence import FenceItem
from bridge.land_detector import LandInput
from bridge.mission import MissionProtocol
from bridge.modes import FlightMode, LandedState
from bridge.navigator import Navigator
from bridge.offboard import OffboardInput
from bridge.paramproto import Designer, Parameters
from bridge.params import (
    FAILSAFE_PARAMS,
    VEHICLE_PARAMS,
    ParamStore,
    airframe_params,
    controller_params,
)
from bridge.rotor_failure import RotorFailureMonitor
from bridge.sensed import make_simulator
from bridge.simulator import SimulatorPort, is_crash
from bridge.topics import ZURICH, Out, Outbox, Snapshot, StreamAction, VehicleSetup
from flightcore.cascade import Cascade, Rates
from flightcore.config import ControllerConfig
from flightcore.frames import euler_to_quat
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget
from sitl.plant import ExitStatus
from sitl.runner import Engine, resolve_engine

# the parts of one flying tick, timed into Vehicle.phase_s on the clock given to tick()
# (wall time [s]; 0 when not run, and all 0 without a clock: lockstep)
TICK_PHASES = ("supervision", "position", "attitude", "plant", "detector", "snapshot")
REST_PHASES = (0.0,) * len(TICK_PHASES)


def _no_clock() -> float:
    return 0.0

__all__ = ["ZURICH", "Out", "Snapshot", "StreamAction", "Vehicle", "VehicleSetup"]

MAX_RX_AGE_S = 0.1            # setpoints are stamped at most this long before the tick
GROUND_SETPOINT_M = 0.1       # a position setpoint lower than this above ground = "land here"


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
    simulator : SimulatorPort or None
        The world (default: the SITL plant with estimate = true state).
    """

    def __init__(self, setup: VehicleSetup, cascade: Cascade | None = None,
                 designer: Designer | None = None,
                 simulator: SimulatorPort | None = None) -> None:
        self.setup = setup
        cfg = setup.controller
        self.rates = Rates(setup.plant_hz, cfg.position_hz, cfg.attitude_hz)
        self.dt = 1.0 / setup.plant_hz
        self.k = 0
        self.next_pos_k = 0
        self.last_pos_k = -1
        # The supervisory logic of the position rate (land detector, auto-disarm, failsafe
        # flags and decision: PX4's land_detector and commander, which run in their own
        # modules, not in the controllers' callback) runs half a position period away from
        # the position controller, so no attitude tick carries both (halves the worst tick).
        pos_ticks = max(1, self.rates.position_every // self.rates.attitude_every)
        self.supervise_split = pos_ticks >= 2
        self.supervise_offset_k = (pos_ticks // 2) * self.rates.attitude_every
        self.next_supervise_k = 0
        self.pos_dt = 1.0 / cfg.position_hz    # time since the previous position step [s]
        # disarmed at rest, the position-rate logic runs every this many position periods
        # (nothing moves; commands act on receipt; a fleet host lowers it, see tick_rest)
        self.rest_position_every = 1
        self._rest_count = 0
        self.actuation_time = 0.0
        self.target: PositionTarget | AttitudeTarget | None = None
        self.target_t = 0.0
        self.outbox = Outbox()
        self.stats: Counter[str] = Counter()
        out, stats, clock = self.outbox, self.stats, self._clock
        self.sim: SimulatorPort = simulator or make_simulator(setup, stats)
        store = ParamStore(VEHICLE_PARAMS + FAILSAFE_PARAMS + airframe_params(setup.airframe)
                           + controller_params(cfg))
        store.set(store.index["MAV_SYS_ID"], setup.sysid)
        self.control = Control(setup.airframe, cascade)
        self.parameters = Parameters(store, cfg, out, stats, self.control,
                                     designer or _sync_designer, (setup.sysid, setup.compid))
        self.commander = Commander(store, out, stats, clock=clock, estimate=self._estimate)
        self.commander.ready = cascade is not None
        self.mission = MissionProtocol(out, stats, clock, (setup.sysid, setup.compid))
        self.navigator = Navigator(setup, store, self.mission, out,
                                   status=self.commander.status, estimate=self._estimate,
                                   clock=clock)
        self.offboard = OffboardInput(stats)
        self.rotor_fd = RotorFailureMonitor(
            setup.airframe, fast=resolve_engine(setup.engine) is Engine.FAST)
        self.liftoff_t: float | None = None    # first liftoff (a scenario's failures count from)
        self._scheduled = list(setup.rotor_failures)
        self.core = Core(setup, out, stats, clock, self.parameters, self.commander,
                         self.navigator, self.offboard, self.mission, self.sim, self.control)
        self._wire()
        self.snapshot = self._snapshot()
        self.phase_s = [0.0] * len(TICK_PHASES)     # the last tick's (all 0 for a rest tick)
        self._dirty = True

    def _wire(self) -> None:
        """Who hears of whose changes (the only links between owners)."""
        cmdr, nav, off = self.commander, self.navigator, self.offboard
        nav.switch_mode = cmdr.set_mode
        cmdr.on_mode += [nav.on_mode, lambda mode, hold: off.shaper.reset()]
        cmdr.on_armed += [self._on_armed, nav.on_armed]
        cmdr.on_disarmed.append(self._on_disarmed)
        self.mission.active = lambda: cmdr.mode is FlightMode.MISSION
        self.mission.on_change = nav.mission_restart
        self.mission.on_fence = lambda items: cmdr.safety.set_fence(
            tuple(FenceItem(it.command, it.params[0], it.lat_deg, it.lon_deg) for it in items),
            self.setup.home)

    def _on_armed(self) -> None:
        if self.control.cascade is not None:
            self.control.cascade.reset()

    def _on_disarmed(self) -> None:
        self.control.idle = True
        self.control.recovery = None
        self.rotor_fd.reset()

    def _clock(self) -> float:
        return self.k * self.dt

    def _estimate(self) -> Estimate:
        return self.sim.est

    # ------------------------------------------------------------------ published state
    @property
    def t(self) -> float:
        """Simulated time since boot [s]."""
        return self.k * self.dt

    @property
    def ready(self) -> bool:
        return self.commander.ready

    @property
    def est(self) -> Estimate:
        return self.sim.est

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def landed(self) -> LandedState:
        return self.commander.landed

    @property
    def home_ned(self) -> tuple[float, float, float]:
        return self.commander.home_ned

    @property
    def params(self) -> ParamStore:
        return self.parameters.params

    @property
    def config(self) -> ControllerConfig:
        return self.parameters.config

    @property
    def cascade(self) -> Cascade | None:
        return self.control.cascade

    @property
    def plant(self) -> Any:
        return getattr(self.sim, "plant", None)

    @property
    def battery(self) -> float:
        return self.sim.battery

    @property
    def sp_used(self) -> bool:
        return self.offboard.used

    def param(self, name: str) -> float:
        return self.parameters.params.get(name)

    def offboard_live(self, t: float | None = None) -> bool:
        now = self.t if t is None else t
        return self.offboard.live(now, self.param("COM_OF_LOSS_T"))

    def home_geo(self) -> Geo:
        return to_geo(self.setup.home, self.commander.home_ned)

    def statustext(self, severity: int, text: str) -> None:
        self.outbox.statustext(severity, text)

    def send(self, msg: Any, link: int | None) -> None:
        self.outbox.send(msg, link)

    # ------------------------------------------------------------------ lifecycle
    def attach_cascade(self, cascade: Cascade) -> None:
        """The first design is done: the vehicle becomes armable, deferred requests run."""
        self.control.cascade = cascade
        self.commander.ready = True
        self._dirty = True
        self.outbox.statustext(mav.MAV_SEVERITY_INFO, "Controller ready")
        for link in (0, 1):                   # home is known from now on: announce it
            self.outbox.request_stream(link, mav.MAVLINK_MSG_ID_HOME_POSITION, None)
        self.parameters.attached()

    def handle(self, msg: Any, link: int = 0, age_s: float = 0.0) -> None:
        """Act on one received message (from link index ``link``).

        ``age_s`` is how long before the current vehicle time it arrived (the runner hands
        messages over at the next tick); setpoints are stamped with their arrival time.
        """
        self._dirty = True
        self.core.rx_t_s = self.t - min(max(age_s, 0.0), MAX_RX_AGE_S)
        handlers.dispatch(self.core, msg, link)

    def at_rest(self) -> bool:
        """Disarmed, resting on the ground with stopped rotors (the plant step is a no-op)."""
        return (not self.commander.armed and self.sim.at_rest()
                and self.commander.landed is LandedState.ON_GROUND)

    # ------------------------------------------------------------------ the tick
    def tick(self, clock: Callable[[], float] | None = None) -> None:
        """Advance one attitude period (position-rate supervision or position stage when
        due, attitude stage, plant).

        ``clock`` (wall time) stamps ``actuation_time`` when a fresh setpoint first reaches
        the rotor commands (setpoint-to-actuation latency) and times the tick's parts into
        ``phase_s`` (``TICK_PHASES``).
        """
        t = self.t
        n = self.rates.attitude_every
        if self.at_rest():                   # disarmed on the ground: nothing moves
            self.tick_rest(1)
            return
        est = self.sim.est                    # the state now (estimated at the last tick end)
        cmdr = self.commander
        self.offboard.used = False
        perf = clock or _no_clock             # the parts are timed on the runner's clock
        t0 = perf()
        # The position stage runs at its rate, and at once on a fresh offboard setpoint (then
        # rephased), so a setpoint reaches the rotors within one control period.
        fresh = self.offboard.fresh and cmdr.armed and cmdr.mode is FlightMode.OFFBOARD
        position_due = self.k >= self.next_pos_k or fresh
        if self.k >= self.next_supervise_k:
            if position_due and self.supervise_split:     # not in the position step's tick
                self.next_supervise_k = self.k + self.supervise_offset_k
            else:
                self.next_supervise_k = self.k + self.rates.position_every
                self._supervise(est, t)
        t1 = perf()
        if position_due:
            self.pos_dt = (self.k - self.last_pos_k) * self.dt if self.last_pos_k >= 0 \
                else 1.0 / self.config.position_hz
            self.last_pos_k = self.k
            self.next_pos_k = self.k + self.rates.position_every
            self._position_control(est, t)
        t2 = perf()
        u = self.control.rotors(est, t, cmdr.motors_on)
        if self.offboard.used and clock is not None:
            self.actuation_time = clock()
        t3 = perf()
        status = self.sim.step(u, n, self.dt, cmdr.armed)
        if status is not ExitStatus.OK and is_crash(status):
            self.outbox.statustext(mav.MAV_SEVERITY_CRITICAL,
                                   f"Crash: {status.value}, vehicle reset")
            cmdr.force_disarm("crash")
        self.k += n
        t4 = perf()
        self._watch_rotors(u, n)
        t5 = perf()
        self.mission.tick(self.t)
        self.snapshot = self._snapshot()      # state and time both at the end of the tick
        ph = self.phase_s
        ph[0], ph[1], ph[2], ph[3], ph[4], ph[5] = t1 - t0, t2 - t1, t3 - t2, t4 - t3, \
            t5 - t4, perf() - t5

    def _watch_rotors(self, u: tuple[float, float, float, float], n: int) -> None:
        """In the air: the IMU sample at the end of the tick and the rotor command of the tick
        to the detector; on detection announce it and switch to the three-rotor controller.
        Then the scenario's rotor failures that are due."""
        cmdr = self.commander
        t = self.t
        in_air = cmdr.armed and cmdr.landed is not LandedState.ON_GROUND
        if in_air and self.liftoff_t is None:
            self.liftoff_t = t
        if in_air and self.control.recovery is None:
            imu = self.sim.imu_sample(t, 1.0 / (n * self.dt))
            rotor = self.rotor_fd.update(imu, u, in_air)
            if rotor:
                self.outbox.statustext(mav.MAV_SEVERITY_CRITICAL,
                                       f"Motor failure: Motor {rotor} thrust loss detected")
            if rotor and self.setup.airframe.yaw_damping_nm_s_rad > 0.0:
                self.control.engage_recovery(rotor, self.sim.est, t)   # (needs the damping)
                self.outbox.statustext(mav.MAV_SEVERITY_CRITICAL,
                                       "Three-rotor control: yaw given up, land now")
        elif not in_air and self.control.recovery is None:
            self.rotor_fd.reset()
        if self._scheduled and self.liftoff_t is not None:
            for f in [f for f in self._scheduled if t >= self.liftoff_t + f.t_s]:
                self._scheduled.remove(f)
                self.sim.set_rotor_failed(f.rotor, True)
                self.outbox.statustext(mav.MAV_SEVERITY_WARNING, f"Scenario: motor {f.rotor} off")

    def set_rest_rate(self, every: int, phase: int = 0) -> None:
        """At rest, run the position-rate logic every ``every``-th position period, first
        after ``every - phase`` of them (vehicles sharing a loop spread their steps)."""
        self.rest_position_every = max(1, every)
        self._rest_count = phase % self.rest_position_every

    def tick_rest(self, count: int) -> None:
        """Advance ``count`` attitude periods disarmed at rest (``at_rest()``, which nothing
        here changes): the plant is not stepped; the position-rate logic (land detector,
        auto-disarm, failsafe flags, navigator) runs every ``rest_position_every``-th position
        period; mission timers and the snapshot once, at the end."""
        n = self.rates.attitude_every
        dirty = self._dirty
        self.phase_s[:] = REST_PHASES
        for _ in range(count):
            t = self.t
            self.k += n
            if self.k >= self.next_pos_k:
                self.next_pos_k = self.k + self.rates.position_every
                self._rest_count += 1
                if self._rest_count >= self.rest_position_every:
                    self._rest_count = 0
                    self.pos_dt = self.rest_position_every / self.config.position_hz
                    self.last_pos_k = self.k
                    self._position_step(self.sim.est, t)
                    dirty = True
        self.mission.tick(self.t)
        self.snapshot = self._snapshot() if dirty else self.snapshot._replace(t_s=self.t)
        self._dirty = False

    def _position_step(self, est: Estimate, t: float) -> None:
        """Supervision, then the position controller (in one tick: at rest)."""
        self._supervise(est, t)
        self._position_control(est, t)

    def _supervise(self, est: Estimate, t: float) -> None:
        """Position-rate supervision: land detector, auto-disarm, failsafe flags and
        decision (the mode the next position step flies)."""
        cmdr = self.commander
        cmdr.detect_landing(self._land_input(est, t), self.navigator.landing)
        cmdr.auto_disarm(t)
        self.sim.set_battery_capacity(self.param("BAT1_CAPACITY"))
        rec = self.control.recovery
        flags = cmdr.safety.flags(t, est, cmdr.status(),
                                  self.offboard.status(t, self.param("COM_OF_LOSS_T")),
                                  self.sim.battery, self.mission.valid,
                                  self._position_valid(), self.rotor_fd.failed,
                                  rec.axis_tilt_rad(est) if rec is not None else None)
        cmdr.failsafe(t, flags)

    def _position_control(self, est: Estimate, t: float) -> None:
        """The setpoint of the mode and the position controller."""
        cmdr = self.commander
        target = self._mode_target(est, t)
        self.target_t = t
        self.target = target
        flying = cmdr.landed is not LandedState.ON_GROUND
        ran = self.control.position(target, est, t, self.pos_dt, cmdr.motors_on, flying,
                                    cmdr.land.ground_contact, self.param("MPC_THR_MIN"),
                                    landing=self.navigator.landing)
        if ran and self.offboard.fresh and cmdr.mode is FlightMode.OFFBOARD:
            self.offboard.fresh = False
            self.offboard.used = True

    def _position_valid(self) -> bool:
        """The estimator's position validity (always valid on the true state)."""
        tel = self.sim.telemetry()
        return tel is None or tel.estimator.pos_valid

    def _land_input(self, est: Estimate, t: float) -> LandInput:
        """What PX4's land detector reads: motion, the commanded collective thrust (the
        controller's thrust setpoint before the mixer, normalised to full thrust, as
        MulticopterLandDetector reads it) and the commanded descent of the last setpoint."""
        throttle = self.control.thrust_setpoint_n() / self.setup.airframe.max_thrust_n
        tgt = self.target
        vz = None
        climb_rate = not isinstance(tgt, AttitudeTarget)
        if isinstance(tgt, PositionTarget):
            if tgt.pos_ned_m is not None and tgt.pos_ned_m[2] > -GROUND_SETPOINT_M:
                # A position setpoint on (or below) the ground: a commanded descent, also where
                # the landing line slows to its end below the ground (PX4's LAND commands
                # MPC_LAND_SPEED until the landing is detected).
                vz = math.inf
            elif tgt.vel_ned_m_s is not None:
                vz = tgt.vel_ned_m_s[2]
        rec = self.control.recovery
        if rec is not None and rec.touch.down:
            vz = math.inf              # the three-rotor landing cut the thrust on the ground
        return LandInput(t, self.commander.armed, est.vel_ned_m_s, est.rate_frd_rad_s,
                         est.specific_force_frd_m_s2, throttle, climb_rate, vz)

    def _mode_target(self, est: Estimate, t: float) -> PositionTarget | AttitudeTarget | None:
        """The setpoint of the current mode: offboard input in OFFBOARD, else the navigator."""
        if self.commander.mode is not FlightMode.OFFBOARD:
            return self.navigator.target(est, t)
        return self.offboard.target(
            est, t, held_yaw=self.navigator.held_yaw, timeout_s=self.param("COM_OF_LOSS_T"),
            dt=max(self.pos_dt, self.dt), acc_max=self.param("MPC_ACC_HOR"),
            jerk_max=self.param("MPC_JERK_MAX"),
            on_ground=self.commander.landed is LandedState.ON_GROUND,
            max_thrust_n=self.setup.airframe.max_thrust_n)

    # ------------------------------------------------------------------ telemetry
    def _snapshot(self) -> Snapshot:
        est = self.sim.est
        cmdr = self.commander
        att = self.control.att_target()
        tgt = self.target if isinstance(self.target, PositionTarget) else None
        thrust = att.thrust_n / self.setup.airframe.max_thrust_n if cmdr.armed else 0.0
        m = self.mission
        return Snapshot(self.t, est.pos_ned_m, est.vel_ned_m_s, est.euler_rad,
                        est.rate_frd_rad_s, euler_to_quat(*est.euler_rad), cmdr.armed,
                        cmdr.mode, cmdr.landed, cmdr.ready, self.setup.home, cmdr.home_ned,
                        tgt, self.target_t, att, thrust, self.sim.battery, m.current,
                        len(m.items), m.done, self.setup.sysid, self.setup.compid,
                        self.sim.telemetry(), self.sim.battery_report(),
                        cmdr.safety.warning, cmdr.in_failsafe, cmdr.safety.fence_enabled,
                        cmdr.safety.breach.breached, self.control.u,
                        self.setup.airframe.omega_max_rad_s,
                        self.offboard.attitude_controlled(), self.rotor_fd.failed)


def _sync_designer(cascade: Cascade, config: ControllerConfig,
                   done: Callable[[Exception | None], None]) -> None:
    try:
        cascade.redesign(config)
    except Exception as exc:            # ConfigError, or python-control failures
        done(exc)
        return
    done(None)
