"""Collective thrust as PX4 reads it in SET_ATTITUDE_TARGET: normalised, 1 = full thrust.

PX4's receiver (mavlink_receiver.cpp ``handle_message_set_attitude_target`` -> ``fill_thrust``)
puts ``thrust`` on the body z axis of a multicopter (thrust_body[2] = -thrust); its position
controller (PositionControl::_accelerationControl) maps a specific force to that number with
the hover thrust: thrust = |f| * MPC_THR_HOVER / g. We do the same: the cascade's thrust [N]
over the full collective thrust m g / MPC_THR_HOVER. The cascade's thrust/mass estimate
refines it online (it sees the accelerometer against the thrust we commanded), so a wrong or
missing MPC_THR_HOVER is corrected in flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from flightcore.frames import Quat, Vec3
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget

HOVER_RANGE = (0.05, 0.95)          # plausible MPC_THR_HOVER values (PX4's own range 0.1..0.8)


class HoverSource(Enum):
    """Where the hover thrust came from."""

    PARAM = "MPC_THR_HOVER"
    MODEL = "airframe model"


@dataclass(frozen=True, slots=True)
class ThrustScale:
    """Normalised hover thrust ``hover`` [-] for a vehicle of ``mass_kg`` under ``gravity_m_s2``."""

    hover: float
    mass_kg: float
    gravity_m_s2: float
    source: HoverSource

    @property
    def full_thrust_n(self) -> float:
        """Collective thrust [N] that normalised thrust 1 stands for."""
        return self.mass_kg * self.gravity_m_s2 / self.hover

    def normalise(self, thrust_n: float) -> float:
        """Thrust [N] as PX4's normalised collective thrust, clamped to [0, 1]."""
        u = thrust_n / self.full_thrust_n
        return min(max(u, 0.0), 1.0) if math.isfinite(u) else 0.0

    def describe(self) -> str:
        return f"hover thrust {self.hover:.3f} from {self.source.value}"


def from_model(model: VehicleParams) -> ThrustScale:
    """The hover thrust our airframe model predicts (weight over its full thrust)."""
    hover = model.mass_kg * model.gravity_m_s2 / model.max_thrust_n
    return ThrustScale(hover, model.mass_kg, model.gravity_m_s2, HoverSource.MODEL)


def from_param(value: float, model: VehicleParams) -> ThrustScale | None:
    """MPC_THR_HOVER from the autopilot; None when it is not a plausible hover thrust."""
    if not math.isfinite(value) or not HOVER_RANGE[0] <= value <= HOVER_RANGE[1]:
        return None
    return ThrustScale(float(value), model.mass_kg, model.gravity_m_s2, HoverSource.PARAM)


def rotor_speeds_for(thrust_n: float, model: VehicleParams) -> tuple[float, float, float, float]:
    """Equal rotor speeds [rad/s] whose modelled thrust is ``thrust_n`` [N].

    The position stage's thrust/mass estimate compares the accelerometer with the rotors'
    modelled thrust; in front of an autopilot we do not see the rotors, so the thrust we
    commanded stands in for them.
    """
    w = math.sqrt(max(thrust_n, 0.0) / (4.0 * model.thrust_coeff_n_s2))
    return (w, w, w, w)


class AttitudeCommand(NamedTuple):
    """The fields of one SET_ATTITUDE_TARGET (type_mask 0: attitude, body rates and thrust)."""

    q_ned_frd: Quat
    rate_frd_rad_s: Vec3
    thrust: float                  # normalised collective thrust [0, 1]
    type_mask: int = 0


def command(att: AttitudeTarget, scale: ThrustScale) -> AttitudeCommand:
    """Cascade attitude target -> SET_ATTITUDE_TARGET fields (needs an orientation)."""
    if att.q_ned_frd is None:
        raise ValueError("companion attitude targets always carry an orientation")
    return AttitudeCommand(att.q_ned_frd, att.rate_frd_rad_s, scale.normalise(att.thrust_n))
