"""Flight-mode naming from HEARTBEAT (bridge.modenames, shared by MQTT, log tools, commander):
PX4 commander names, ArduPilot tables as pymavlink."""

from __future__ import annotations

import pytest

from bridge.modenames import (
    ARDUPILOT_MODES,
    PX4_AUTO_SUB,
    PX4_MAIN,
    is_vehicle,
    mode_name,
    px4_custom_mode,
    px4_mode_name,
)


@pytest.mark.parametrize(("main", "sub", "name"), [
    (1, 0, "MANUAL"), (2, 0, "ALTCTL"), (3, 0, "POSCTL"), (4, 1, "AUTO.READY"),
    (4, 2, "AUTO.TAKEOFF"), (4, 3, "AUTO.LOITER"), (4, 4, "AUTO.MISSION"), (4, 5, "AUTO.RTL"),
    (4, 6, "AUTO.LAND"), (5, 0, "ACRO"), (6, 0, "OFFBOARD"), (7, 0, "STABILIZED"),
    (3, 1, "POSCTL.ORBIT"), (9, 0, "SIMPLE"),
])
def test_px4_modes(main: int, sub: int, name: str) -> None:
    custom = main << 16 | sub << 24
    assert px4_mode_name(custom) == name
    assert px4_custom_mode(name) == custom
    assert mode_name(12, 2, 1, custom) == name


def test_px4_unknown_mode_is_readable() -> None:
    assert px4_mode_name(42 << 16) == "PX4(42.0)"
    assert px4_mode_name(0) == "PX4(0.0)"
    assert mode_name(0, 2, 1, 77) == "Mode(77)"          # generic autopilot
    with pytest.raises(ValueError, match="unknown PX4 mode"):
        px4_custom_mode("WARP")


def test_ardupilot_names_equal_pymavlink() -> None:
    from pymavlink import mavutil

    assert set(ARDUPILOT_MODES) == set(mavutil.AP_MAV_TYPE_MODE_MAP_DEFAULT)
    for mav_type, table in ARDUPILOT_MODES.items():
        ref = mavutil.mode_mapping_bynumber(mav_type)
        assert ref is not None and dict(table) == ref, mav_type
    assert mode_name(3, 2, 1, 5) == "LOITER"        # copter
    assert mode_name(3, 1, 1, 19) == "QLOITER"      # plane
    assert mode_name(3, 2, 0, 5) == "Mode(0x00000000)"   # custom mode flag not set
    assert mode_name(3, 2, 1, 99) == "Mode(99)"


def test_tables_cover_px4_main_and_sub_modes() -> None:
    assert set(PX4_MAIN) >= set(range(1, 8)) and set(PX4_AUTO_SUB) >= set(range(1, 7))


def test_gcs_and_gimbal_are_not_vehicles() -> None:
    assert is_vehicle(12, 2, 1)
    assert not is_vehicle(8, 6, 190)      # GCS
    assert not is_vehicle(3, 26, 154)     # gimbal
