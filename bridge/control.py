"""Control: the flightcore cascade on an estimate -> rotor speeds (PX4 mc_pos/att_control).

Owns the cascade, whether the rotors idle, and after a rotor loss the three-rotor controller
(``bridge.rotor_failure.ThreeRotorControl``, which then flies the same setpoints).
``position`` takes the setpoint of the active owner (navigator or offboard input) at the
position rate; ``rotors`` runs the attitude stage and mixer at the attitude rate. A compiled
plant+cascade replaces this class and ``Simulator`` together with objects of the same calls.
"""

from __future__ import annotations

import math

from bridge.rotor_failure import ThreeRotorControl
from flightcore.cascade import Cascade
from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget

IDLE_THRUST_FRACTION = 0.1            # armed on the ground: rotors carry 10 % of the weight
Rotors = tuple[float, float, float, float]
STOPPED: Rotors = (0.0, 0.0, 0.0, 0.0)


def make_cascade(config: ControllerConfig, model: VehicleParams,
                 engine: str = "reference") -> Cascade:
    """The cascade, or its compiled twin ``flightcore.fast.cascade.FastCascade`` for
    ``engine="fast"`` (same calls and numbers; without numba: Cascade, with one warning)."""
    from sitl.runner import Engine, resolve_engine

    if resolve_engine(engine) is Engine.FAST:
        from flightcore.fast.cascade import FastCascade
        return FastCascade(config, model)  # type: ignore[return-value]
    return Cascade(config, model)


class Control:
    """The cascade (None until designed), the idle flag and the last rotor command."""

    def __init__(self, airframe: VehicleParams, cascade: Cascade | None = None) -> None:
        self.cascade = cascade
        self.airframe = airframe
        w_h = airframe.hover_omega_rad_s * math.sqrt(IDLE_THRUST_FRACTION)
        self.idle_rotors: Rotors = (w_h, w_h, w_h, w_h)
        self.idle = True
        self.u: Rotors = STOPPED
        self.recovery: ThreeRotorControl | None = None

    def engage_recovery(self, failed: int, est: Estimate, t: float) -> ThreeRotorControl:
        """Rotor ``failed`` is lost: fly on the other three from now on (until disarmed)."""
        cas = self.cascade
        tpm = cas.memory.thrust_per_mass if cas is not None else None
        self.recovery = ThreeRotorControl(self.airframe, failed, est.pos_ned_m, tpm,
                                          engaged_t_s=t)
        return self.recovery
    def position(self, target: PositionTarget | AttitudeTarget | None, est: Estimate,
                 t: float, dt: float, armed: bool) -> bool:
        """One position-rate step on ``target`` (None = idle). True when the cascade ran."""
        cascade = self.cascade
        if target is None or not armed or cascade is None:
            self.idle = True
            if cascade is not None:
                cascade.reset()
            return False
        self.idle = False
        if self.recovery is not None:       # attitude targets cannot be flown: hold
            self.recovery.position(target if isinstance(target, PositionTarget) else None,
                                   est, t, dt)
            return True
        if isinstance(target, AttitudeTarget):
            cascade.set_attitude_target(target)
        else:   # the true time since the last step (fresh setpoints make steps uneven)
            cascade.position_step(target, est, t, dt)
        return True

    def rotors(self, est: Estimate, t: float, armed: bool) -> Rotors:
        """Rotor speeds for this attitude period [rad/s]."""
        if not armed:
            u = STOPPED
        elif self.idle or self.cascade is None:
            u = self.idle_rotors
        elif self.recovery is not None:
            u = self.recovery.rotors(est, self.u)
        else:
            u = self.cascade.attitude_step(est, t)
        self.u = u
        return u

    def att_target(self) -> AttitudeTarget:
        cas = self.cascade
        return cas.att_target if cas is not None else AttitudeTarget(None, (0.0, 0.0, 0.0), 0.0)
