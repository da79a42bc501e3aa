"""MAVLink -> JSON encoding and the derived vehicle status (no sockets)."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.modes import px4_custom_mode
from bridge.mqtt_codec import (
    LinkState,
    VehicleStatus,
    encode,
    is_autopilot_heartbeat,
    message_fields,
    offline_payload,
)


def roundtrip(msg: Any, sysid: int = 3, compid: int = 1) -> Any:
    """Pack and parse like a received message."""
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return m.parse_char(msg.pack(m))


def test_fields_meta_and_order() -> None:
    msg = roundtrip(mav.MAVLink_attitude_message(1234, 0.1, -0.2, 3.0, 0.0, 0.5, -1.25))
    d = message_fields(msg, 1700000000.123456789)
    assert list(d)[:3] == ["t", "sysid", "compid"]
    assert (d["t"], d["sysid"], d["compid"]) == (1700000000.123457, 3, 1)
    assert list(d)[3:] == list(msg.get_fieldnames())
    assert d["roll"] == 0.1 and d["pitch"] == -0.2 and d["yawspeed"] == -1.25


def test_nan_and_inf_become_null_and_json_is_strict() -> None:
    msg = roundtrip(mav.MAVLink_local_position_ned_message(5, math.nan, 2.0, -math.inf,
                                                           math.nan, 0.0, math.inf))
    d = message_fields(msg, 1.0)
    assert (d["x"], d["y"], d["z"], d["vx"], d["vz"]) == (None, 2.0, None, None, None)
    text = encode(d).decode()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["x"] is None
    with pytest.raises(ValueError):
        encode({"x": math.nan})


def test_arrays_and_strings() -> None:
    q = roundtrip(mav.MAVLink_attitude_quaternion_message(1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                          [0.1, math.nan, 0.0, 2.5]))
    assert message_fields(q, 0.0)["repr_offset_q"] == [0.1, None, 0.0, 2.5]
    hil = roundtrip(mav.MAVLink_hil_actuator_controls_message(9, [0.3] * 16, 1, 2))
    assert message_fields(hil, 0.0)["controls"] == [0.3] * 16     # wire order != XML order
    st = roundtrip(mav.MAVLink_statustext_message(4, b"Failsafe: offboard lost", 0, 0))
    d = message_fields(st, 0.0)
    assert d["text"] == "Failsafe: offboard lost" and isinstance(d["text"], str)
    pv = roundtrip(mav.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 12.0, 9, 100, 3))
    assert message_fields(pv, 0.0)["param_id"] == "MPC_XY_VEL_MAX"


def test_double_fields_keep_full_precision() -> None:
    gp = roundtrip(mav.MAVLink_gps_input_message(1, 0, 0, 0, 0, 3, 473977420, 85455940, 488.25,
                                                 1, 1, 0, 0, 0, 1, 1, 1, 10))
    assert message_fields(gp, 0.0)["lat"] == 473977420


def test_metadata_name_clash_gets_underscore() -> None:
    mc = roundtrip(mav.MAVLink_manual_control_message(1, 10, 20, 500, 0, 0, t=-7))
    d = message_fields(mc, 42.0)
    assert d["t"] == 42.0 and d["t_"] == -7 and d["z"] == 500


def test_status_from_heartbeat() -> None:
    hb = roundtrip(mav.MAVLink_heartbeat_message(2, 12, 1 | 128 | 4, px4_custom_mode("OFFBOARD"),
                                                 4, 3), sysid=7)
    assert is_autopilot_heartbeat(hb)
    s = VehicleStatus.from_heartbeat(hb, 100.0)
    assert (s.sysid, s.armed, s.mode, s.autopilot, s.vehicle_type, s.system_status) == \
        (7, True, "OFFBOARD", "PX4", "QUADROTOR", "ACTIVE")
    p = s.payload(101.0)
    assert p["online"] is True and p["state"] == "online" and p["last_heartbeat"] == 100.0
    lost = s.with_state(LinkState.LOST).payload(110.0)
    assert lost["online"] is False and lost["state"] == "lost" and lost["armed"] is True
    json.loads(encode(p))


def test_gcs_heartbeat_is_not_a_vehicle() -> None:
    gcs = roundtrip(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), sysid=255)
    assert not is_autopilot_heartbeat(gcs)
    cam = roundtrip(mav.MAVLink_heartbeat_message(30, 8, 0, 0, 0, 3), compid=100)
    assert not is_autopilot_heartbeat(cam)


def test_offline_payload() -> None:
    assert offline_payload(1, "x") == {"sysid": 1, "online": False, "state": "offline",
                                       "reason": "x"}
    assert offline_payload(2, "y", 5.0)["t"] == 5.0
