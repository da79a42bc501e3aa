"""Typed sensor samples the estimator consumes (what the drivers publish on a real vehicle).

Every sample carries the time it was *taken* (``t_s``), not when it arrived: a GPS fix that
arrives 150 ms late still says when it was measured, and the estimator fuses it there.
"""

from __future__ import annotations

from typing import NamedTuple

from flightcore.frames import Quat, Vec3


class ImuSample(NamedTuple):
    """One IMU sample: body rates and specific force, FRD."""

    t_s: float
    gyro_frd_rad_s: Vec3
    accel_frd_m_s2: Vec3


class BaroSample(NamedTuple):
    """Static pressure [Pa] and the air temperature [deg C]."""

    t_s: float
    pressure_pa: float
    temperature_c: float = 15.0


class MagSample(NamedTuple):
    """Magnetic field in the body frame [gauss], FRD."""

    t_s: float
    field_frd_gauss: Vec3


class GpsFix(NamedTuple):
    """A GNSS solution (``fix_type`` 3 = 3-D fix, 0 = none) with its reported accuracy."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float                      # AMSL
    vel_ned_m_s: Vec3
    eph_m: float                      # horizontal position accuracy (1 sigma)
    epv_m: float                      # vertical position accuracy (1 sigma)
    speed_accuracy_m_s: float
    fix_type: int = 3
    satellites: int = 10


class MocapPose(NamedTuple):
    """External-vision / motion-capture pose in the local NED frame."""

    t_s: float
    pos_ned_m: Vec3
    q_ned_frd: Quat
