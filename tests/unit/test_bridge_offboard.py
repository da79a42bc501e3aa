"""Offboard: type_mask semantics, frames, extrapolation, attitude targets, bad input."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode
from bridge.offboard import Reject, decode_position_target
from flightcore.frames import euler_to_quat
from flightcore.stages import Estimate

NAN, INF = math.nan, math.inf
POS_YAW = 0x09F8           # MAVSDK position + yaw
VEL = 0x0DC7               # velocity only, no yaw
YAW_IGNORE = mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
POS_VEL_ACC = 0x0C00       # position + velocity + acceleration, yaw ignored, yaw rate ignored
LEVEL = (0.0, 0.0, 0.0)
EST = Estimate((1.0, 2.0, -3.0), (0.5, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0))


def _msg(mask: int, frame: int = 1, pos=(1.0, 2.0, -3.0), vel=(0.0, 0.0, 0.0),
         acc=(0.0, 0.0, 0.0), yaw: float = 0.0, rate: float = 0.0):
    return mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *pos, *vel,
                                                             *acc, yaw, rate)


def test_decode_masks() -> None:
    sp = decode_position_target(_msg(POS_YAW, yaw=0.3), 0.0, LEVEL)
    assert not isinstance(sp, Reject)
    t = sp.target(0.5, EST, 1.0, 1.0)
    assert t.pos_ned_m == (1.0, 2.0, -3.0) and t.yaw_rad == 0.3
    assert t.vel_ned_m_s == (0.0, 0.0, 0.0)
    sp = decode_position_target(_msg(VEL, vel=(1.0, -1.0, 0.5)), 0.0, LEVEL)
    t = sp.target(0.0, EST, 1.0, 1.0)
    assert t.pos_ned_m == EST.pos_ned_m            # velocity-only: no position error
    assert t.vel_ned_m_s == (1.0, -1.0, 0.5)
    assert t.yaw_rad == 1.0                        # yaw held when yaw and yaw rate ignored


def test_extrapolation_with_velocity_and_acceleration() -> None:
    sp = decode_position_target(_msg(POS_VEL_ACC, pos=(0.0, 0.0, -2.0), vel=(1.0, 0.0, 0.0),
                                     acc=(0.0, 2.0, 0.0)), 10.0, LEVEL)
    t = sp.target(10.5, EST, 0.0, 1.0)
    assert t.pos_ned_m == pytest.approx((0.5, 0.25, -2.0))
    assert t.vel_ned_m_s == pytest.approx((1.0, 1.0, 0.0))
    t_far = sp.target(20.0, EST, 0.0, 1.0)         # capped at the loss horizon
    assert t_far.pos_ned_m == pytest.approx((1.0, 1.0, -2.0))


def test_body_ned_rotates_velocity_by_yaw() -> None:
    sp = decode_position_target(_msg(VEL, frame=8, vel=(1.0, 0.0, 0.0)), 0.0,
                                (0.0, 0.0, math.pi / 2))
    t = sp.target(0.0, EST, 0.0, 1.0)
    assert t.vel_ned_m_s == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


@pytest.mark.parametrize(("msg", "why"), [
    (_msg(POS_YAW, pos=(NAN, 0.0, -1.0)), Reject.NON_FINITE),
    (_msg(POS_YAW, pos=(INF, 0.0, -1.0)), Reject.NON_FINITE),
    (_msg(POS_YAW, pos=(1e6, 0.0, -1.0)), Reject.OUT_OF_RANGE),
    (_msg(VEL, vel=(0.0, 200.0, 0.0)), Reject.OUT_OF_RANGE),
    (_msg(POS_YAW, yaw=NAN), Reject.NON_FINITE),
    (_msg(POS_YAW, frame=7), Reject.FRAME),
    (_msg(POS_YAW, frame=0), Reject.FRAME),
    (_msg(POS_VEL_ACC | 0x200), Reject.FORCE),          # force with an acceleration
    (_msg(0x0DFF), Reject.EMPTY),
    (_msg(0x01FF), Reject.EMPTY),                       # yaw only: nothing to fly (PX4)
])
def test_bad_setpoints_rejected(msg, why) -> None:
    assert decode_position_target(msg, 0.0, LEVEL) is why


def test_ignored_fields_may_be_nan() -> None:
    sp = decode_position_target(_msg(POS_YAW, vel=(NAN, NAN, NAN), acc=(INF, 0, 0), rate=NAN),
                                0.0, LEVEL)
    assert not isinstance(sp, Reject)


def _offboard_hover(sim: Lockstep, z: float = -2.0, seconds: float = 4.0) -> None:
    sim.position_target(pos=(0.0, 0.0, z))
    assert sim.command(176, 1, 6, 0) == 0
    assert sim.command(400, 1) == 0
    for _ in range(round(seconds / 0.05)):
        sim.position_target(pos=(0.0, 0.0, z))
        sim.run(0.05)


def test_velocity_setpoints_fly_at_that_velocity() -> None:
    sim = Lockstep()
    _offboard_hover(sim)
    v = sim.vehicle
    for _ in range(60):
        sim.position_target(vel=(1.0, 0.0, 0.0), type_mask=VEL)
        sim.run(0.05)
    assert v.est.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.05)
    assert abs(v.est.pos_ned_m[2] + 2.0) < 0.1


@pytest.mark.parametrize("frame", [mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED])
def test_velocity_step_neither_climbs_nor_rocks(frame: int) -> None:
    """A 1 m/s forward step from hover, yaw ignored, as the PX4 conformance test sends it:
    the vehicle does not climb, roll or turn, and settles. (With a mixer that raised the
    collective to make room for the pitch torque, it climbed at 0.8 m/s, rolled and turned
    0.3 rad, and in BODY_NED, whose velocity is rotated by the pitch too, rocked +-40 deg for
    as long as the stream lasted.) In BODY_NED a nose-down pitch points the body-forward
    velocity down (and nose-up, up), so there it sinks and climbs while the pitch lasts, as
    PX4's rotation has it."""
    sim = Lockstep()
    _offboard_hover(sim)
    v = sim.vehicle
    vz, roll_yaw, pitch, tilt = [], [], [], []
    for k in range(60):
        sim.position_target(vel=(1.0, 0.0, 0.0), type_mask=VEL | YAW_IGNORE, frame=frame)
        for _ in range(5):
            sim.run(0.01)
            vz.append(v.est.vel_ned_m_s[2])
            roll_yaw.append(max(abs(v.est.euler_rad[0]), abs(v.est.euler_rad[2])))
            pitch.append(abs(v.est.euler_rad[1]))
            if k >= 30:
                tilt.append(max(abs(a) for a in v.est.euler_rad[:2]))
    if frame == mav.MAV_FRAME_LOCAL_NED:
        assert max(abs(x) for x in vz) < 0.2                  # no climb, no sink
    assert max(roll_yaw) < 0.05
    # an S-curve at MPC_ACC_HOR 3 m/s^2 needs 17 deg; an acceleration step took 32 deg in
    # LOCAL_NED and 50 deg in BODY_NED (and flipped the vehicle under load)
    assert max(pitch) < 0.45
    assert max(tilt) < 0.1                                    # settled: no rocking
    assert v.est.vel_ned_m_s[0] == pytest.approx(1.0, abs=0.05)


