"""The failsafe conditions, gathered once per position step (PX4's HealthAndArmingChecks).

    estimate, VehicleStatus, OffboardStatus, battery charge, fence, GCS HEARTBEAT times
      -> SafetyMonitor.flags(...) -> bridge.failsafe.FailsafeFlags for the commander

It owns the detectors' memories: the attitude failure detector (FailureDetector), the battery
warning latch (BatteryChecks: only worse while armed), the geofence breach and the GCS link
(Commander::dataLinkCheck: lost COM_DL_LOSS_T after the last GCS HEARTBEAT, once one was seen),
and announces their changes as PX4 does.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from bridge import failure_detector, geofence
from bridge.failsafe import (
    BatteryThresholds,
    BatteryWarning,
    FailsafeFlags,
    battery_warning,
    latch_battery_warning,
)
from bridge.failure_detector import FailureDetectorParams, FailureStatus
from bridge.geo import Geo
from bridge.geofence import FenceRegion, GeofenceParams
from bridge.topics import OffboardStatus, Outbox, VehicleStatus
from flightcore.stages import Estimate


class SafetyMonitor:
    """Turns what the vehicle knows into PX4's failsafe flags.

    Parameters
    ----------
    param : callable
        ``param(name)``: the parameter store's value by PX4 name.
    outbox : Outbox
        STATUSTEXTs ("Connection to ground station lost", the geofence reason ...).
    """

    def __init__(self, param: Callable[[str], float], outbox: Outbox) -> None:
        self.param = param
        self.out = outbox
        self.fence: tuple[FenceRegion, ...] = ()      # polygons/circles (mission type FENCE)
        self.gcs_heartbeat_t: float | None = None     # vehicle time of the last GCS HEARTBEAT
        self.gcs_lost = False
        self.fd = FailureStatus()
        self.warning = BatteryWarning.NONE
        self.breach = geofence.GeofenceResult(False)

    def gcs_heartbeat(self, t: float) -> None:
        """A HEARTBEAT from a ground station (MAV_TYPE_GCS) arrived."""
        self.gcs_heartbeat_t = t
        if self.gcs_lost:
            self.gcs_lost = False
            self.out.statustext(mav.MAV_SEVERITY_INFO, "GCS connection regained")

    def set_fence(self, items: tuple[geofence.FenceItem, ...], origin: Geo) -> int:
        """A fence plan was uploaded (mission_type FENCE): the MAV_MISSION_RESULT to answer."""
        try:
            self.fence = geofence.fence_from_items(items, origin)
        except geofence.FenceError as exc:
            self.out.statustext(mav.MAV_SEVERITY_WARNING, f"Geofence: {exc}")
            return exc.result
        if items:
            self.out.statustext(mav.MAV_SEVERITY_INFO, f"Geofence: {len(self.fence)} regions")
        return mav.MAV_MISSION_ACCEPTED

    @property
    def fence_enabled(self) -> bool:
        return bool(self.fence) or self.param("GF_MAX_HOR_DIST") > 0.0 \
            or self.param("GF_MAX_VER_DIST") > 0.0

    def flags(self, t: float, est: Estimate, status: VehicleStatus, offboard: OffboardStatus,
              battery_remaining: float, mission_valid: bool) -> FailsafeFlags:
        """The conditions now (call once per position step)."""
        p = self.param
        hb = self.gcs_heartbeat_t
        if hb is not None and not self.gcs_lost and t - hb > p("COM_DL_LOSS_T"):
            self.gcs_lost = True
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Connection to ground station lost")

        fdp = FailureDetectorParams(p("FD_FAIL_R"), p("FD_FAIL_P"), p("FD_FAIL_R_TTRI"),
                                    p("FD_FAIL_P_TTRI"))
        roll, pitch, _ = est.euler_rad
        self.fd = failure_detector.update_attitude(self.fd, roll, pitch, t, fdp, status.armed)

        thr = BatteryThresholds(p("BAT_LOW_THR"), p("BAT_CRIT_THR"), p("BAT_EMERGEN_THR"))
        warning = latch_battery_warning(self.warning, battery_warning(battery_remaining, thr),
                                        status.armed)
        self.warning = warning

        in_air = status.armed and not status.on_ground
        result = geofence.check(est.pos_ned_m, status.home_ned_m, self.fence,
                                GeofenceParams(int(p("GF_ACTION")), p("GF_MAX_HOR_DIST"),
                                               p("GF_MAX_VER_DIST"))) \
            if in_air and p("GF_ACTION") != 0 else geofence.GeofenceResult(False)
        if result.breached and not self.breach.breached:
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, result.reason)
        self.breach = result

        return FailsafeFlags(offboard_lost=not offboard.live, gcs_lost=self.gcs_lost,
                             geofence_breached=result.breached, battery_warning=warning,
                             attitude_failure=self.fd.attitude_failure,
                             mission_missing=not mission_valid)
