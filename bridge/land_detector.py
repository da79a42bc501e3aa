"""PX4's multicopter land detector (land_detector/MulticopterLandDetector.cpp), pure.

    LandInput (armed, velocity, body rates, specific force, collective throttle, setpoint)
      -> ground contact  (low throttle, commanded descent, no vertical/horizontal motion)
      -> maybe landed    (ground contact + minimal throttle + no roll/pitch rotation)
      -> landed          (maybe landed held), each behind a LNDMC_TRIG_TIME / 3 hysteresis;
         freefall        (|specific force| < 2 m/s^2 for 0.3 s)

``update(state, inp, params)`` is one ``LandDetector::_update_state``. There is no distance
sensor and no hover-thrust estimator here, so the close-to-ground check is skipped and the low
throttle threshold is 30 % of the way from MPC_THR_MIN to MPC_THR_HOVER, as PX4 does then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from bridge import hysteresis
from bridge.hysteresis import Hyst

FREEFALL_ACC_M_S2 = 2.0            # _get_freefall_state: |specific force| below this
FREEFALL_TRIGGER_S = 0.3           # FREEFALL_TRIGGER_TIME_US
DESCENT_VZ_M_S = 0.25              # commanded descent faster than this = "in descend"


@dataclass(frozen=True, slots=True)
class LandDetectorParams:
    """PX4 names and defaults (land_detector_params*.yaml, mc_pos_control)."""

    lndmc_trig_time_s: float = 1.0     # LNDMC_TRIG_TIME
    lndmc_z_vel_max_m_s: float = 0.25  # LNDMC_Z_VEL_MAX
    lndmc_xy_vel_max_m_s: float = 1.5  # LNDMC_XY_VEL_MAX
    lndmc_rot_max_deg_s: float = 20.0  # LNDMC_ROT_MAX
    mpc_thr_min: float = 0.12          # MPC_THR_MIN (normalised collective thrust)
    mpc_thr_hover: float = 0.5         # MPC_THR_HOVER (the airframe's: hover / full thrust)

    @classmethod
    def from_values(cls, *values: float) -> LandDetectorParams:
        """From the values of ``PARAM_NAMES`` in order."""
        return cls(**dict(zip(PARAM_NAMES.values(), values, strict=True)))


PARAM_NAMES = {"LNDMC_TRIG_TIME": "lndmc_trig_time_s", "LNDMC_Z_VEL_MAX": "lndmc_z_vel_max_m_s",
               "LNDMC_XY_VEL_MAX": "lndmc_xy_vel_max_m_s", "LNDMC_ROT_MAX": "lndmc_rot_max_deg_s",
               "MPC_THR_MIN": "mpc_thr_min", "MPC_THR_HOVER": "mpc_thr_hover"}


class LandInput(NamedTuple):
    """One sample of what the detector reads."""

    t_s: float
    armed: bool
    vel_ned_m_s: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    specific_force_frd_m_s2: tuple[float, float, float]
    throttle: float                      # collective thrust / full thrust [0, 1]
    climb_rate_control: bool = True      # a position/velocity mode (not attitude offboard)
    setpoint_vz_m_s: float | None = None  # commanded down velocity [m/s], None = none


class LandState(NamedTuple):
    """Detector memory and output (``vehicle_land_detected``)."""

    landed_h: Hyst = hysteresis.initial(True)
    maybe_landed_h: Hyst = hysteresis.initial(True)
    ground_contact_h: Hyst = hysteresis.initial(True)
    freefall_h: Hyst = hysteresis.initial(False)
    in_descend: bool = False

    @property
    def landed(self) -> bool:
        return self.landed_h.state

    @property
    def maybe_landed(self) -> bool:
        return self.maybe_landed_h.state

    @property
    def ground_contact(self) -> bool:
        return self.ground_contact_h.state

    @property
    def freefall(self) -> bool:
        return self.freefall_h.state


def update(s: LandState, inp: LandInput, p: LandDetectorParams) -> LandState:
    """One ``LandDetector::_update_state`` with the multicopter criteria."""
    t = inp.t_s
    hyst_s = p.lndmc_trig_time_s / 3.0                  # _set_hysteresis_factor(1)
    f = inp.specific_force_frd_m_s2
    freefall = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2) < FREEFALL_ACC_M_S2
    freefall_h = hysteresis.step(s.freefall_h, freefall, t, 0.0, FREEFALL_TRIGGER_S)

    in_descend = inp.climb_rate_control and inp.setpoint_vz_m_s is not None \
        and inp.setpoint_vz_m_s > DESCENT_VZ_M_S
    contact = _ground_contact(s, inp, p, in_descend)
    contact_h = hysteresis.step(s.ground_contact_h, contact, t, 0.0, hyst_s)
    maybe = _maybe_landed(s, inp, p, freefall_h.state, contact_h.state)
    maybe_h = hysteresis.step(s.maybe_landed_h, maybe, t, 0.0, hyst_s)
    landed = not inp.armed or maybe_h.state             # _get_landed_state
    landed_h = hysteresis.step(s.landed_h, landed, t, 0.0, hyst_s)
    return LandState(landed_h, maybe_h, contact_h, freefall_h, in_descend)


def _ground_contact(s: LandState, inp: LandInput, p: LandDetectorParams,
                    in_descend: bool) -> bool:
    """``MulticopterLandDetector::_get_ground_contact_state``."""
    if not inp.armed:
        return True
    vz_max = p.lndmc_z_vel_max_m_s * (2.5 if s.maybe_landed else 1.0)
    v = inp.vel_ned_m_s
    vertical = abs(v[2]) > vz_max
    horizontal = math.hypot(v[0], v[1]) > p.lndmc_xy_vel_max_m_s
    low_throttle = inp.throttle <= p.mpc_thr_min + (p.mpc_thr_hover - p.mpc_thr_min) * 0.3
    contact = low_throttle
    if inp.climb_rate_control and not s.maybe_landed and not s.landed:
        contact = contact and in_descend            # contact needs a commanded descent
    return contact and not horizontal and not vertical


def _maybe_landed(s: LandState, inp: LandInput, p: LandDetectorParams, freefall: bool,
                  contact: bool) -> bool:
    """``MulticopterLandDetector::_get_maybe_landed_state`` (velocity always valid here)."""
    if not inp.armed:
        return True
    min_throttle = p.mpc_thr_min + (p.mpc_thr_hover - p.mpc_thr_min) * 0.1
    if inp.throttle > min_throttle or freefall:
        return False
    rot_max = math.radians(p.lndmc_rot_max_deg_s) * (2.5 if s.maybe_landed else 1.0)
    w = inp.rate_frd_rad_s
    if math.hypot(w[0], w[1]) > rot_max:
        return False
    return contact
