"""flightcore's position stage on the autopilot's estimate, at a fixed rate.

One ``Pilot.step`` per loop tick: predict the estimate to the vehicle time at which the command
will act, run the cascade's position stage on it (LQI with feed-forward and the thrust/mass
estimate), and turn the attitude target into SET_ATTITUDE_TARGET fields. The autopilot runs the
attitude and rate loops and keeps its failsafes.

PX4 flies the quaternion of an attitude target and drops its roll/pitch rates (only the yaw
rate feeds forward: mavlink_receiver ``handle_message_set_attitude_target``), so it holds one
attitude for a whole period of ours and its P attitude loop trails a turning target by 1 / P.
We send the desired attitude turned ahead by the body rates for half a period plus 1 / P
(``bridge.companion.inner``), and the rates as well.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from bridge.companion.estimate import (
    IntakeState,
    measured_acc_ned,
    predict,
)
from bridge.companion.inner import GainSource, InnerLoop, from_pd, lead_attitude, lead_for
from bridge.companion.thrust import AttitudeCommand, ThrustScale, command, rotor_speeds_for
from flightcore.cascade import Cascade
from flightcore.config import ControllerConfig
from flightcore.frames import Vec3
from flightcore.params import VehicleParams
from flightcore.stages import Estimate, PositionTarget


class StepOut(NamedTuple):
    """What one step commanded and what it saw."""

    cmd: AttitudeCommand
    estimate: Estimate            # predicted to the application time
    pos_error_m: float            # |predicted position - target position| [m]
    horizon_s: float              # how far the estimate was predicted [s]


class Pilot:
    """The companion's position loop.

    Parameters
    ----------
    config : ControllerConfig
        The cascade (its ``position_hz`` is replaced by ``rate_hz``; gains are continuous).
    model : VehicleParams
        The controller's airframe model (mass, drag, rotor constant).
    scale : ThrustScale
        Hover thrust: how newtons map to the autopilot's normalised thrust.
    rate_hz : float
        Loop rate [Hz] (the step's nominal dt).
    inner : InnerLoop or None
        The autopilot's attitude P gains (default: the controller config's own, P = kp/kd).
    """

    def __init__(self, config: ControllerConfig, model: VehicleParams, scale: ThrustScale,
                 rate_hz: float, inner: InnerLoop | None = None) -> None:
        self.cascade = Cascade(config, model)
        self.inner = inner or default_inner(config)
        self.model = model
        self.scale = scale
        self.dt_s = 1.0 / rate_hz
        self.acc_cmd_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)
        self.thrust_n = model.mass_kg * model.gravity_m_s2
        self._last_t: float | None = None

    def set_scale(self, scale: ThrustScale) -> None:
        self.scale = scale

    def set_inner(self, inner: InnerLoop) -> None:
        self.inner = inner

    def reset(self) -> None:
        """Forget the integrator and the thrust/mass estimate (e.g. before OFFBOARD)."""
        self.cascade.reset()
        self._last_t = None

    @property
    def thrust_per_mass(self) -> float:
        """The cascade's thrust/mass estimate [1/kg] (1/m until it has adapted)."""
        tpm = self.cascade.memory.thrust_per_mass
        return 1.0 / self.model.mass_kg if tpm is None else tpm

    @property
    def hover_estimate(self) -> float:
        """The hover thrust [-] the autopilot appears to need, from the thrust/mass estimate."""
        return self.scale.hover / (self.thrust_per_mass * self.model.mass_kg)

    def step(self, target: PositionTarget, intake: IntakeState, t_vehicle_s: float
             ) -> StepOut:
        """One position-loop step for the command that acts at vehicle time ``t_vehicle_s``."""
        acc = measured_acc_ned(intake)
        acc_pred = self.acc_cmd_ned_m_s2 if acc is None else acc
        est = predict(intake, t_vehicle_s, acc_pred, rotor_speeds_for(self.thrust_n, self.model))
        dt = self.dt_s if self._last_t is None else min(max(t_vehicle_s - self._last_t, 1e-3),
                                                        5.0 * self.dt_s)
        self._last_t = t_vehicle_s
        self.cascade.position_step(target, est, t_vehicle_s, dt)
        out = self.cascade.att_target
        self.thrust_n = out.thrust_n
        self.acc_cmd_ned_m_s2 = _acc_of(out.q_ned_frd, out.thrust_n * self.thrust_per_mass,
                                        self.model.gravity_m_s2)
        err = math.inf if target.pos_ned_m is None else math.dist(est.pos_ned_m,
                                                                  target.pos_ned_m)
        if out.q_ned_frd is not None:           # lead the held target (see above)
            out = out._replace(q_ned_frd=lead_attitude(out.q_ned_frd, out.rate_frd_rad_s,
                                                       lead_for(self.inner, self.dt_s)))
        return StepOut(command(out, self.scale), est, err, t_vehicle_s - intake.t_s())


def default_inner(config: ControllerConfig) -> InnerLoop:
    """The attitude P gains of ``config``'s own PD loop (what ``flightcore sitl`` flies)."""
    inner = from_pd(config.kp_roll, config.kd_roll, config.kp_pitch, config.kd_pitch,
                    GainSource.MODEL)
    return inner if inner is not None else InnerLoop(20.0, 20.0, GainSource.MODEL)


def _acc_of(q: tuple[float, float, float, float] | None, f_m_s2: float, g: float) -> Vec3:
    """Kinematic acceleration [m/s^2, NED] of specific thrust ``f_m_s2`` along body -z."""
    if q is None:
        return (0.0, 0.0, 0.0)
    w, x, y, z = q
    zb = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    return (-f_m_s2 * zb[0], -f_m_s2 * zb[1], g - f_m_s2 * zb[2])
