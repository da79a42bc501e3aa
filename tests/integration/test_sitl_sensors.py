"""`flightcore sitl --sensors gps` over real UDP: the sensor streams and a takeoff flown on the
estimator's output."""

from __future__ import annotations

import math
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
