"""The SITL world with sensor models and the estimator: ``est`` is what the estimator says.

    SensedSimulator.step(u, n, dt, armed)   per plant step: sensors sample the true state, the
                                            estimator updates, then the plant advances
    SensedSimulator.telemetry()             -> SensorTelemetry (samples + estimator status)
    make_simulator(setup, stats)            the world ``setup.sensors`` asks for

Same ``SimulatorPort`` shape as ``bridge.simulator.Simulator`` (which it extends), so the
vehicle does not know which one it flies on.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

from bridge.simulator import Rotors, Simulator, SimulatorPort, is_crash
from bridge.topics import SensorTelemetry, VehicleSetup
from flightcore.params import VehicleParams
from flightcore.stages import Estimate
from sitl.plant import ExitStatus
from sitl.sensing import Sensing
from sitl.sensors.params import HomeParams, SensorSuite


class SensedSimulator(Simulator):
    """``Simulator`` whose estimate comes from the sensor models through the estimator.

    Parameters
    ----------
    params : VehicleParams
        The simulated airframe.
    stats : Counter
        The vehicle's counters.
    suite : SensorSuite
        Not ideal. Its home is replaced by the vehicle's, so GPS_RAW_INT and
        GLOBAL_POSITION_INT agree.
    plant_hz : int
        Plant rate [Hz] (the IMU rate must divide it).
    home_lla : tuple
        The vehicle's home (lat [deg], lon [deg], alt AMSL [m]).
    seed : int
        Seed of the sensor noise.
    engine : str
        The plant: "fast" (compiled, ``sitl.fast.realtime.FastPlant``, with the ground
        contact the IMU reads) or "reference"; the same numbers. The sensor models and the
        estimator run in Python either way.
    """

    def __init__(self, params: VehicleParams, stats: Counter[str], suite: SensorSuite,
                 plant_hz: int, home_lla: tuple[float, float, float], seed: int = 0, *,
                 engine: str = "reference") -> None:
        self.suite = replace(suite, home=HomeParams(*home_lla))
        self.plant_hz = plant_hz
        self.seed = seed
        self.t_s = 0.0
        self.sensing: Sensing | None = None
        super().__init__(params, stats, engine=engine)   # makes the plant, then self.est

    def _estimate(self) -> Estimate:
        if self.sensing is None:                  # first call, or after a reset
            self.sensing = Sensing(self.suite, self.params, self.plant_hz, self.plant.x,
                                   self.seed)
        return self.sensing.estimate(self.plant.omega)

    def at_rest(self) -> bool:
        """Never: the sensors keep sampling (and the estimator running) on the ground, as on
        hardware, so GPS_RAW_INT has a fix and the filter has converged before arming."""
        return False

    def step(self, u: Rotors, n: int, dt: float, armed: bool) -> ExitStatus:
        status = ExitStatus.OK
        for _ in range(n):
            p = self.plant                        # the IMU reads the ground contact too
            self.sensing.tick(self.t_s, p.x, p.omega, p.accel_frd(self.exo), p.rate_frd())
            self.t_s += dt
            status = super().step(u, 1, dt, armed)
            if status is not ExitStatus.OK:
                if is_crash(status):              # the plant was reset: so is the estimator
                    self.sensing = None
                    self.est = self._estimate()
                break
        return status

    def telemetry(self) -> SensorTelemetry:
        rig = self.sensing.rig
        return SensorTelemetry(rig.last_imu, rig.last_baro, rig.last_mag, rig.last_gps,
                               self.sensing.status())


def make_simulator(setup: VehicleSetup, stats: Counter[str]) -> SimulatorPort:
    """The world of ``setup``: the true-state plant, or sensor models + estimator."""
    suite = setup.sensors
    if suite is None or suite.is_ideal:
        return Simulator(setup.plant_params, stats, engine=setup.engine)
    h = setup.home
    return SensedSimulator(setup.plant_params, stats, suite, setup.plant_hz,
                           (h.lat_deg, h.lon_deg, h.alt_m), engine=setup.engine)
