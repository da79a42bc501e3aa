"""Control: the flightcore cascade on an estimate -> rotor speeds (PX4 mc_pos/att_control).

Owns the cascade, whether the rotors idle, and after a rotor loss the three-rotor controller
(``bridge.rotor_failure.ThreeRotorControl``, which then flies the same setpoints).
``position`` takes the setpoint of the active owner (navigator or offboard input) at the
position rate; ``rotors`` runs the attitude stage and mixer at the attitude rate.

Ground contact in flight (MulticopterPositionControl::Run, ``flying_but_ground_contact``): the
land detector says the vehicle touches the ground while it has not yet detected a landing. PX4
then replaces the position/velocity setpoint by "no correction" (an empty setpoint with a large
downward acceleration, so the thrust goes to MPC_THR_MIN along the vertical, at the current
heading) and resets the velocity integrators, so neither a horizontal position error nor a
wound-up integrator tilts a vehicle that stands on the ground. Attitude setpoints (offboard) are
not touched, as in PX4 (the override lives in the position controller). While flying, the
vertical thrust of a position target is held at or above MPC_THR_MIN as PX4's velocity
controller holds it.

A compiled plant+cascade replaces this class and ``Simulator`` together with objects of the
same calls.
"""

from __future__ import annotations

import math

from bridge.rotor_failure import ThreeRotorControl
from flightcore.cascade import Cascade
from flightcore.config import ControllerConfig
from flightcore.frames import euler_to_quat
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, Estimate, PositionTarget, thrust_axis_attitude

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
                 t: float, dt: float, armed: bool, flying: bool = False,
                 ground_contact: bool = False, thrust_min: float = 0.0,
                 landing: bool = False) -> bool:
        """One position-rate step on ``target`` (None = idle). True when the cascade ran.

        ``flying``: taken off and no landing detected yet (PX4 TakeoffState::flight). Then a
        position target's vertical thrust is kept at or above ``thrust_min`` (MPC_THR_MIN, a
        fraction of full thrust; ``with_thrust_min``), and on ``ground_contact`` (the land
        detector's) it is replaced by ``ground_contact_target`` with the integrators reset.
        The floor applies only in a ``landing`` descent (PX4 applies it in all flight): on this
        airframe MPC_THR_MIN = 0.12 is 59 % of the hover thrust (MPC_THR_HOVER 0.204), which
        would cap an offboard trajectory's downward acceleration at 0.41 g."""
        thrust_min_n = thrust_min * self.airframe.max_thrust_n if flying else 0.0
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
        elif ground_contact and flying:
            cascade.reset_integral()            # PositionControl::resetIntegral
            cascade.set_attitude_target(ground_contact_target(est, t, thrust_min_n))
        else:   # the true time since the last step (fresh setpoints make steps uneven)
            att = cascade.position_step(target, est, t, dt)
            if thrust_min_n > 0.0 and landing:
                limited = with_thrust_min(att, thrust_min_n)
                if limited is not att:
                    cascade.set_attitude_target(limited)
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

    def thrust_setpoint_n(self) -> float:
        """The collective thrust the controller commands [N] (PX4 vehicle_thrust_setpoint,
        before the mixer): 0 while idle."""
        cas = self.cascade
        if self.idle or cas is None:
            return 0.0
        if self.recovery is not None:       # it commands rotor speeds: their thrust
            return self.airframe.thrust_coeff_n_s2 * sum(w * w for w in self.u)
        return cas.att_target.thrust_n

    def att_target(self) -> AttitudeTarget:
        cas = self.cascade
        return cas.att_target if cas is not None else AttitudeTarget(None, (0.0, 0.0, 0.0), 0.0)


def ground_contact_target(est: Estimate, t: float, thrust_n: float) -> AttitudeTarget:
    """What PX4's position controller commands on ground contact in flight: the empty setpoint
    with acceleration (0, 0, 100) m/s^2 gives a vertical thrust axis (no horizontal thrust),
    the collective clamped to its minimum ``thrust_n`` [N], the yaw setpoint at the current
    heading and no yaw rate."""
    return AttitudeTarget(euler_to_quat(0.0, 0.0, est.euler_rad[2]), (0.0, 0.0, 0.0), thrust_n, t)


def with_thrust_min(att: AttitudeTarget, thrust_min_n: float) -> AttitudeTarget:
    """``att`` with the vertical part of its thrust vector at least ``thrust_min_n`` [N] and the
    horizontal part kept (PX4 PositionControl::_velocityControl clamps the vertical thrust to
    [MPC_THR_MIN, MPC_THR_MAX] while flying, so a commanded descent never leaves a short thrust
    vector that a small horizontal correction tilts far). The heading is kept."""
    q = att.q_ned_frd
    if q is None:
        return att
    w, x, y, z = q
    zb = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    up_n = att.thrust_n * zb[2]
    if up_n >= thrust_min_n:
        return att
    hx, hy = att.thrust_n * zb[0], att.thrust_n * zb[1]
    thrust = math.sqrt(hx * hx + hy * hy + thrust_min_n * thrust_min_n)
    yb_x, yb_y = 2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z)
    yaw = math.atan2(-yb_x, yb_y)                 # yb is perpendicular to the heading
    q_min = thrust_axis_attitude((hx / thrust, hy / thrust, thrust_min_n / thrust), yaw)
    return att._replace(q_ned_frd=q_min, thrust_n=thrust)
