"""The SITL vehicle on sensor models: takeoff and hover on the estimator's output, HIGHRES_IMU /
SCALED_IMU / SCALED_PRESSURE / GPS_RAW_INT from the models, ESTIMATOR_STATUS with its test
ratios, and a GPS loss reported as PX4 reports it (no fix in GPS_RAW_INT, GPS and XY position
control unhealthy in SYS_STATUS, no horizontal position in ESTIMATOR_STATUS flags)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.lockstep import Lockstep
from bridge.modes import FlightMode
from bridge.sensed import SensedSimulator
from bridge.streams import BUILDERS
from bridge.topics import VehicleSetup
from flightcore.config import load_controller
from flightcore.params import load_vehicle
from sitl.sensors import load_suite

NAN = math.nan
ARM, TAKEOFF = mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_NAV_TAKEOFF
XY = mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
GPS = mav.MAV_SYS_STATUS_SENSOR_GPS
POS_ABS = mav.ESTIMATOR_POS_HORIZ_ABS


def msg(sim: Lockstep, msgid: int):
    return BUILDERS[msgid](sim.vehicle.snapshot)


@pytest.fixture(scope="module")
def gps_loss() -> tuple[Lockstep, dict[str, object]]:
    """Take off on the gps suite, hover, lose the fix from 20 s of simulated flight."""
    suite = load_suite("gps")
    suite = replace(suite, gps=replace(suite.gps, outages_s=((20.0, 60.0),)))
    setup = VehicleSetup(load_controller("default"), load_vehicle(), sensors=suite)
    sim = Lockstep(setup)
    assert isinstance(sim.vehicle.sim, SensedSimulator)
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    assert sim.run_until(lambda v: v.mode is FlightMode.HOLD, 20.0)
    sim.run(5.0)
    seen: dict[str, object] = {
        "true_pos": sim.vehicle.sim.plant.x[0:5:2], "est": sim.vehicle.est,
        "imu": msg(sim, mav.MAVLINK_MSG_ID_HIGHRES_IMU),
        "scaled": msg(sim, mav.MAVLINK_MSG_ID_SCALED_IMU),
        "pressure": msg(sim, mav.MAVLINK_MSG_ID_SCALED_PRESSURE),
        "gps": msg(sim, mav.MAVLINK_MSG_ID_GPS_RAW_INT),
        "status": msg(sim, mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS),
        "sys": msg(sim, mav.MAVLINK_MSG_ID_SYS_STATUS),
        "odom": msg(sim, mav.MAVLINK_MSG_ID_ODOMETRY),
    }
    sim.run_until(lambda v: not v.sim.telemetry().estimator.pos_valid, 40.0)
    seen["lost_t"] = sim.vehicle.sim.t_s
    seen["lost_gps"] = msg(sim, mav.MAVLINK_MSG_ID_GPS_RAW_INT)
    seen["lost_status"] = msg(sim, mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS)
    seen["lost_sys"] = msg(sim, mav.MAVLINK_MSG_ID_SYS_STATUS)
    return sim, seen


@pytest.mark.slow
def test_flies_on_the_estimate(gps_loss) -> None:
    _, seen = gps_loss
    est, true = seen["est"], seen["true_pos"]
    assert abs(-true[2] - 2.5) < 0.3
    assert math.dist(est.pos_ned_m, true) < 0.15


@pytest.mark.slow      # the module's gps-loss flight costs ~6 s
def test_imu_messages_come_from_the_models(gps_loss) -> None:
    _, seen = gps_loss
    imu = seen["imu"]
    assert imu.zacc == pytest.approx(-9.81, abs=0.5) and abs(imu.xgyro) < 0.1
    assert imu.fields_updated & 0x3F == 0x3F and imu.fields_updated & 0x1C0
    assert 0.1 < math.hypot(imu.xmag, imu.ymag, imu.zmag) < 1.0        # gauss
    assert imu.abs_pressure == pytest.approx(1013.25 * (1 - 0.0065 * 490.5 / 288.15) ** 5.2559,
                                             abs=0.3)
    assert seen["scaled"].zacc == pytest.approx(-1000, abs=60)           # mG
    assert seen["pressure"].press_abs == pytest.approx(imu.abs_pressure, abs=0.1)


@pytest.mark.slow      # the module's gps-loss flight costs ~6 s
def test_gps_raw_and_estimator_status_with_a_fix(gps_loss) -> None:
    _, seen = gps_loss
    gps, st, sys = seen["gps"], seen["status"], seen["sys"]
    assert gps.fix_type == mav.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible == 10
    assert gps.lat == pytest.approx(473977420, abs=50)                  # 1e-7 deg ~ 1 cm
    assert st.flags & POS_ABS and st.flags & mav.ESTIMATOR_POS_VERT_ABS
    assert 0.0 < st.pos_horiz_ratio < 1.0 and 0.0 < st.pos_vert_ratio < 1.0
    assert 0.0 < st.vel_ratio < 1.0 and 0.0 < st.mag_ratio < 1.0
    assert 0.0 < st.pos_horiz_accuracy < 0.5
    assert sys.onboard_control_sensors_health & XY and sys.onboard_control_sensors_health & GPS
    cov = seen["odom"].pose_covariance                                  # PX4: URT, x at 0
    assert 0.0 < cov[0] < 0.1 and 0.0 < cov[11] < 0.1 and 0.0 < cov[20] < 0.01


@pytest.mark.slow      # the module's gps-loss flight costs ~6 s
def test_gps_loss_reported_as_position_invalid(gps_loss) -> None:
    # EKF2_NOAID_TOUT (5 s) after the last fix (20 s) the local position goes invalid.
    _, seen = gps_loss
    assert seen["lost_t"] == pytest.approx(25.0, abs=0.6)
    assert seen["lost_gps"].fix_type == mav.GPS_FIX_TYPE_NO_FIX
    assert not seen["lost_status"].flags & POS_ABS
    health = seen["lost_sys"].onboard_control_sensors_health
    assert not health & XY and not health & GPS
    assert seen["lost_sys"].onboard_control_sensors_present & GPS


@pytest.mark.slow      # the module's gps-loss flight costs ~6 s
def test_gps_loss_failsafe_descends(gps_loss) -> None:
    # Failsafe::checkModeFallback + modeCanRun: HOLD (AUTO_LOITER) needs the local and global
    # position, so does RTL and LAND; the fallback is Descend (attitude only), flown as LAND.
    sim, _ = gps_loss
    sim.run_until(lambda v: v.mode is FlightMode.LAND, 3.0)
    assert sim.vehicle.mode is FlightMode.LAND
    texts = [m.text for m in sim.messages("STATUSTEXT")]
    assert any("Failsafe" in t for t in texts), texts[-5:]


def test_ideal_vehicle_streams_the_sensor_messages_too() -> None:
    sim = Lockstep()
    sim.run(0.5)
    imu = msg(sim, mav.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert imu.zacc == pytest.approx(-9.80665) and math.isnan(imu.xmag)
    st = msg(sim, mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS)
    assert st.flags & POS_ABS
    assert msg(sim, mav.MAVLINK_MSG_ID_GPS_RAW_INT).fix_type == mav.GPS_FIX_TYPE_3D_FIX
    assert math.isnan(msg(sim, mav.MAVLINK_MSG_ID_ODOMETRY).pose_covariance[0])


@pytest.mark.slow
def test_gps_loss_failsafe_ends_landed_and_disarmed(gps_loss) -> None:
    # The Descend fallback lands on the accelerometer and the baro: the land detector
    # (MulticopterLandDetector) then auto-disarms (COM_DISARM_LAND), without a ground crash.
    sim, _ = gps_loss
    assert sim.run_until(lambda v: not v.armed, 60.0)
    assert sim.vehicle.stats["plant_ground-crash"] == 0
    assert sim.vehicle.sim.plant.x[4] == 0.0


def _land(suite: str) -> Lockstep:
    setup = VehicleSetup(load_controller("default"), load_vehicle(), sensors=load_suite(suite))
    sim = Lockstep(setup)
    assert sim.command(ARM, 1) == 0
    assert sim.command(TAKEOFF, *[NAN] * 7) == 0
    sim.run(15.0)
    assert sim.command(mav.MAV_CMD_NAV_LAND, *[NAN] * 7) == 0
    sim.run_until(lambda v: not v.armed, 20.0)
    return sim


@pytest.mark.slow
@pytest.mark.parametrize("suite", ["mocap", "gps"])
def test_land_ends_landed_and_disarmed_on_the_truth(suite: str) -> None:
    # The accelerometer reads the ground stopping the vehicle (Plant.contact_accel_ned), so the
    # estimate stops with it instead of descending through the ground.
    sim = _land(suite)
    v = sim.vehicle
    assert not v.armed and v.stats["plant_ground-crash"] == 0
    x = v.sim.plant.x
    assert x[4] == 0.0
    assert math.dist(v.est.pos_ned_m, (x[0], x[2], x[4])) < 0.05


@pytest.mark.slow
def test_fast_engine_lands_on_sensors_bit_identically() -> None:
    # The compiled plant reports the ground contact to the IMU as the reference plant does
    # (sitl.fast.plant.plant_step_contact), so a landing on the gps preset flown with the
    # compiled plant and cascade is the reference's, bit for bit.
    pytest.importorskip("numba")
    runs = []
    for engine in ("reference", "fast"):
        setup = VehicleSetup(load_controller("default"), load_vehicle(),
                             sensors=load_suite("gps"), engine=engine)
        sim = Lockstep(setup)
        assert sim.command(ARM, 1) == 0
        assert sim.command(TAKEOFF, *[NAN] * 7) == 0
        sim.run(12.0)
        assert sim.command(mav.MAV_CMD_NAV_LAND, *[NAN] * 7) == 0
        trace = []
        while sim.vehicle.armed and sim.vehicle.t < 35.0:
            sim.run(0.1)
            p = sim.vehicle.sim.plant
            trace.append((*p.x, *p.contact_accel_ned, *p.contact_rate_frd,
                          *sim.vehicle.est.pos_ned_m))
        runs.append((trace, sim.vehicle.armed, sim.vehicle.stats["plant_ground-crash"]))
    (ref, ref_armed, ref_crash), (fast, fast_armed, fast_crash) = runs
    assert type(Lockstep(VehicleSetup(load_controller("default"), load_vehicle(),
                                      sensors=load_suite("gps"), engine="fast")
                         ).vehicle.sim.plant).__name__ == "FastPlant"
    assert not ref_armed and ref_crash == 0
    assert any(row[12:18] != (0.0,) * 6 for row in ref)              # the contact was seen
    assert fast == ref and (fast_armed, fast_crash) == (ref_armed, ref_crash)
