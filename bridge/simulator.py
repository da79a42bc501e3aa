"""The simulator: the nonlinear plant and its battery, and the estimate the controller sees.

This is the seam where the vehicle meets the world. Anything with the ``SimulatorPort`` shape
can stand here: the SITL plant (this module, estimate = true state), a plant with sensor models
and an estimator (``estimate`` from the estimator instead of the true state), a compiled
plant (same calls), or a link to a remote autopilot.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Protocol

from bridge.topics import SensorTelemetry
from flightcore.estimator.measurements import ImuSample
from flightcore.params import VehicleParams
from flightcore.stages import Estimate
from sitl import battery as pack
from sitl.disturbances import RotorFailure, exogenous
from sitl.dynamics import NO_EXO, rest_state
from sitl.plant import ExitStatus, Plant
from sitl.runner import estimate
from sitl.sensors.imu_tap import ImuTap

Rotors = tuple[float, float, float, float]
BATTERY_STEP_S = 0.01            # the pack is advanced this often [s]


class SimulatorPort(Protocol):
    """What the vehicle needs from its world."""

    est: Estimate                    # the state the controller acts on (end of the last step)

    @property
    def battery(self) -> float:      # remaining charge 0..1 (the estimator's)
        ...

    def battery_report(self) -> pack.BatteryReport:   # BATTERY_STATUS fields
        ...

    def set_battery_capacity(self, capacity_mah: float) -> None:   # BAT1_CAPACITY
        ...

    def set_rotor_failed(self, rotor: int, failed: bool) -> None:   # MAV_CMD_INJECT_FAILURE
        ...

    def imu_sample(self, t_s: float, rate_hz: float) -> ImuSample:   # the vehicle's IMU
        ...

    @property
    def on_ground(self) -> bool:     # resting on the ground (contact)
        ...

    def at_rest(self) -> bool:       # on the ground with stopped rotors: stepping is a no-op
        ...

    def step(self, u: Rotors, n: int, dt: float, armed: bool) -> ExitStatus:
        """Advance ``n`` plant steps of ``dt`` with rotor speeds ``u`` [rad/s]."""
        ...

    def telemetry(self) -> SensorTelemetry | None:
        """Sensor samples and estimator status (None: ideal sensing, see bridge.sensed)."""
        ...


class Simulator:
    """SITL world: ``sitl.plant.Plant`` at the plant rate, estimate = true state.

    Parameters
    ----------
    params : VehicleParams
        The simulated airframe.
    stats : Counter
        The vehicle's counters (plant failures are counted here).
    """

    def __init__(self, params: VehicleParams, stats: Counter[str], *,
                 engine: str = "reference", battery: pack.BatteryParams | None = None) -> None:
        self.params = params
        self.stats = stats
        self._plant_cls = plant_class(engine)
        self.plant = self._plant_cls(params, rest_state(), (0.0, 0.0, 0.0, 0.0))
        self.pack = battery or pack.load_battery()
        self.bat = pack.initial_state(self.pack)
        self.report = pack.report(self.bat, self.pack)
        self._drawn_s = 0.0                   # time since the last pack update [s]
        self.exo = NO_EXO                     # rotor effectiveness (injected motor failures)
        self.failed: frozenset[int] = frozenset()
        self.imu = ImuTap()
        self.est = self._estimate()

    @property
    def battery(self) -> float:
        return self.bat.remaining

    def battery_report(self) -> pack.BatteryReport:
        return self.report

    def set_battery_capacity(self, capacity_mah: float) -> None:
        if capacity_mah != self.pack.capacity_mah:
            self.bat, self.pack = pack.with_capacity(self.bat, self.pack, capacity_mah)
            self.report = pack.report(self.bat, self.pack)

    def set_rotor_failed(self, rotor: int, failed: bool) -> None:
        """Rotor ``rotor`` (1..4) stops producing thrust and torque (or works again)."""
        self.failed = self.failed | {rotor} if failed else self.failed - {rotor}
        self.exo = exogenous(0.0, (), (0.0, 0.0, 0.0),
                             tuple(RotorFailure(r, 0.0) for r in sorted(self.failed)))

    def imu_sample(self, t_s: float, rate_hz: float) -> ImuSample:
        """The IMU model (noise, bias, bias walk) on the plant now, sampled at ``rate_hz``."""
        p = self.plant
        x = p.x
        return self.imu.sample(t_s, rate_hz, (x[7], x[9], x[11]),
                               p.specific_force_frd(self.exo), p.omega, self.params)

    def _estimate(self) -> Estimate:
        p = self.plant
        return estimate(p.x, p.omega, p.specific_force_frd(self.exo))

    @property
    def on_ground(self) -> bool:
        return bool(self.plant.landed)

    def at_rest(self) -> bool:
        p = self.plant
        return bool(p.landed and p.omega == (0.0, 0.0, 0.0, 0.0))

    def telemetry(self) -> SensorTelemetry | None:
        return None

    def step(self, u: Rotors, n: int, dt: float, armed: bool) -> ExitStatus:
        """Run the plant ``n`` steps; after a NaN or a ground crash it is reset at rest where
        it was (the caller disarms). Returns the first failure, else OK."""
        plant = self.plant
        status = ExitStatus.OK
        exo = self.exo
        advance = getattr(plant, "advance", None)        # the compiled plant: one call
        if advance is not None:
            if advance(u, exo, dt, n)[0] is not ExitStatus.OK:
                status = plant.status
                self._failure(status)
        else:
            for _ in range(n):
                if plant.step(u, exo, dt) is not ExitStatus.OK:
                    status = plant.status
                    self._failure(status)
                    break
        self.est = self._estimate()
        self._drawn_s += n * dt
        if self._drawn_s >= BATTERY_STEP_S:        # the pack at 100 Hz, at the rotors' power now
            power = pack.electrical_power_w(self.plant.omega, self.params, self.pack)
            self.bat = pack.step(self.bat, power, self._drawn_s, self.pack, armed)
            self.report = pack.report(self.bat, self.pack)
            self._drawn_s = 0.0
        return status

    def _failure(self, status: ExitStatus) -> None:
        self.stats[f"plant_{status.value}"] += 1
        if status in (ExitStatus.NAN, ExitStatus.GROUND_CRASH):
            x = self.plant.x
            yaw = x[10] if math.isfinite(x[10]) else 0.0
            n, e = (x[0], x[2]) if math.isfinite(x[0] + x[2]) else (0.0, 0.0)
            self.plant = self._plant_cls(self.params,
                                         rest_state(pos_ned_m=(n, e, 0.0), yaw_rad=yaw))
        else:
            self.plant.status = ExitStatus.OK


def plant_class(engine: str) -> type:
    """``sitl.plant.Plant``, or its compiled twin ``sitl.fast.realtime.FastPlant`` for
    ``engine="fast"`` (same calls and numbers; without numba: Plant, with one warning)."""
    from sitl.runner import Engine, resolve_engine

    if resolve_engine(engine) is Engine.FAST:
        from sitl.fast.realtime import FastPlant
        return FastPlant
    return Plant


def is_crash(status: ExitStatus) -> bool:
    """A failure after which the vehicle was reset on the ground (and must disarm)."""
    return status in (ExitStatus.NAN, ExitStatus.GROUND_CRASH)