def test_velocity_shaper_is_an_s_curve() -> None:
    """A velocity step: the reference's acceleration is limited (3 m/s^2) and changes at a
    limited jerk (8 m/s^3), and it lands on the velocity without overshoot; a velocity that
    ramps slower than the limits is followed with the lag the jerk limit leaves, a^2/(2j)."""
    from bridge.offboard import VelocityShaper
    sh, dt, acc_max, jerk = VelocityShaper(), 0.01, 3.0, 8.0
    vs, accs = [], []
    for _ in range(200):
        a = sh._accelerate(0, 2.0, dt, acc_max, jerk)
        sh.v[0] += a * dt
        vs.append(sh.v[0])
        accs.append(a)
    assert max(accs) == pytest.approx(acc_max)
    jumps = [abs(b - a) for a, b in zip([0.0, *accs], accs, strict=False)]
    assert len([x for x in jumps if x > jerk * dt + 1e-12]) <= 1   # but the step that lands
    assert max(jumps) <= 1.1 * jerk * dt
    assert max(vs) <= 2.0 + 1e-9 and vs[-1] == pytest.approx(2.0, abs=1e-9)
    sh = VelocityShaper()
    ramp = 1.0                                   # the wanted velocity grows at 1 m/s^2
    for k in range(300):
        a = sh._accelerate(0, ramp * k * dt, dt, acc_max, jerk)
        sh.v[0] += a * dt
    lag = ramp * 299 * dt - sh.v[0]
    assert 0.0 < lag < ramp ** 2 / (2 * jerk) + 0.02


def test_yaw_rate_setpoint() -> None:
    sim = Lockstep()
    _offboard_hover(sim)
    for _ in range(40):
        sim.position_target(pos=(0.0, 0.0, -2.0), yaw_rate=0.5, type_mask=0x05F8)
        sim.run(0.05)
    assert sim.vehicle.est.rate_frd_rad_s[2] == pytest.approx(0.5, abs=0.05)


def test_attitude_target_quaternion_and_thrust() -> None:
    sim = Lockstep()
    _offboard_hover(sim)
    v = sim.vehicle
    P = v.setup.airframe
    hover = P.mass_kg * P.gravity_m_s2 / P.max_thrust_n
    q = euler_to_quat(0.0, 0.0, 0.4)
    for _ in range(30):
        sim.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, list(q), 0, 0, 0,
                                                         hover))
        sim.run(0.05)
    assert v.est.euler_rad[2] == pytest.approx(0.4, abs=0.02)
    assert abs(v.est.vel_ned_m_s[2]) < 0.3
    for _ in range(10):                                        # body rates only
        sim.send(mav.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0, 0,
                                                         0.3, hover))
        sim.run(0.05)
    assert v.est.rate_frd_rad_s[2] == pytest.approx(0.3, abs=0.05)
    assert v.mode is FlightMode.OFFBOARD


