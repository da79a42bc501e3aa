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
from typing import Generic, TypeVar

from pymavlink.dialects.v20 import common as mav

from bridge import failure_detector, geofence
from bridge.battery_checks import BatteryThresholds, battery_warning, latch_battery_warning
from bridge.failsafe import BatteryWarning, FailsafeFlags
from bridge.failure_detector import FailureDetectorParams, FailureStatus
from bridge.geo import Geo
from bridge.geofence import FenceRegion, GeofenceParams
from bridge.params import ParamStore
from bridge.topics import OffboardStatus, Outbox, VehicleStatus
from flightcore.stages import Estimate

T = TypeVar("T")
NO_BREACH = geofence.GeofenceResult(False)


class Cached(Generic[T]):
    """``build(*values)`` of the parameters ``names``, rebuilt only when one of them changed
    (the position step reads these every 10 ms; building them costs more than reading)."""

    def __init__(self, store: ParamStore, names: tuple[str, ...],
                 build: Callable[..., T]) -> None:
        self.values, self.build = store.values, build
        self.slots = [store.index[n] for n in names]
        self.key: tuple[float, ...] | None = None
        self.value: T | None = None

    def get(self) -> T:
        v = self.values
        key = tuple([v[i] for i in self.slots])
        if key != self.key or self.value is None:
            self.key, self.value = key, self.build(*key)
        return self.value


class SafetyMonitor:
    """Turns what the vehicle knows into PX4's failsafe flags.

    Parameters
    ----------
    params : ParamStore
        The vehicle's parameters (PX4 names).
    outbox : Outbox
        STATUSTEXTs ("Connection to ground station lost", the geofence reason ...).
    """

    def __init__(self, params: ParamStore, outbox: Outbox) -> None:
        self.param = params.get
        param = params
        self.out = outbox
        self.fence: tuple[FenceRegion, ...] = ()      # polygons/circles (mission type FENCE)
        self.gcs_heartbeat_t: float | None = None     # vehicle time of the last GCS HEARTBEAT
        self.gcs_lost = False
        self.fd = FailureStatus()
        self.warning = BatteryWarning.NONE
        self.breach = geofence.GeofenceResult(False)
        self._fd_params = Cached(param, ("FD_FAIL_R", "FD_FAIL_P", "FD_FAIL_R_TTRI",
                                         "FD_FAIL_P_TTRI"), FailureDetectorParams)
        self._bat_thr = Cached(param, ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR"),
                               BatteryThresholds)
        self._gf_params = Cached(param, ("GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"),
                                 lambda a, h, v: GeofenceParams(int(a), h, v))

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
              battery_remaining: float, mission_valid: bool,
              position_valid: bool = True, motor_failed: int = 0,
              axis_tilt_rad: float | None = None) -> FailsafeFlags:
        """The conditions now (call once per position step). ``position_valid`` is the
        estimator's horizontal position validity (EKF2 without aiding for EKF2_NOAID_TOUT:
        local and global position invalid, the modes that need them fall back).
        ``motor_failed``: the rotor the vehicle's detector declared lost (fd_motor_failure).
        ``axis_tilt_rad``: while the three-rotor controller flies, the tilt of the thrust axis
        it controls; the attitude failure detector checks it against FD_FAIL_R/P instead of
        the spinning body's roll/pitch (bridge.rotor_failure)."""
        p = self.param
        hb = self.gcs_heartbeat_t
        if hb is not None and not self.gcs_lost and t - hb > p("COM_DL_LOSS_T"):
            self.gcs_lost = True
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Connection to ground station lost")

        roll, pitch, _ = est.euler_rad
        if axis_tilt_rad is not None:
            roll = pitch = axis_tilt_rad
        self.fd = failure_detector.update_attitude(self.fd, roll, pitch, t,
                                                   self._fd_params.get(), status.armed)

        warning = latch_battery_warning(
            self.warning, battery_warning(battery_remaining, self._bat_thr.get()), status.armed)
        self.warning = warning

        gfp = self._gf_params.get()
        in_air = status.armed and not status.on_ground
        result = geofence.check(est.pos_ned_m, status.home_ned_m, self.fence, gfp) \
            if in_air and gfp.gf_action != 0 and (self.fence or gfp.gf_max_hor_dist_m > 0.0
                                                  or gfp.gf_max_ver_dist_m > 0.0) \
            else NO_BREACH
        if result.breached and not self.breach.breached:
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, result.reason)
        self.breach = result

        return FailsafeFlags(offboard_lost=not offboard.live, gcs_lost=self.gcs_lost,
                             geofence_breached=result.breached, battery_warning=warning,
                             attitude_failure=self.fd.attitude_failure,
                             motor_failure=motor_failed != 0,
                             mission_missing=not mission_valid,
                             local_position_invalid=not position_valid,
                             global_position_invalid=not position_valid)
