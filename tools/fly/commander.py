"""The flight sequence: connect, health, arm, takeoff, OFFBOARD tracking (or a mission), land.

Safety: once armed, any failure, Ctrl-C or lost link ends in ``_recover``: the setpoint stream
is frozen at the current position, the vehicle is put in HOLD and landed (NAV_LAND) and the
commander waits for landed + disarmed. A second Ctrl-C stops waiting; the stream then stops and
the vehicle's own offboard-loss failsafe (PX4 COM_OF_LOSS_T) holds and lands it. The stream is
never left running without the commander watching the link.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from flightcore.errors import FlightcoreError
from tools.fly import px4
from tools.fly.link import Link, LinkError, PosSample
from tools.fly.plan import Plan, Setpoint, SetpointSource, Shape, YawMode, anchor
from tools.fly.px4 import Cmd, LandedState, Px4Mode, Result
from tools.fly.runtime import InterruptLatch, Phase, PhaseClock, Progress, Streamer
from tools.fly.shapes import transit
from tools.fly.tracking import EMPTY, ErrorStats, against_targets, errors, stats
from tools.fly.urls import Endpoint

Vec3 = tuple[float, float, float]
PILOT_MODES = (Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED, Px4Mode.ACRO)


class LinkLostError(LinkError):
    """No telemetry from the vehicle for longer than the link-loss timeout."""


@dataclass(frozen=True, slots=True)
class FlyOptions:
    """How to fly (see ``flightcore fly --help``); times in s, altitudes in m above takeoff."""

    endpoint: Endpoint
    rate_hz: float = 50.0
    tlog: Path | None = None
    mission: bool = False
    takeoff_alt_m: float = 2.5
    heartbeat_timeout_s: float = 10.0
    health_timeout_s: float = 60.0   # design + sensor start-up on a slow or busy machine
    link_loss_s: float = 2.0
    link_wait_s: float = 15.0      # after a loss: keep asking for HOLD/LAND this long
    settle_s: float = 1.0
    descent_speed_m_s: float = 1.0
    descend_to_m: float | None = None      # default: the takeoff altitude
    sysid: int = 255
    compid: int = 190
    progress: bool | None = None
    target_sysid: int | None = None        # fly this vehicle (None: the first autopilot heard)


@dataclass(frozen=True, slots=True)
class FlightResult:
    """What happened: ``ok`` only when the whole flight ran and the vehicle is down."""

    ok: bool
    reason: str
    label: str
    mode: str
    phases: tuple[tuple[str, float], ...]
    error: ErrorStats
    duration_s: float
    landed: bool
    tlog: str | None
    setpoints_sent: int = 0
    extra: dict[str, float] = field(default_factory=dict)


class Commander:
    """Flies one ``Shape`` with ``FlyOptions``; ``run()`` returns a ``FlightResult``."""

    def __init__(self, shape: Shape, yaw_mode: YawMode, opts: FlyOptions,
                 out: TextIO = sys.stdout) -> None:
        self.shape, self.yaw_mode, self.opts, self.out = shape, yaw_mode, opts, out
        self.link = Link(opts.endpoint, sysid=opts.sysid, compid=opts.compid, tlog=opts.tlog,
                         target_sysid=opts.target_sysid)
        self.interrupts = InterruptLatch()
        self.link.poll_hook = self.interrupts.check     # every wait of the link polls Ctrl-C
        self.phases = PhaseClock(self._say)
        self.streamer = Streamer(self.link, opts.rate_hz)
        self.progress = Progress(enabled=opts.progress,
                                 log=None if opts.progress is False else self._say_plain)
        self.plan: Plan | None = None
        self.err_stats: ErrorStats = EMPTY
        self.extra: dict[str, float] = {}
        self.ground: Vec3 = (0.0, 0.0, 0.0)

    def _say_plain(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def _say(self, text: str) -> None:
        self.progress.finish()
        print(text, file=self.out, flush=True)

    # -- telemetry helpers -----------------------------------------------------------------
    def position(self) -> Vec3:
        """The vehicle's latest LOCAL_POSITION_NED [m] (LinkError before the first)."""
        m = self.link.tel.get("LOCAL_POSITION_NED")
        if m is None:
            raise LinkError("no LOCAL_POSITION_NED from the vehicle")
        return (m.x, m.y, m.z)

    def _yaw(self) -> float:
        att = self.link.tel.get("ATTITUDE")
        if att is not None:
            return float(att.yaw)
        gpi = self.link.tel.get("GLOBAL_POSITION_INT")
        if gpi is not None and gpi.hdg != 65535:
            return math.radians(gpi.hdg / 100.0)
        return 0.0

    def _landed_state(self) -> LandedState | None:
        ess = self.link.tel.get("EXTENDED_SYS_STATE")
        try:
            return None if ess is None else LandedState(ess.landed_state)
        except ValueError:
            return None

    def check_link(self) -> None:
        """Raise if Ctrl-C was pressed, telemetry has stopped or the setpoint stream failed."""
        self.interrupts.check()             # a Ctrl-C whose KeyboardInterrupt was lost
        age = self.link.age_s()
        if age > self.opts.link_loss_s:
            raise LinkLostError(f"link lost: no telemetry for {age:.1f} s")
        if self.streamer.error is not None:
            raise LinkError(f"setpoint stream failed: {self.streamer.error}")

    # -- run -------------------------------------------------------------------------------
    def run(self) -> FlightResult:
        with self.interrupts.installed():
            return self._run()

    def _run(self) -> FlightResult:
        t_start = time.monotonic()
        reason, ok, armed_once = "completed", False, False
        try:
            self.link.open()
            self._connect()
            self._health()
            armed_once = True
            self._arm_and_takeoff()
            if self.opts.mission:
                from tools.fly.mission import fly_mission
                self.err_stats, self.extra = fly_mission(self)
            else:
                self._offboard_track()
            self._hold_then_land()
            ok = True
        except KeyboardInterrupt:
            self.interrupts.acknowledge()
            reason = "interrupted (Ctrl-C)"
            if armed_once:
                self._say(f"fly: {reason}: holding and landing (Ctrl-C again to stop waiting)")
                self._recover_safely()
            else:
                self._say(f"fly: {reason}")
        except FlightcoreError as exc:
            reason = str(exc)
            self._say(f"fly: error: {reason}")
            if armed_once:
                self._recover_safely()
        except Exception:                      # our bug: still land, then show the traceback
            if armed_once:
                self._say("fly: internal error: holding and landing")
                self._recover_safely()
            raise
        finally:
            self.streamer.stop()
            self.progress.finish()
            self.link.close()
        landed = not self.link.tel.armed
        phases = tuple((p.value, round(t, 2)) for p, t in self.phases.times.items())
        return FlightResult(ok and landed, reason, self.shape.label,
                            "mission" if self.opts.mission else "offboard", phases,
                            self.err_stats, time.monotonic() - t_start, landed,
                            str(self.opts.tlog) if self.opts.tlog else None,
                            self.streamer.sent, self.extra)

    def _connect(self) -> None:
        ep = self.opts.endpoint
        with self.phases.run(Phase.CONNECT, f"waiting for a vehicle heartbeat on {ep}"):
            if not self.link.wait_for(lambda: self.link.tel.heartbeats > 0,
                                      self.opts.heartbeat_timeout_s):
                raise LinkError(f"no vehicle heartbeat on {ep} within "
                                f"{self.opts.heartbeat_timeout_s:g} s (is the vehicle running "
                                "and sending to this address?)")
            # raise (never lower) the rates that feed tracking error and landing detection
            # (PX4's GCS link sends both at 1 Hz; its API link at 30 and 5 Hz)
            for msg_id, hz in ((px4.MSG_LOCAL_POSITION_NED, 50.0),
                               (px4.MSG_POSITION_TARGET_LOCAL_NED, 50.0),
                               (px4.MSG_EXTENDED_SYS_STATE, 5.0)):
                self.link.request_interval(msg_id, hz)
        self._say(f"fly: vehicle sysid {self.link.tel.sysid} compid {self.link.tel.compid}, "
                  f"mode {self.link.mode_name()}")

    def _health_problems(self) -> list[str]:
        tel = self.link.tel
        problems = []
        ss = tel.get("SYS_STATUS")
        if ss is None:
            problems.append("no SYS_STATUS")
        else:
            present = ss.onboard_control_sensors_present & ss.onboard_control_sensors_enabled
            bad = present & ~ss.onboard_control_sensors_health
            names = {px4.SENSOR_GYRO: "gyro", px4.SENSOR_ACCEL: "accel", px4.SENSOR_MAG: "mag",
                     px4.SENSOR_GPS: "gps", px4.SENSOR_PREARM: "pre-arm checks"}
            problems += [f"{n} unhealthy" for bit, n in names.items() if bad & bit]
        item = tel.latest.get("LOCAL_POSITION_NED")
        if item is None or time.monotonic() - item[1] > 2.0:
            problems.append("no local position (LOCAL_POSITION_NED)")
        if self.opts.mission and tel.get("GLOBAL_POSITION_INT") is None:
            problems.append("no global position (GLOBAL_POSITION_INT)")
        return problems

    def _health(self) -> None:
        with self.phases.run(Phase.HEALTH, "waiting for sensors and position"):
            if not self.link.wait_for(lambda: not self._health_problems(),
                                      self.opts.health_timeout_s, poll_s=0.1):
                raise LinkError("vehicle not ready after "
                                f"{self.opts.health_timeout_s:g} s: "
                                + "; ".join(self._health_problems()))
            if self.link.tel.armed:
                raise LinkError("vehicle is already armed: land and disarm it first")
            self.ground = self.position()

    def _home_amsl_m(self) -> float:
        home = self.link.tel.get("HOME_POSITION")
        if home is not None:
            return home.altitude / 1000.0
        gpi = self.link.tel.get("GLOBAL_POSITION_INT")
        if gpi is not None:
            return (gpi.alt - gpi.relative_alt) / 1000.0
        return math.nan

    def _arm_and_takeoff(self) -> None:
        link = self.link
        with self.phases.run(Phase.ARM, "arming"):
            if link.command(Cmd.COMPONENT_ARM_DISARM, 1, check=False) is not Result.ACCEPTED:
                link.set_mode(Px4Mode.HOLD, check=False, confirm_s=2.0)
                link.command(Cmd.COMPONENT_ARM_DISARM, 1)
            # PX4 is armed when it ACKs; the heartbeat (1 Hz) is checked during takeoff
        alt = self.opts.takeoff_alt_m
        target_d = self.ground[2] - alt
        with self.phases.run(Phase.TAKEOFF, f"taking off to {alt:g} m"):
            # PX4 takes off at least MIS_TAKEOFF_ALT above the vehicle (navigator takeoff):
            # set it, as MAVSDK's set_takeoff_altitude does, then take off to it
            self._set_takeoff_alt(alt)
            link.command(Cmd.NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                         self._home_amsl_m() + alt)
            t_cmd = time.monotonic()
            deadline = t_cmd + alt / 0.5 + 15.0
            steady_since, seen_armed = math.inf, False
            while True:
                self.check_link()
                m = link.tel.get("LOCAL_POSITION_NED")
                now = time.monotonic()
                at_alt = m is not None and abs(m.z - target_d) < 0.3 and abs(m.vz) < 0.3
                steady_since = min(steady_since, now) if at_alt else math.inf
                if now - steady_since > 0.5 and link.tel.armed:
                    break
                seen_armed |= link.tel.armed
                if not link.tel.armed and (seen_armed or now - t_cmd > 3.0):
                    raise LinkError("vehicle disarmed during takeoff" if seen_armed else
                                    "vehicle accepted ARM but its heartbeat does not show armed")
                if now > deadline:
                    raise LinkError(f"takeoff did not reach {alt:g} m in time")
                time.sleep(0.05)

    def _set_takeoff_alt(self, alt: float) -> None:
        """PARAM_SET MIS_TAKEOFF_ALT = ``alt`` [m], confirmed by its PARAM_VALUE (2 s)."""
        link = self.link
        name = b"MIS_TAKEOFF_ALT"
        for _ in range(3):
            link.send("param_set_send", *link.target, name, alt, 9)    # MAV_PARAM_TYPE_REAL32
            if link.wait_for(lambda: _param_is(link.tel.get("PARAM_VALUE"), "MIS_TAKEOFF_ALT",
                                               alt), 0.7):
                return

    def hold_source(self, pos: Vec3, yaw: float) -> Callable[[float], Setpoint]:
        sp = Setpoint(pos, yaw_rad=yaw)
        return lambda _t: sp

    def _offboard_track(self) -> None:
        link = self.link
        hover, yaw0 = self.position(), self._yaw()
        plan = self.plan = anchor(self.shape, hover, self.ground, self.yaw_mode)
        with self.phases.run(Phase.OFFBOARD, "streaming setpoints, switching to OFFBOARD"):
            self.streamer.start(self.hold_source(hover, yaw0))
            time.sleep(max(0.5, 10 * self.streamer.period_s))
            if not link.set_mode(Px4Mode.OFFBOARD, check=False):
                time.sleep(0.5)
                link.set_mode(Px4Mode.OFFBOARD)
        source = SetpointSource(plan, yaw0)
        total = plan.duration_s + self.opts.settle_s
        with self.phases.run(Phase.TRACK, f"flying {plan.label} ({plan.duration_s:.1f} s)"):
            samples: list[PosSample] = []
            targets: list[PosSample] = []
            with link.tel.lock:
                link.tel.recording, link.tel.targets = samples, targets
            t0 = time.monotonic()
            self.streamer.set_source(lambda now: source(now - t0))
            max_err, left_since = 0.0, math.inf
            while (t := time.monotonic() - t0) < total:
                self.check_link()
                mode = link.tel.mode
                left_since = min(left_since, t) if mode is not Px4Mode.OFFBOARD else math.inf
                if t - left_since > 2.5:      # heartbeats (mode) come at 1 Hz
                    self.streamer.stop()
                    raise LinkError(f"vehicle left OFFBOARD (now {link.mode_name()})")
                item = link.tel.latest.get("LOCAL_POSITION_NED")
                if item is not None:
                    m, t_rx = item
                    err = math.dist((m.x, m.y, m.z), plan.traj(max(t_rx - t0, 0.0)).pos_ned_m)
                    max_err = max(max_err, err)
                    self.progress.update(plan.label, t, total, err, max_err)
                time.sleep(0.05)
            self.progress.finish()
            with link.tel.lock:
                link.tel.recording = link.tel.targets = None
            with link.tel.lock:
                clock_samples = list(link.tel.clock)
            ts, errs, clock = errors(samples, lambda pt: plan.traj(pt).pos_ned_m, t0, t0 + total,
                                     clock_samples)
            self.err_stats = stats(ts, errs, clock)
            tgt = against_targets(samples, targets)
            if tgt.samples:
                self.extra.update(target_rmse_m=tgt.rmse_m, target_max_error_m=tgt.max_error_m,
                                  target_samples=float(tgt.samples))
        self._descend()

    def _descend(self) -> None:
        """Still in OFFBOARD: come straight down to the takeoff altitude if far above it.

        Landing from high up at the vehicle's land speed (PX4 MPC_LAND_SPEED 0.7 m/s) is slow;
        a minimum-jerk descent at ``descent_speed_m_s`` average is much quicker.
        """
        last = self.streamer.last
        if last is None:
            return
        n, e, d = last.pos_ned_m
        alt = self.opts.descend_to_m or self.opts.takeoff_alt_m
        target_d = self.ground[2] - alt
        if d > target_d - 1.0:
            return
        leg = transit((n, e, d), (n, e, target_d), self.opts.descent_speed_m_s, last.yaw_rad)
        with self.phases.run(Phase.DESCEND, f"descending {target_d - d:.1f} m to {alt:g} m at "
                                            f"{self.opts.descent_speed_m_s:g} m/s average in "
                                            "OFFBOARD"):
            t0 = time.monotonic()

            def source(now: float) -> Setpoint:
                f = leg(now - t0)
                return Setpoint(f.pos_ned_m, f.vel_ned_m_s, f.acc_ned_m_s2, last.yaw_rad, 0.0)

            self.streamer.set_source(source)
            while time.monotonic() - t0 < leg.duration_s + 0.5:
                self.check_link()
                if self.link.tel.mode is not Px4Mode.OFFBOARD and time.monotonic() - t0 > 1.5:
                    raise LinkError(f"vehicle left OFFBOARD (now {self.link.mode_name()})")
                time.sleep(0.05)

    def _hold_then_land(self) -> None:
        with self.phases.run(Phase.HOLD, "switching to HOLD"):
            if self.streamer.running and self.streamer.last is not None:
                last = self.streamer.last
                self.streamer.set_source(self.hold_source(last.pos_ned_m, last.yaw_rad))
            self.link.set_mode(Px4Mode.HOLD, check=False)
            self.streamer.stop()
        self._land()

    def _land(self) -> None:
        link = self.link
        with self.phases.run(Phase.LAND, "landing"):
            if link.tel.mode is not Px4Mode.LAND:
                res = link.command(Cmd.NAV_LAND, check=False)
                if res is not Result.ACCEPTED:
                    link.set_mode(Px4Mode.LAND)
            height = max(self.ground[2] - self.position()[2], 0.0)
            deadline = time.monotonic() + height / 0.4 + 20.0
            landed_at, disarm_sent = math.inf, False
            while link.tel.armed:
                self.check_link()
                now = time.monotonic()
                ls = self._landed_state()
                on_ground = ls is LandedState.ON_GROUND if ls is not None else (
                    abs(self.position()[2] - self.ground[2]) < 0.2)
                landed_at = min(landed_at, now) if on_ground else math.inf
                if now - landed_at > 0.5 and not disarm_sent:   # down: disarm (PX4 would
                    disarm_sent = True                           # after COM_DISARM_LAND)
                    link.command(Cmd.COMPONENT_ARM_DISARM, 0, check=False)
                if now - landed_at > 5.0:
                    link.command(Cmd.COMPONENT_ARM_DISARM, 0, check=False)
                    landed_at = now
                if now > deadline:
                    raise LinkError("vehicle did not land and disarm in time")
                time.sleep(0.05)

    def _recover_safely(self) -> None:
        """Hold and land after a failure; never leaves the stream running unobserved."""
        try:
            self.streamer.set_source(self.hold_source(self.position(), self._yaw()))
        except LinkError:
            self.streamer.stop()
        try:
            if self.link.age_s() > self.opts.link_loss_s:
                self.streamer.stop()
                self._wait_for_link(self.opts.link_wait_s)
            if self.link.tel.armed:
                self._hold_then_land()
        except KeyboardInterrupt:
            self.interrupts.acknowledge()
            self._say("fly: stopped waiting; the vehicle's offboard-loss failsafe holds and "
                      "lands it")
        except FlightcoreError as exc:
            self._say(f"fly: recovery: {exc}; the vehicle's failsafe holds and lands it")
        finally:
            self.streamer.stop()

    def _wait_for_link(self, timeout_s: float) -> None:
        """Ask for HOLD and LAND once a second while waiting for telemetry to come back."""
        self._say("fly: link lost: stream stopped; asking the vehicle to hold and land")
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            main, sub = Px4Mode.HOLD.value
            self.link.command_nowait(Cmd.DO_SET_MODE, px4.MAV_MODE_FLAG_CUSTOM, main, sub)
            self.link.command_nowait(Cmd.NAV_LAND)
            if self.link.wait_for(lambda: self.link.age_s() < 0.5, 1.0):
                self._say("fly: link back")
                return
        raise LinkLostError(f"no telemetry for {timeout_s:g} s more")


def _param_is(msg: Any, name: str, value: float) -> bool:
    return msg is not None and msg.param_id == name and abs(msg.param_value - value) < 1e-3