@pytest.mark.parametrize("bad", [
    dict(q=[NAN, 0, 0, 0]), dict(q=[2.0, 0, 0, 0]), dict(thrust=1.5), dict(thrust=INF),
    dict(rate=NAN, mask=128), dict(rate=1e3, mask=128),
])
@pytest.mark.slow
def test_bad_attitude_targets_are_counted_and_ignored(bad: dict) -> None:  # type: ignore[type-arg]
    sim = Lockstep()
    _offboard_hover(sim, seconds=3.0)
    v = sim.vehicle
    before = v.stats["bad_input"]
    for _ in range(20):
        sim.send(mav.MAVLink_set_attitude_target_message(
            0, 1, 1, bad.get("mask", 7), bad.get("q", [1, 0, 0, 0]), 0, 0, bad.get("rate", 0),
            bad.get("thrust", 0.2)))
        sim.position_target(pos=(0.0, 0.0, -2.0))
        sim.run(0.05)
    assert v.stats["bad_input"] - before == 20
    assert math.dist(v.est.pos_ned_m, (0.0, 0.0, -2.0)) < 0.05


@pytest.mark.slow
def test_global_int_setpoint_flies_to_lat_lon() -> None:
    sim = Lockstep()
    _offboard_hover(sim)
    lat = 47.397742 + 3.0 / 111319.49
    for _ in range(120):
        sim.send(mav.MAVLink_set_position_target_global_int_message(
            0, 1, 1, 6, 0x09F8, round(lat * 1e7), round(8.545594 * 1e7), 2.5, 0, 0, 0, 0, 0, 0,
            0.0, 0.0))
        sim.run(0.05)
    assert math.dist(sim.vehicle.est.pos_ned_m, (3.0, 0.0, -2.5)) < 0.1
    sim.send(mav.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 3, 0x09F8, 0, 0, 2.5, 0, 0, 0, 0, 0, 0, 0.0, 0.0))       # float frame: no
    assert sim.vehicle.stats["bad_global_target_frame"] == 1


def test_jerk_from_sender_time_or_arrival_and_bunching() -> None:
    def sp(t_s: float, ms: int, ax: float):
        m = _msg(POS_VEL_ACC, acc=(ax, 0.0, 0.0))
        m.time_boot_ms = ms
        out = decode_position_target(m, t_s, LEVEL)
        assert not isinstance(out, Reject)
        return out
    a = sp(1.0, 1000, 0.0)
    b = sp(1.001, 1020, 0.2).with_jerk_from(a)          # bunched arrival, sender 20 ms apart
    assert b.jerk[0] == pytest.approx(10.0)
    c = sp(1.0, 0, 0.0)
    d = sp(1.02, 0, 0.2).with_jerk_from(c)              # no sender time: arrival spacing
    assert d.jerk[0] == pytest.approx(10.0)
    e = sp(1.021, 0, 5.0).with_jerk_from(d)             # bunched, no sender time: kept
    assert e.jerk == d.jerk


def test_attitude_target_thrust_semantics_follow_px4() -> None:
    """MavlinkReceiver::handle_message_set_attitude_target: thrust ignored = 0 (zero-filled),
    THRUST_BODY_SET takes -thrust_body[2], a yaw-rate-only target is nothing."""
    import struct

    from bridge.offboard import AttitudeSetpoint, Reject, decode_attitude_target
    from tests.mavraw import with_extension
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mav.MAVLink(None)

    def decoded(mask: int, thrust: float, body: tuple[float, float, float] | None = None,
                yaw_rate: float = 0.0) -> AttitudeSetpoint | Reject:
        msg = mav.MAVLink_set_attitude_target_message(0, 1, 1, mask, [1, 0, 0, 0], 0, 0,
                                                      yaw_rate, thrust)
        raw = with_extension(msg, gcs, struct.pack("<3f", *body)) if body is not None \
            else bytes(msg.pack(gcs))
        return decode_attitude_target(parser.parse_buffer(raw)[0], 1.0)

    sp = decoded(7, 0.4)
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust == pytest.approx(0.4)
    sp = decoded(7 | 64, 0.4)
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust == 0.0
    sp = decoded(7 | 32, 0.0, (0.0, 0.0, -0.3))
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust == pytest.approx(0.3)
    sp = decoded(3, 0.4, yaw_rate=0.2)              # attitude + yaw-rate feed-forward
    assert isinstance(sp, AttitudeSetpoint) and sp.rate_frd_rad_s == (0.0, 0.0,
                                                                       pytest.approx(0.2))
    assert decoded(128 | 1 | 2, 0.4, yaw_rate=0.5) is Reject.EMPTY
