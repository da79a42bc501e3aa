"""The multirate cascade: a thin stateful shell around the pure stage functions.

Loop order on each plant tick k (see ``sitl.runner``): sense -> position stage when due ->
attitude stage when due -> mixer -> plant step. Rates are integers dividing the plant rate.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightcore.config import ControllerConfig
from flightcore.design import Gains, design
from flightcore.errors import ConfigError
from flightcore.mixer import mix
from flightcore.params import VehicleParams
from flightcore.stages import (
    AttitudeTarget,
    Estimate,
    PositionMemory,
    PositionTarget,
    attitude_stage,
    position_stage,
)


@dataclass(frozen=True, slots=True)
class Rates:
    """Loop rates [Hz]; position and attitude must divide the plant rate."""

    plant_hz: int
    position_hz: int
    attitude_hz: int

    def __post_init__(self) -> None:
        for name in ("position_hz", "attitude_hz"):
            hz = getattr(self, name)
            if hz > self.plant_hz or self.plant_hz % hz:
                raise ConfigError(f"{name}={hz} must divide plant_hz={self.plant_hz}")
        if self.attitude_hz < self.position_hz:
            raise ConfigError("attitude_hz must be >= position_hz")

    @property
    def position_every(self) -> int:
        return self.plant_hz // self.position_hz

    @property
    def attitude_every(self) -> int:
        return self.plant_hz // self.attitude_hz


class Cascade:
    """Position + attitude loops and mixer for one vehicle.

    Parameters
    ----------
    config : ControllerConfig
        Which cascade and its weights; gains are designed here (python-control).
    model : VehicleParams
        The controller's vehicle model (nominal; the plant may differ).
    """

    def __init__(self, config: ControllerConfig, model: VehicleParams) -> None:
        self.model = model
        self.gains: Gains = design(config, model)
        self.memory = PositionMemory()
        self.att_target = AttitudeTarget(None, (0.0, 0.0, 0.0), 0.0)
        self.rotor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.saturated = False
        self._mixer_saturated = False          # since the last position step

    @property
    def config(self) -> ControllerConfig:
        return self.gains.config

    def redesign(self, config: ControllerConfig) -> None:
        """Swap in new weights/gains (raises ConfigError and keeps the old ones if invalid)."""
        self.gains = design(config, self.model)

    def reset(self) -> None:
        """Forget integrators and estimates (e.g. on arming)."""
        self.memory = PositionMemory()

    def reset_integral(self) -> None:
        """Forget the position-error integral only (PX4 PositionControl::resetIntegral); the
        thrust/mass and disturbance estimates are kept."""
        self.memory = self.memory._replace(integral_ned_m_s=(0.0, 0.0, 0.0))

    def position_step(self, target: PositionTarget, est: Estimate, t: float,
                      dt: float | None = None) -> AttitudeTarget:
        """One position-loop step at time ``t`` [s].

        ``dt`` is the time since the previous step [s] (default ``1/position_hz``); pass the
        true value when steps are not evenly spaced (e.g. run early on a fresh setpoint).
        """
        # The integrator also freezes while the mixer saturates (anti-windup on the real limit).
        mem = self.memory._replace(saturated=True) if self._mixer_saturated else self.memory
        self._mixer_saturated = False
        step = 1.0 / self.config.position_hz if dt is None else dt
        out = position_stage(target, est, mem, self.gains, self.model, step, t)
        self.memory = out.memory
        self.att_target = out.target
        return out.target

    def set_attitude_target(self, att: AttitudeTarget) -> None:
        """Bypass the position loop (offboard attitude / rate setpoints)."""
        self.att_target = att

    def attitude_step(self, est: Estimate, t: float) -> tuple[float, float, float, float]:
        thrust, torque = attitude_stage(self.att_target, est, self.gains, self.model, t)
        self.rotor_cmd, self.saturated = mix(thrust, torque, self.model)
        self._mixer_saturated |= self.saturated
        return self.rotor_cmd
