"""`flightcore sitl --sensors gps` over real UDP: the sensor streams, a takeoff flown on the
estimator's output, and a takeoff-hover-land that ends landed, disarmed and upright."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from tests.conftest import STARTUP_S
from tests.integration.test_sitl_pymavlink import Sitl

NAN = math.nan


@pytest.fixture
def sensed(tmp_path: Path) -> Iterator[Sitl]:
    s = Sitl(tmp_path, "--sensors", "gps")
    yield s
    s.close()


def test_sensor_streams_and_takeoff_on_the_estimate(sensed: Sitl) -> None:
    imu = sensed.recv("HIGHRES_IMU", 10.0, lambda m: m.fields_updated & 0x3F == 0x3F)
    assert imu is not None and imu.zacc == pytest.approx(-9.81, abs=0.6)
    gps = sensed.recv("GPS_RAW_INT", 10.0, lambda m: m.fix_type == mav.GPS_FIX_TYPE_3D_FIX)
    assert gps is not None and abs(gps.lat * 1e-7 - 47.397742) < 1e-5
    st = sensed.recv("ESTIMATOR_STATUS", 10.0)
    assert st is not None and st.flags & mav.ESTIMATOR_POS_HORIZ_ABS
    sensed.conn.mav.command_long_send(7, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                      mav.MAVLINK_MSG_ID_SCALED_PRESSURE, NAN, NAN, NAN, NAN,
                                      NAN, NAN)
    p = sensed.recv("SCALED_PRESSURE", 10.0)
    assert p is not None and 940.0 < p.press_abs < 970.0             # hPa at 488 m
    home = sensed.recv("HOME_POSITION", STARTUP_S)                        # the design is done
    assert home is not None
    assert sensed.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=10) == 0
    assert sensed.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7, timeout=10) == 0
    lp = sensed.recv("LOCAL_POSITION_NED", 40.0, lambda m: m.z < -2.3)
    assert lp is not None
    st = sensed.latest("ESTIMATOR_STATUS", 10.0)
    assert st is not None and 0.0 < st.pos_horiz_ratio < 1.0 and st.pos_horiz_accuracy < 0.5


def _wait(sitl: Sitl, name: str, timeout: float, cond, texts: list[str]):
    """The first ``name`` that satisfies ``cond`` within ``timeout`` [s], keeping every
    STATUSTEXT seen on the way."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = sitl.conn.recv_match(blocking=True, timeout=0.2)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        if m.get_type() == name and cond(m):
            return m
    return None


def test_takeoff_hover_land_ends_landed_disarmed_and_upright(sensed: Sitl) -> None:
    # On the GPS estimate (1-2 cm noise) the touchdown must not tip the vehicle over: PX4's
    # position controller levels the thrust on ground contact and resets its integrators.
    texts: list[str] = []
    assert sensed.recv("HOME_POSITION", STARTUP_S) is not None        # the design is done
    assert sensed.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=10) == 0
    assert sensed.command(mav.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7, timeout=10) == 0
    assert _wait(sensed, "LOCAL_POSITION_NED", 40.0, lambda m: m.z < -2.3, texts) is not None
    _wait(sensed, "hover 5 s, reading everything", 5.0, lambda m: False, texts)
    assert sensed.command(mav.MAV_CMD_NAV_LAND, *[NAN] * 7, timeout=10) == 0
    landed = _wait(sensed, "EXTENDED_SYS_STATE", 40.0,
                   lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND, texts)
    assert landed is not None, texts[-5:]
    hb = _wait(sensed, "HEARTBEAT", 15.0,
               lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, texts)
    assert hb is not None, texts[-5:]
    att = _wait(sensed, "ATTITUDE", 5.0, lambda m: True, texts)
    assert att is not None and abs(att.roll) < math.radians(3) and abs(att.pitch) < math.radians(3)
    assert "Disarmed by landing" in texts, texts[-5:]
    assert not any("Crash" in t for t in texts), texts
