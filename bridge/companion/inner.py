"""The autopilot's attitude loop as the companion must lead it.

PX4 flies the quaternion of SET_ATTITUDE_TARGET and drops its roll and pitch rates
(mavlink_receiver ``handle_message_set_attitude_target`` keeps only ``yaw_sp_move_rate``);
its attitude loop is a P controller on the attitude error, rate setpoint = MC_ROLL_P x angle
(AttitudeControl::update), followed by the rate loop. Without the rate feed-forward such a
loop follows a turning attitude 1 / P behind (a ramp of rate w settles at an error w / P):
50 ms at P = 20 1/s, 150 ms at PX4's default MC_ROLL_P = 6.5. Sending the attitude target
turned ahead by the body rate for 1 / P makes the P loop command exactly that rate, the same
law as the rate feed-forward the autopilot's own position controller gets. Yaw keeps its rate
feed-forward in PX4, so it needs no lead.

    lead_for(inner, dt_s) -> per-axis lead [s]      lead_attitude(q, rates, lead) -> q
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from bridge.companion.estimate import propagate_attitude
from flightcore.frames import Quat, Vec3

P_RANGE = (0.5, 200.0)            # plausible attitude P gains [1/s] (PX4: MC_ROLL_P 0..12)


class GainSource(Enum):
    """Where the attitude P gains came from."""

    PX4 = "MC_ROLL_P/MC_PITCH_P"
    FLIGHTCORE = "FC_KP_*/FC_KD_*"
    MODEL = "controller config"


@dataclass(frozen=True, slots=True)
class InnerLoop:
    """Roll and pitch attitude P gains [1/s] of the autopilot (rate setpoint per radian)."""

    p_roll_1_s: float
    p_pitch_1_s: float
    source: GainSource

    def describe(self) -> str:
        return (f"attitude P {self.p_roll_1_s:.2f}/{self.p_pitch_1_s:.2f} 1/s from "
                f"{self.source.value}")


def _plausible(*gains: float) -> bool:
    return all(math.isfinite(g) and P_RANGE[0] <= g <= P_RANGE[1] for g in gains)


def from_px4(mc_roll_p: float, mc_pitch_p: float) -> InnerLoop | None:
    """PX4's MC_ROLL_P / MC_PITCH_P [1/s]; None when not plausible."""
    if not _plausible(mc_roll_p, mc_pitch_p):
        return None
    return InnerLoop(float(mc_roll_p), float(mc_pitch_p), GainSource.PX4)


def from_pd(kp_roll: float, kd_roll: float, kp_pitch: float, kd_pitch: float,
            source: GainSource = GainSource.FLIGHTCORE) -> InnerLoop | None:
    """flightcore's attitude PD (angular-acceleration gains kp [1/s^2], kd [1/s]) written as
    its rate loop: P = kp / kd [1/s]. None when not plausible."""
    if not (kd_roll > 0.0 and kd_pitch > 0.0):
        return None
    p_r, p_p = kp_roll / kd_roll, kp_pitch / kd_pitch
    return InnerLoop(p_r, p_p, source) if _plausible(p_r, p_p) else None


def lead_for(inner: InnerLoop, dt_s: float) -> Vec3:
    """Per-axis lead [s] (roll, pitch, yaw) for a target held ``dt_s`` [s]: half the hold
    (the attitude of mid-period) plus 1 / P on roll and pitch."""
    h = 0.5 * dt_s
    return (h + 1.0 / inner.p_roll_1_s, h + 1.0 / inner.p_pitch_1_s, h)


def lead_attitude(q: Quat, rate_frd_rad_s: Vec3, lead_s: Vec3) -> Quat:
    """``q`` turned by the body rate [rad/s], each axis for its own lead [s]."""
    turn = (rate_frd_rad_s[0] * lead_s[0], rate_frd_rad_s[1] * lead_s[1],
            rate_frd_rad_s[2] * lead_s[2])
    return propagate_attitude(q, turn, 1.0)
