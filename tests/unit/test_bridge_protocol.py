"""Commands, parameters, missions, TIMESYNC/PING/FTP against PX4's documented behaviour."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode, LandedState, decode_custom_mode, mode_from_set_mode_params

NAN = math.nan
ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3


@pytest.fixture
def sim() -> Lockstep:
    return Lockstep()


def test_custom_mode_encoding() -> None:
    assert FlightMode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    for m in FlightMode:
        assert decode_custom_mode(m.custom_mode) is m
    assert FlightMode.HOLD.base_mode(True) == 1 | 4 | 8 | 16 | 128
    assert FlightMode.RTL.px4_name == "AUTO.RTL"
    assert mode_from_set_mode_params(129, 4, 6) is FlightMode.LAND
    assert mode_from_set_mode_params(0, 4, 6) is None         # custom flag missing
    assert mode_from_set_mode_params(NAN, 4, 6) is None
    assert mode_from_set_mode_params(1, 300, 0) is None


def test_arm_repeat_and_disarm_when_disarmed_are_accepted(sim: Lockstep) -> None:
    assert sim.command(400, 1, NAN, NAN, NAN, NAN, NAN, NAN) == ACCEPTED
    assert sim.command(400, 1, NAN, NAN, NAN, NAN, NAN, NAN) == ACCEPTED
    assert sim.command(400, 0) == ACCEPTED
    assert sim.command(400, 0) == ACCEPTED
    assert sim.command(400, NAN) == DENIED
    assert not sim.vehicle.armed


def test_ack_addressed_from_vehicle_to_sender(sim: Lockstep) -> None:
    sim.command(400, 1)
    ack = sim.messages("COMMAND_ACK")[-1]
    assert (ack.target_system, ack.target_component) == (255, 190)
    link, _ = sim.received[-1]
    assert link == 1


def test_commands_to_other_targets_fail_as_px4(sim: Lockstep) -> None:
    """MavlinkReceiver::evaluate_target_ok: another system, another component or a
    broadcast (0) is ACK'd FAILED and not executed; only the capability request may be
    broadcast."""
    FAILED = mav.MAV_RESULT_FAILED
    sim.send(mav.MAVLink_command_long_message(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    sim.send(mav.MAVLink_command_long_message(1, 50, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    sim.send(mav.MAVLink_command_long_message(0, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert sim.acks(400) == [FAILED, FAILED, FAILED] and not sim.vehicle.armed
    sim.send(mav.MAVLink_command_long_message(0, 0, 520, 0, 1, 0, 0, 0, 0, 0, 0))
    assert sim.acks(520) == [ACCEPTED]
    sim.send(mav.MAVLink_command_long_message(1, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    assert sim.acks(400)[-1] == ACCEPTED


def test_unsupported_command(sim: Lockstep) -> None:
    assert sim.command(31010, NAN) == UNSUPPORTED
    assert sim.command(246, 1) == UNSUPPORTED               # reboot is not offered


def test_request_message_sends_message_then_ack(sim: Lockstep) -> None:
    assert sim.command(512, 148, NAN, NAN, NAN, NAN, NAN, NAN) == ACCEPTED
    names = [m.get_type() for _, m in sim.received]
    assert names.index("AUTOPILOT_VERSION") < names.index("COMMAND_ACK")
    av = sim.messages("AUTOPILOT_VERSION")[0]
    assert av.capabilities & 4 and av.capabilities & 8 and av.capabilities & 8192
    assert av.flight_sw_version >> 24 == 1
    assert sim.command(512, 242) == ACCEPTED
    home = sim.messages("HOME_POSITION")[0]
    assert abs(home.latitude * 1e-7 - 47.397742) < 1e-6 and home.altitude == 488000
    assert sim.command(512, 9999) == DENIED
    assert sim.command(512, NAN) == DENIED


def test_set_message_interval(sim: Lockstep) -> None:
    assert sim.command(511, 30, 20000) == ACCEPTED
    act = [a for a in sim.vehicle.outbox]
    assert not act                                           # collected by the harness
    assert sim.streams[1].period[30] == pytest.approx(0.02)
    assert sim.command(511, 30, -5) == ACCEPTED             # < 0: off (PX4)
    assert 30 not in sim.streams[1].period
    assert sim.command(511, 9999, 1000) == mav.MAV_RESULT_FAILED    # no such stream
    assert sim.command(511, NAN, 1000) == DENIED


@pytest.mark.slow
def test_command_int_takeoff_and_reposition(sim: Lockstep) -> None:
    v = sim.vehicle
    sim.command(400, 1)
    sim.send(mav.MAVLink_command_int_message(1, 1, 6, 22, 0, 0, NAN, NAN, NAN, NAN,
                                             0x7FFFFFFF, 0x7FFFFFFF, 3.0))
    assert sim.acks(22) == [ACCEPTED]
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    assert abs(v.est.pos_ned_m[2] + 3.0) < 0.1
    lat = 47.397742 + 4.0 / 111319.49
    sim.send(mav.MAVLink_command_int_message(1, 1, 6, 192, 0, 0, -1, 1, 0, NAN,
                                             round(lat * 1e7), round(8.545594 * 1e7), 4.0))
    assert sim.acks(192) == [ACCEPTED]
    sim.run(8.0)
    p = v.est.pos_ned_m
    assert math.dist(p, (4.0, 0.0, -4.0)) < 0.15


def test_takeoff_nan_uses_mis_takeoff_alt_and_finite_p7_is_amsl(sim: Lockstep) -> None:
    v = sim.vehicle
    v.params.set(v.params.index["MIS_TAKEOFF_ALT"], 1.5)
    sim.command(400, 1)
    assert sim.command(22, *[NAN] * 7) == ACCEPTED
    assert v.mode is FlightMode.TAKEOFF
    assert sim.command(22, *[NAN] * 7) == ACCEPTED           # repeat harmless
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 10.0)
    assert abs(v.est.pos_ned_m[2] + 1.5) < 0.1
    assert sim.command(22, NAN, NAN, NAN, NAN, NAN, NAN, 491.0) == ACCEPTED
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 10.0)
    assert abs(v.est.pos_ned_m[2] + 3.0) < 0.1


def test_modes_selectable_while_disarmed_but_not_armable(sim: Lockstep) -> None:
    """PX4 UserModeIntention::change: always allowed disarmed; arming then checks the mode
    (LAND/RTL prevent arming, MISSION needs a mission)."""
    assert sim.command(20) == ACCEPTED
    assert sim.vehicle.mode is FlightMode.RTL
    assert sim.command(400, 1) == TEMP_REJECTED
    assert sim.command(21) == ACCEPTED
    assert sim.vehicle.mode is FlightMode.LAND
    assert sim.command(176, 1, 4, 4) == ACCEPTED            # no mission: selectable ...
    assert sim.command(400, 1) == TEMP_REJECTED             # ... but not armable
    assert sim.command(176, 1, 4, 3) == ACCEPTED
    assert sim.command(400, 1) == ACCEPTED                  # armed in HOLD
    assert sim.command(176, 1, 4, 4) == TEMP_REJECTED       # armed: MISSION cannot run
    assert sim.vehicle.mode is FlightMode.HOLD


def test_legacy_set_mode_message(sim: Lockstep) -> None:
    sim.position_target(pos=(0.0, 0.0, -1.0))
    sim.send(mav.MAVLink_set_mode_message(1, 1, 6 << 16))
    assert sim.vehicle.mode is FlightMode.OFFBOARD
    assert sim.acks(176) == [ACCEPTED]


# ---------------------------------------------------------------- parameters
def _values(sim: Lockstep, name: str) -> list[float]:
    return [m.param_value for m in sim.messages("PARAM_VALUE") if m.param_id == name]


def test_param_list_consistent(sim: Lockstep) -> None:
    sim.send(mav.MAVLink_param_request_list_message(1, 1))
    vals = sim.messages("PARAM_VALUE")
    n = len(sim.vehicle.params)
    assert len(vals) == n
    assert {m.param_index for m in vals} == set(range(n))
    assert all(m.param_count == n for m in vals)
    names = {m.param_id for m in vals}
    assert {"MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T", "FC_LQR_R_XY"} <= names


def test_param_read_by_name_and_index(sim: Lockstep) -> None:
    sim.send(mav.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
    assert _values(sim, "MIS_TAKEOFF_ALT") == [2.5]
    sim.send(mav.MAVLink_param_request_read_message(1, 1, b"", 0))
    assert sim.messages("PARAM_VALUE")[-1].param_index == 0
    sim.send(mav.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1))
    sim.send(mav.MAVLink_param_request_read_message(1, 1, b"", 9999))
    assert len(sim.messages("PARAM_VALUE")) == 2


def test_param_set_exact_value_echo(sim: Lockstep) -> None:
    sim.send(mav.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 3.3, 9))
    assert _values(sim, "MIS_TAKEOFF_ALT") == [struct.unpack("<f", struct.pack("<f", 3.3))[0]]
    assert abs(sim.vehicle.param("MIS_TAKEOFF_ALT") - 3.3) < 1e-6


def test_param_int32_bytewise(sim: Lockstep) -> None:
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    sim.send(mav.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", wire, 6))
    assert sim.vehicle.param("COM_OBL_RC_ACT") == 4
    m = sim.messages("PARAM_VALUE")[-1]
    assert m.param_type == 6
    assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 4


def test_param_refused_echoes_old_value(sim: Lockstep) -> None:
    for bad in (NAN, math.inf, -5.0, 1e9):
        sim.send(mav.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", bad, 9))
    assert _values(sim, "MIS_TAKEOFF_ALT") == [2.5] * 4
    assert sim.vehicle.stats["param_refused"] == 4


def test_lqr_weight_change_redesigns_gain(sim: Lockstep) -> None:
    v = sim.vehicle
    assert v.cascade is not None
    k_before = v.cascade.gains.k_x
    old = v.param("FC_LQR_QX_P")
    sim.send(mav.MAVLink_param_set_message(1, 1, b"FC_LQR_QX_P", old * 4, 9))
    assert _values(sim, "FC_LQR_QX_P") == [old * 4]
    assert v.cascade.gains.k_x != k_before
    assert v.config.lqr_q_x[1] == old * 4


def test_unstable_or_invalid_controller_value_refused(sim: Lockstep) -> None:
    v = sim.vehicle
    gains = v.cascade.gains
    sim.send(mav.MAVLink_param_set_message(1, 1, b"FC_KD_ROLL", 1000.0, 9))  # kd*T/I >= 2
    sim.send(mav.MAVLink_param_set_message(1, 1, b"FC_LQR_R_XY", 0.0, 9))    # R must be > 0
    assert _values(sim, "FC_KD_ROLL") == [v.param("FC_KD_ROLL")]
    assert _values(sim, "FC_LQR_R_XY") == [v.param("FC_LQR_R_XY")]
    assert v.cascade.gains is gains


def test_redesign_in_flight_keeps_hovering(sim: Lockstep) -> None:
    v = sim.vehicle
    sim.command(400, 1)
    sim.command(22, *[NAN] * 7)
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 15.0)
    for name, scale in ((b"FC_LQR_QZ_P", 2.0), (b"FC_LQR_R_XY", 0.5)):
        cur = v.param(name.decode())
        sim.send(mav.MAVLink_param_set_message(1, 1, name, cur * scale, 9))
        sim.run(2.0)
        assert abs(v.est.pos_ned_m[2] + 2.5) < 0.05


# ---------------------------------------------------------------- timesync, ping, ftp
def test_timesync_ping_ftp(sim: Lockstep) -> None:
    sim.run(0.5)
    sim.send(mav.MAVLink_timesync_message(0, 123456))
    ts = sim.messages("TIMESYNC")[0]
    assert ts.ts1 == 123456 and ts.tc1 == int(sim.vehicle.t * 1e9)
    sim.send(mav.MAVLink_timesync_message(5, 1))          # a reply, not a request
    assert len(sim.messages("TIMESYNC")) == 1
    sim.send(mav.MAVLink_ping_message(42, 7, 0, 0))
    p = sim.messages("PING")[0]
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (42, 7, 255, 190)
    req = bytearray(251)
    req[0:2] = (5).to_bytes(2, "little")
    req[3] = 4                                            # OpenFileRO
    sim.send(mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req)))
    nak = bytes(sim.messages("FILE_TRANSFER_PROTOCOL")[0].payload)
    assert nak[3] == 129 and nak[5] == 4 and nak[0:2] == req[0:2]


# ---------------------------------------------------------------- missions
def _item(seq: int, n: float, e: float, alt: float, command: int = 16,
          frame: int = 6) -> mav.MAVLink_mission_item_int_message:
    lat = 47.397742 + n / 111319.49
    lon = 8.545594 + e / (111319.49 * math.cos(math.radians(47.397742)))
    return mav.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, 0.0, 0.5, 0.0,
                                                NAN, round(lat * 1e7), round(lon * 1e7), alt, 0)


def _upload(sim: Lockstep, items: list[mav.MAVLink_mission_item_int_message]) -> int:
    sim.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    for it in items:
        req = sim.messages("MISSION_REQUEST_INT")[-1]
        assert req.seq == it.seq
        sim.send(it)
    return sim.messages("MISSION_ACK")[-1].type


def test_mission_upload_download_clear(sim: Lockstep) -> None:
    items = [_item(0, 5, 0, 3), _item(1, 5, 5, 3)]
    assert _upload(sim, items) == 0
    assert len(sim.vehicle.mission.items) == 2
    sim.send(mav.MAVLink_mission_request_list_message(1, 1, 0))
    assert sim.messages("MISSION_COUNT")[-1].count == 2
    sim.send(mav.MAVLink_mission_request_int_message(1, 1, 1, 0))
    back = sim.messages("MISSION_ITEM_INT")[-1]
    assert (back.seq, back.x, back.y, back.z) == (1, items[1].x, items[1].y, 3.0)
    sim.send(mav.MAVLink_mission_request_message(1, 1, 0, 0))      # deprecated float form
    f = sim.messages("MISSION_ITEM")[-1]
    assert abs(f.x - items[0].x * 1e-7) < 1e-6
    sim.send(mav.MAVLink_mission_request_int_message(1, 1, 7, 0))
    assert sim.messages("MISSION_ACK")[-1].type == 13                 # INVALID_SEQUENCE
    sim.send(mav.MAVLink_mission_set_current_message(1, 1, 1))
    assert sim.messages("MISSION_CURRENT")[-1].seq == 1
    sim.send(mav.MAVLink_mission_clear_all_message(1, 1, 0))
    assert sim.messages("MISSION_ACK")[-1].type == 0
    assert sim.vehicle.mission.items == ()


def test_mission_upload_rejects_bad_items(sim: Lockstep) -> None:
    bad = _item(0, 1, 1, NAN)
    assert _upload(sim, [bad]) == 5                                   # INVALID
    sim.send(mav.MAVLink_mission_count_message(1, 1, 1, 0))
    sim.send(_item(0, 1, 1, 3, frame=11))
    assert sim.messages("MISSION_ACK")[-1].type == 2                  # UNSUPPORTED_FRAME
    sim.send(mav.MAVLink_mission_count_message(1, 1, 1, 0))
    sim.send(_item(0, 1, 1, 3, command=31000))
    assert sim.messages("MISSION_ACK")[-1].type == 3                  # UNSUPPORTED
    assert sim.vehicle.mission.items == ()


def test_mission_upload_re_requests_missing_item(sim: Lockstep) -> None:
    """MavlinkMissionManager::send: re-request every 250 ms until 5 s without an answer, then
    "Operation timeout" (no ACK)."""
    sim.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    sim.run(0.3)
    reqs = sim.messages("MISSION_REQUEST_INT")
    assert len(reqs) >= 2 and all(r.seq == 0 for r in reqs)
    sim.run(4.0)
    assert sim.vehicle.mission.upload is not None                    # still asking at 4.3 s
    assert len(sim.messages("MISSION_REQUEST_INT")) >= 15
    sim.run(1.5)
    assert sim.vehicle.mission.upload is None
    assert any("Operation timeout" in m.text for m in sim.messages("STATUSTEXT"))
    assert not sim.messages("MISSION_ACK")


@pytest.mark.slow
def test_mission_flight_reaches_items_and_finishes(sim: Lockstep) -> None:
    v = sim.vehicle
    assert _upload(sim, [_item(0, 5, 0, 3), _item(1, 5, 5, 3), _item(2, 0, 5, 4)]) == 0
    sim.command(400, 1)
    assert sim.command(176, 1, 4, 4) == ACCEPTED
    assert sim.run_until(lambda v: v.mission.done, 40.0)
    reached = [m.seq for m in sim.messages("MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2]
    assert math.dist(v.est.pos_ned_m, (0.0, 5.0, -4.0)) < 0.5
    assert sim.messages("MISSION_CURRENT")[-1].mission_state == 5     # COMPLETE
    assert v.landed is LandedState.IN_AIR


@pytest.mark.slow
def test_mission_with_land_item_disarms(sim: Lockstep) -> None:
    items = [_item(0, 0, 0, 2, command=22), _item(1, 3, 0, 2), _item(2, 3, 0, 0, command=21)]
    assert _upload(sim, items) == 0
    sim.command(400, 1)
    sim.command(300, 0, 0)                                            # MISSION_START
    assert sim.run_until(lambda v: not v.armed, 40.0)
    assert [m.seq for m in sim.messages("MISSION_ITEM_REACHED")] == [0, 1, 2]
    p = sim.vehicle.est.pos_ned_m
    assert math.hypot(p[0] - 3.0, p[1]) < 0.3 and abs(p[2]) < 0.05


def test_takeoff_commanded_disarmed_starts_on_arming(sim: Lockstep) -> None:
    v = sim.vehicle
    assert sim.command(22, *[NAN] * 7) == ACCEPTED
    sim.run(5.0)
    assert v.mode is FlightMode.TAKEOFF and not v.armed
    sim.command(400, 1)
    sim.run(0.5)
    assert -v.est.pos_ned_m[2] < 1.0                      # climbing, not jumping to 2.5 m
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 10.0)
    assert abs(v.est.pos_ned_m[2] + 2.5) < 0.1


def test_mission_upload_with_float_items_mavproxy_style(sim: Lockstep) -> None:
    sim.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    for seq, (lat, lon) in enumerate(((47.3978, 8.5456), (47.3979, 8.5457))):
        sim.send(mav.MAVLink_mission_item_message(1, 1, seq, 3, 16, 0, 1, 0, 0, 0, NAN, lat,
                                                  lon, 5.0, 0))
    assert sim.messages("MISSION_ACK")[-1].type == 0
    items = sim.vehicle.mission.items
    # MISSION_ITEM carries float32 degrees (~0.5 m resolution here)
    assert abs(items[1].lat_deg - 47.3979) < 1e-5 and abs(items[1].lon_deg - 8.5457) < 1e-5


def test_mission_duplicate_item_is_ignored(sim: Lockstep) -> None:
    """handle_mission_item_both: an item out of sequence is ignored (the retry timer asks
    again); the last item repeated after the ACK is ACK'd again."""
    sim.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    sim.send(_item(0, 1, 0, 3))
    sim.send(_item(0, 1, 0, 3))                       # a retransmission
    assert [r.seq for r in sim.messages("MISSION_REQUEST_INT")] == [0, 1]
    sim.send(_item(1, 2, 0, 3))
    assert sim.messages("MISSION_ACK")[-1].type == 0
    sim.send(_item(1, 2, 0, 3))                       # our ACK was lost
    assert [m.type for m in sim.messages("MISSION_ACK")] == [0, 0]


