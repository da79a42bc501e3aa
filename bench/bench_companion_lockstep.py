"""Companion mode in lockstep: the systematic error of flying by attitude setpoints, no link.

``.venv/bin/python -m bench companion_lockstep [--json]`` (about 2 minutes, any load: nothing
here reads a clock). One ``bridge.lockstep`` vehicle per flight (the vehicle core
``flightcore sitl`` runs, PX4's SET_ATTITUDE_TARGET semantics included) flies the paper helix
(the demo's 20 s) on

- ``fly``: SET_POSITION_TARGET_LOCAL_NED at 50 Hz (position, velocity, acceleration: what
  ``flightcore fly`` sends), the vehicle's own position loop;
- ``companion``: ``bridge.companion.pilot.Pilot`` at 50 and 100 Hz on the vehicle's ODOMETRY and
  HIGHRES_IMU (every attitude tick, zero latency), SET_ATTITUDE_TARGET to the vehicle;
- ``companion, no lead``: the same with the held target turned only to mid-period (the lead of
  PX4's P attitude loop, 1 / P, left out): the error term that does not shrink with the rate.

RMSE of the true position against the trajectory at the same vehicle time, every 2 ms. With
the link and the scheduler out of the picture, what is left is how the autopilot applies an
attitude setpoint (held per period, roll/pitch rates dropped, thrust normalised by
MPC_THR_HOVER) against its own cascade.
"""

from __future__ import annotations

import json
import math
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.companion import estimate as est
from bridge.companion import thrust
from bridge.companion.inner import GainSource, InnerLoop
from bridge.companion.pilot import Pilot
from bridge.lockstep import Lockstep
from bridge.params import airframe_params
from bridge.streams import BUILDERS
from flightcore.config import load_controller
from flightcore.params import load_vehicle
from flightcore.stages import PositionTarget
from tools.fly.plan import Plan, SetpointSource, TrajectorySpec, YawMode, anchor, resolve

HELIX_S = 20.0
HOVER_NED_M = (0.0, 0.0, -2.0)
FLY_HZ = 50.0
JERK_DT_S = 0.004
ESTIMATE_IDS = (mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_HIGHRES_IMU)
NO_LEAD = InnerLoop(math.inf, math.inf, GainSource.MODEL)     # 1 / P = 0: mid-period only


class Flight(NamedTuple):
    """One lockstep flight: what flew it and its tracking error [m]."""

    label: str
    rate_hz: float
    rmse_m: float
    max_error_m: float


def _position_msg(t_s: float, sp: Any) -> Any:
    return mav.MAVLink_set_position_target_local_ned_message(
        int(t_s * 1000.0), 1, 1, mav.MAV_FRAME_LOCAL_NED, 0, *sp.pos_ned_m, *sp.vel_ned_m_s,
        *sp.acc_ned_m_s2, sp.yaw_rad, sp.yaw_rate_rad_s)


def _hover_msg(t_s: float) -> Any:
    return mav.MAVLink_set_position_target_local_ned_message(
        int(t_s * 1000.0), 1, 1, mav.MAV_FRAME_LOCAL_NED, 0, *HOVER_NED_M, 0, 0, 0, 0, 0, 0, 0, 0)


def airborne() -> Lockstep:
    """A lockstep vehicle hovering at HOVER_NED_M in OFFBOARD (stream, switch, arm, settle)."""
    ls = Lockstep()
    v = ls.vehicle
    for _ in range(50):
        ls.send(_hover_msg(v.t))
        ls.run(0.02)
    for cmd, p1, p2 in ((mav.MAV_CMD_DO_SET_MODE, 1, 6), (mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)):
        ls.send(mav.MAVLink_command_long_message(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0))
    for _ in range(300):
        ls.send(_hover_msg(v.t))
        ls.run(0.02)
    return ls


def _intake(state: est.IntakeState, ls: Lockstep) -> est.IntakeState:
    """The vehicle's ODOMETRY and HIGHRES_IMU of now, into the companion's intake."""
    for msg_id in ESTIMATE_IDS:
        for part in est.decode(BUILDERS[msg_id](ls.vehicle.snapshot), 0.0):
            state = est.intake(state, part)
    return state


def _target(src: SetpointSource, t_s: float) -> PositionTarget:
    sp = src(t_s)
    a1, a0 = src(t_s + JERK_DT_S).acc_ned_m_s2, src(t_s - JERK_DT_S).acc_ned_m_s2
    jerk = (
        (a1[0] - a0[0]) / (2 * JERK_DT_S), (a1[1] - a0[1]) / (2 * JERK_DT_S),
        (a1[2] - a0[2]) / (2 * JERK_DT_S))
    return PositionTarget(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, jerk, sp.yaw_rad,
                          sp.yaw_rate_rad_s)


def fly(label: str, rate_hz: float, inner: InnerLoop | None = None,
        companion: bool = True, helix_s: float = HELIX_S) -> Flight:
    """Fly the helix once; ``companion=False`` sends position setpoints instead."""
    ls = airborne()
    v = ls.vehicle
    shape = resolve(TrajectorySpec("paper-helix", helix_s))
    plan: Plan = anchor(shape, v.sim.est.pos_ned_m, (0.0, 0.0, 0.0), YawMode.HOLD)
    src = SetpointSource(plan, 0.0)
    model = load_vehicle()
    hover = airframe_params(model)[0].default
    scale = thrust.from_param(float(hover), model)
    assert scale is not None
    pilot = Pilot(load_controller("default"), model, scale, rate_hz, inner)
    intake = _intake(est.IntakeState(), ls)
    ticks = round(v.config.attitude_hz / rate_hz)
    tick_s = 1.0 / v.config.attitude_hz
    t0 = v.t
    sq, worst, n = 0.0, 0.0, 0
    while v.t - t0 < plan.duration_s:
        t = v.t - t0
        if companion:
            c = pilot.step(_target(src, t), intake, v.t).cmd
            ls.send(mav.MAVLink_set_attitude_target_message(
                int(v.t * 1000.0), 1, 1, c.type_mask, list(c.q_ned_frd), *c.rate_frd_rad_s,
                c.thrust))
        else:
            ls.send(_position_msg(v.t, src(t)))
        for _ in range(ticks):
            ls.run(tick_s)
            intake = _intake(intake, ls)
            err = math.dist(v.sim.est.pos_ned_m, plan.traj(v.t - t0).pos_ned_m)
            sq, worst, n = sq + err * err, max(worst, err), n + 1
    return Flight(label, rate_hz, math.sqrt(sq / n), worst)


def main(argv: list[str] | None = None) -> None:
    as_json = "--json" in (argv or [])
    flights = [fly("fly", FLY_HZ, companion=False),
               fly("companion", 50.0), fly("companion", 100.0),
               fly("companion, no lead", 50.0, NO_LEAD), fly("companion, no lead", 100.0, NO_LEAD)]
    base = flights[0].rmse_m
    doc = {"helix_s": HELIX_S, "flights": [dict(f._asdict(), ratio=f.rmse_m / base)
                                           for f in flights]}
    if as_json:
        print(json.dumps(doc, indent=2))
        return
    print(f"paper helix {HELIX_S:g} s in lockstep (no link, no clock): RMSE against the "
          "trajectory at vehicle time")
    for f in flights:
        print(f"  {f.label:20s} @{f.rate_hz:3.0f} Hz  RMSE {f.rmse_m * 1000:6.2f} mm  "
              f"max {f.max_error_m * 1000:6.2f} mm  ratio {f.rmse_m / base:5.2f}x")
