"""One IMU on a running plant, sampled when the vehicle asks (the SITL vehicle's own IMU).

    ImuTap(params=None, seed=0).sample(t, rate_hz, rate_frd, specific_force_frd, rotor_speeds,
                                       airframe) -> ImuSample

The ``gps`` preset's consumer-grade IMU (PX4 SITL noise levels, turn-on bias, bias random
walk), seeded; its noise is scaled to the rate it is sampled at (the parameters are replaced
when that rate changes; a vehicle samples at one rate).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flightcore.estimator.measurements import ImuSample
from flightcore.frames import Vec3
from flightcore.params import VehicleParams
from sitl.sensors.models import IMU_NORMALS, imu_init, imu_sample
from sitl.sensors.noise import GaussianBlocks
from sitl.sensors.params import ImuParams, load_suite


def default_imu() -> ImuParams:
    """The ``gps`` preset's IMU."""
    imu = load_suite("gps").imu
    if imu is None:                      # the preset always has one
        raise ValueError("the gps sensor preset has no IMU")
    return imu


class ImuTap:
    """An IMU model and its noise stream, set up here (reading the preset, seeding the
    generator, drawing the turn-on errors): the first sample comes in a real-time tick."""

    def __init__(self, params: ImuParams | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else default_imu()
        self.seed = seed
        rng = np.random.default_rng(seed)
        self._state = imu_init(self.params, rng)
        self._normals = GaussianBlocks(rng, IMU_NORMALS)
        self._rate_hz = float(self.params.rate_hz)

    def sample(self, t_s: float, rate_hz: float, rate_frd_rad_s: Vec3,
               specific_force_frd_m_s2: Vec3, rotor_speed_rad_s: tuple[float, ...],
               airframe: VehicleParams) -> ImuSample:
        """One sample of the true rates and specific force at ``t_s`` [s]."""
        if rate_hz != self._rate_hz:
            self.params = replace(self.params, rate_hz=round(rate_hz))
            self._rate_hz = rate_hz
        s, self._state = imu_sample(self.params, self._state, t_s, rate_frd_rad_s,
                                    specific_force_frd_m_s2, rotor_speed_rad_s,
                                    airframe.hover_omega_rad_s, self._normals.next())
        return s