def test_second_count_mid_upload(sim: Lockstep) -> None:
    """handle_mission_count in GETLIST: before the first item, a repeated count re-requests
    item 0; after it, "Busy" and MAV_MISSION_ERROR, the upload going on."""
    sim.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    sim.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
    assert [r.seq for r in sim.messages("MISSION_REQUEST_INT")] == [0, 0]
    sim.send(_item(0, 1, 0, 3))
    sim.send(mav.MAVLink_mission_count_message(1, 1, 5, 0))
    assert sim.messages("MISSION_ACK")[-1].type == mav.MAV_MISSION_ERROR
    sim.send(_item(1, 2, 0, 3))
    assert sim.messages("MISSION_ACK")[-1].type == 0 and len(sim.vehicle.mission.items) == 2


def _mission_item(seq: int, command: int, *params: float) -> mav.MAVLink_mission_item_int_message:
    ps = list(params) + [0.0] * (4 - len(params))
    return mav.MAVLink_mission_item_int_message(1, 1, seq, mav.MAV_FRAME_MISSION, command, 0, 1,
                                                *ps, 0, 0, 0.0, 0)


@pytest.mark.slow
def test_mission_with_delay_jump_camera_and_gimbal_items_uploads_and_flies(sim: Lockstep
                                                                          ) -> None:
    """parse_mavlink_mission_item accepts NAV_DELAY, DO_JUMP, camera and gimbal items (and
    many more); the mission flies them: the DO_JUMP repeats items 1-2 once more."""
    items = [_item(0, 0, 0, 3, command=22), _item(1, 4, 0, 3),
             _mission_item(2, mav.MAV_CMD_NAV_DELAY, 1.0),
             _mission_item(3, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1),
             _mission_item(4, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, -45, 0),
             _mission_item(5, mav.MAV_CMD_DO_JUMP, 1, 1),
             _item(6, 0, 4, 3)]
    assert _upload(sim, items) == 0
    sim.command(400, 1)
    assert sim.command(176, 1, 4, 4) == ACCEPTED
    assert sim.run_until(lambda v: v.mission.done, 60.0)
    reached = [m.seq for m in sim.messages("MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2, 1, 2, 6]
    assert math.dist(sim.vehicle.est.pos_ned_m, (0.0, 4.0, -3.0)) < 0.5


def test_local_frame_and_fence_items_in_a_mission_are_refused(sim: Lockstep) -> None:
    """parse_mavlink_mission_item: MAV_FRAME_LOCAL_NED is UNSUPPORTED_FRAME; a fence vertex in
    a mission is an ERROR (hardening against wrong clients)."""
    assert _upload(sim, [_item(0, 1, 1, 3, frame=mav.MAV_FRAME_LOCAL_NED)]) == \
        mav.MAV_MISSION_UNSUPPORTED_FRAME
    assert _upload(sim, [_item(0, 1, 1, 3, command=5001)]) == mav.MAV_MISSION_ERROR


def test_fence_and_rally_plans_are_stored_and_served(sim: Lockstep) -> None:
    """Fence and rally plans upload, download and clear (MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    / _RALLY), separately from the mission."""
    fence = mav.MAV_MISSION_TYPE_FENCE
    sim.send(mav.MAVLink_mission_count_message(1, 1, 1, fence))
    it = _item(0, 10, 0, 0, command=mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)
    it.param1 = 20.0                                  # radius [m]
    it.mission_type = fence
    sim.send(it)
    assert sim.messages("MISSION_ACK")[-1].type == 0
    assert sim.vehicle.mission.items == ()
    sim.send(mav.MAVLink_mission_request_list_message(1, 1, fence))
    assert sim.messages("MISSION_COUNT")[-1].count == 1
    sim.send(mav.MAVLink_mission_clear_all_message(1, 1, mav.MAV_MISSION_TYPE_ALL))
    sim.send(mav.MAVLink_mission_request_list_message(1, 1, fence))
    assert sim.messages("MISSION_COUNT")[-1].count == 0
