"""Bad input on every handled message: ignored or NACK'd, counted, flight undisturbed."""

from __future__ import annotations

import math
import os

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode

NAN, INF = math.nan, math.inf
I32 = 0x7FFFFFFF


def _cl(cmd: int, *p: float) -> mav.MAVLink_command_long_message:
    ps = list(p) + [NAN] * (7 - len(p))
    return mav.MAVLink_command_long_message(1, 1, cmd, 0, *ps)


def _ci(cmd: int, frame: int, *p: float, x: int = I32, y: int = I32, z: float = NAN
        ) -> mav.MAVLink_command_int_message:
    ps = list(p) + [NAN] * (4 - len(p))
    return mav.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *ps, x, y, z)


BAD_MESSAGES = [
    # commands: NaN / inf / out of range -> DENIED (counted)
    _cl(400, NAN), _cl(400, INF), _cl(400, 0.5), _cl(400, 7.0),
    _cl(176, NAN, NAN, NAN), _cl(176, 1, INF), _cl(176, 1, 99, 0), _cl(176, 1e9, 4, 3),
    _cl(512, NAN), _cl(512, -1), _cl(512, INF), _cl(512, 1e12), _cl(512, 0.5),
    _cl(511, 30, INF), _cl(511, NAN, 1000), _cl(511, 30, 1e30),
    _cl(224, NAN), _cl(224, -3), _cl(224, 1e9),
    _cl(178, 1, NAN), _cl(178, 1, -2), _cl(178, 1, 1e6),
    _cl(22, NAN, NAN, NAN, NAN, 91.0, 8.5, 500.0),
    _cl(22, NAN, NAN, NAN, NAN, NAN, NAN, 1e9),
    _ci(192, 6, -1, 1, 0, NAN, x=round(95e7), y=0, z=10.0),
    _ci(192, 6, -1, 1, 0, 1e9, x=474000000, y=85400000, z=10.0),
    _ci(192, 6, -1, 1, 0, NAN, x=474000000, y=I32, z=10.0),
    _ci(192, 6, -1, 1, 0, NAN, x=474000000, y=85400000, z=1e7),
    # setpoints: NaN, inf, out of range, unknown frame, force, bad quaternion / thrust
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x09F8, NAN, 0, -2, 0, 0, 0,
                                                      0, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x09F8, 0, INF, -2, 0, 0, 0,
                                                      0, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x09F8, 0, 0, -2e9, 0, 0, 0,
                                                      0, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 13, 0x09F8, 0, 0, -2, 0, 0, 0,
                                                      0, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0C00, 0, 0, -2, 0, 0, 0,
                                                      1e4, 0, 0, 0, 0),
    mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0BF8, 0, 0, -2, 0, 0, 0,
                                                      0, 0, 0, NAN, 0),
    mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, [NAN, 0, 0, 0], 0, 0, 0, 0.2),
    mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, [0, 0, 0, 0], 0, 0, 0, 0.2),
    mav.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, -1.0),
    mav.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], INF, 0, 0, 0.2),
    # parameters
    mav.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", NAN, 9),
    mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", INF, 9),
    mav.MAVLink_param_set_message(1, 1, b"FC_LQR_QZ_P", -1.0, 9),
    mav.MAVLink_param_set_message(1, 1, b"FC_TILT_MAX", 120.0, 9),
    mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 1e30, 6),
    # missions
    mav.MAVLink_mission_count_message(1, 1, 60000, 0),
    mav.MAVLink_mission_set_current_message(1, 1, 999),
    mav.MAVLink_mission_request_int_message(1, 1, 999, 0),
]

IGNORED_QUIETLY = [
    mav.MAVLink_param_request_read_message(1, 1, b"", 31000),
    mav.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9),
    mav.MAVLink_mission_item_int_message(1, 1, 5, 6, 16, 0, 1, 0, 0, 0, 0, 1, 1, 1.0, 0),
    mav.MAVLink_file_transfer_protocol_message(0, 1, 1, [0] * 251),
    mav.MAVLink_set_mode_message(1, 1, 0x7F7F0000),
    mav.MAVLink_timesync_message(-5, -5),
]


@pytest.fixture(scope="module")
def hovering() -> Lockstep:
    sim = Lockstep()
    sim.position_target(pos=(1.0, 0.0, -2.0))
    sim.command(176, 1, 6, 0)
    sim.command(400, 1)
    for _ in range(100):
        sim.position_target(pos=(1.0, 0.0, -2.0))
        sim.run(0.05)
    return sim


def _fly_with(sim: Lockstep, msgs: list, repeat: int = 3) -> None:  # type: ignore[type-arg]
    for _ in range(repeat):
        for m in msgs:
            sim.position_target(pos=(1.0, 0.0, -2.0))
            sim.send(m)
            sim.run(0.01)
        sim.run(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(BAD_MESSAGES)))
def test_bad_message_counted_and_flight_undisturbed(hovering: Lockstep, index: int) -> None:
    v = hovering.vehicle
    before = v.stats["bad_input"]
    _fly_with(hovering, [BAD_MESSAGES[index]])
    assert v.stats["bad_input"] - before == 3, BAD_MESSAGES[index]
    assert v.mode is FlightMode.OFFBOARD and v.armed
    assert math.dist(v.est.pos_ned_m, (1.0, 0.0, -2.0)) < 0.05


def test_quietly_ignored_messages_do_not_disturb(hovering: Lockstep) -> None:
    v = hovering.vehicle
    _fly_with(hovering, IGNORED_QUIETLY)
    assert v.mode is FlightMode.OFFBOARD and v.armed
    assert math.dist(v.est.pos_ned_m, (1.0, 0.0, -2.0)) < 0.05


def test_garbage_bytes_are_counted(hovering: Lockstep) -> None:
    v = hovering.vehicle
    rng_bytes = os.urandom(2000)
    hovering.send_raw(b"\xfd\x09\x00\x00\x00\xff\xbe\x00\x00\x00" + b"\x00" * 20)  # bad CRC
    hovering.send_raw(rng_bytes)
    hovering.run(0.5)
    assert v.stats["bad_data"] >= 1
    assert math.dist(v.est.pos_ned_m, (1.0, 0.0, -2.0)) < 0.05
