"""The sensor rig of one vehicle: samples each model at its rate, delays what arrives late.

    rig.tick(t, x, omega, sf) -> (ImuSample, [measurements delivered at t])

Each sensor draws from its own child of the run's seed (``numpy.random.SeedSequence.spawn``), so
adding a sensor to a suite does not change another sensor's noise.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from flightcore.errors import ConfigError
from flightcore.estimator.measurements import (
    BaroSample,
    GpsFix,
    ImuSample,
    MagSample,
    MocapPose,
)
from flightcore.frames import euler_to_dcm, euler_to_quat
from sitl.dynamics import State
from sitl.sensors import models
from sitl.sensors.noise import GaussianBlocks
from sitl.sensors.params import SensorSuite

Measurement = GpsFix | BaroSample | MagSample | MocapPose


class _Timer:
    """Due every ``1/rate_hz`` seconds of simulated time, from t = 0."""

    __slots__ = ("next_t", "period")

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz
        self.next_t = 0.0

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.next_t:
            return False
        self.next_t += self.period
        return True


class SensorRig:
    """All sensor models of a suite with their states, noise streams and latency queues.

    Parameters
    ----------
    suite : SensorSuite
        Must not be ideal (it needs an IMU).
    plant_hz : int
        The plant rate; the IMU rate must divide it.
    hover_speed_rad_s : float
        Rotor speed at hover (vibration amplitude reference).
    seed : int
        The run's seed.
    """

    def __init__(self, suite: SensorSuite, plant_hz: int, hover_speed_rad_s: float,
                 seed: int) -> None:
        if suite.imu is None:
            raise ConfigError("the ideal suite has no sensor rig")
        if plant_hz % suite.imu.rate_hz:
            raise ConfigError(f"[imu] rate_hz={suite.imu.rate_hz} must divide the plant rate "
                              f"{plant_hz} Hz")
        self.suite = suite
        self.home_lla = suite.home.lla()
        self.hover_speed = hover_speed_rad_s
        self.imu_every = plant_hz // suite.imu.rate_hz
        ss = np.random.SeedSequence(seed if suite.seed is None else suite.seed)
        rngs = [np.random.default_rng(s) for s in ss.spawn(5)]
        self.imu_state = models.imu_init(suite.imu, rngs[0])
        self._imu_z = GaussianBlocks(rngs[0], models.IMU_NORMALS)
        self._baro_z = GaussianBlocks(rngs[1], models.BARO_NORMALS)
        self._mag_z = GaussianBlocks(rngs[2], models.MAG_NORMALS)
        self._gps_z = GaussianBlocks(rngs[3], models.GPS_NORMALS)
        self._mocap_z = GaussianBlocks(rngs[4], models.MOCAP_NORMALS)
        self.baro_drift_pa = 0.0
        self.gps_state = models.GpsState()
        self.field_ned = models.earth_field_ned_gauss(suite.mag) if suite.mag else (0.0, 0.0, 0.0)
        self._timers = {name: _Timer(getattr(suite, name).rate_hz)
                        for name in ("baro", "mag", "gps", "mocap") if getattr(suite, name)}
        self._pending: deque[tuple[float, Measurement]] = deque()
        self._k = 0
        self.last_imu: ImuSample | None = None
        self.last_baro: BaroSample | None = None
        self.last_mag: MagSample | None = None
        self.last_gps: GpsFix | None = None          # as delivered (after the latency)
        self.last_mocap: MocapPose | None = None

    def tick(self, t: float, x: State, omega: tuple[float, ...],
             sf: tuple[float, float, float], rate_frd: tuple[float, float, float] | None = None,
             ) -> tuple[ImuSample | None, list[Measurement]]:
        """Sample what is due at ``t`` from the true state; return the IMU sample (or None when
        the IMU is slower than the plant and not due) and the measurements delivered now.
        ``rate_frd``: what the gyro reads (default the state's body rates)."""
        s = self.suite
        imu = None
        if self._k % self.imu_every == 0:
            w = (x[7], x[9], x[11]) if rate_frd is None else rate_frd
            imu, self.imu_state = models.imu_sample(s.imu, self.imu_state, t, w,
                                               sf, omega, self.hover_speed, self._imu_z.next())
            self.last_imu = imu
        self._k += 1
        timers = self._timers
        pos, vel = (x[0], x[2], x[4]), (x[1], x[3], x[5])
        if "baro" in timers and timers["baro"].due(t):
            b, self.baro_drift_pa = models.baro_sample(s.baro, self.baro_drift_pa, t,
                                                  self.home_lla[2] - x[4], self._baro_z.next())
            self._pending.append((t, b))
        if "mag" in timers and timers["mag"].due(t):
            m = models.mag_sample(s.mag, self.field_ned, t, euler_to_dcm(x[6], x[8], x[10]),
                             self._mag_z.next())
            self._pending.append((t, m))
        if "gps" in timers and timers["gps"].due(t):
            g, self.gps_state = models.gps_sample(s.gps, self.gps_state, self.home_lla, t, pos, vel,
                                             self._gps_z.next())
            self._pending.append((t + s.gps.latency_s, g))
        if "mocap" in timers and timers["mocap"].due(t):
            mp = models.mocap_sample(s.mocap, t, pos, euler_to_quat(x[6], x[8], x[10]),
                                self._mocap_z.next())
            self._pending.append((t + s.mocap.latency_s, mp))
        out: list[Measurement] = []
        pend = self._pending
        if pend:
            # Latencies differ per sensor, so the queue is not in delivery order: scan it.
            keep: deque[tuple[float, Measurement]] = deque()
            for when, m in pend:
                if t + 1e-9 >= when:
                    out.append(m)
                    self._remember(m)
                else:
                    keep.append((when, m))
            self._pending = keep
        return imu, out

    def _remember(self, m: Measurement) -> None:
        if isinstance(m, GpsFix):
            self.last_gps = m
        elif isinstance(m, BaroSample):
            self.last_baro = m
        elif isinstance(m, MagSample):
            self.last_mag = m
        else:
            self.last_mocap = m


def max_latency_s(suite: SensorSuite) -> float:
    """The largest latency in the suite [s] (the estimator's fusion horizon)."""
    return max((s.latency_s for s in (suite.gps, suite.mocap) if s is not None), default=0.0)
